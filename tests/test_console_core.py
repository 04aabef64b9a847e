"""Console core and the browser device backend, pure: no Zenoh, no HTTP."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from common.geometry import yaw_from_quaternion
from services.console import core
from services.device.browser import BrowserBackend, BrowserInputError, parse_axes
from services.device.mapping import DeviceMapping, MappingParams

# --------------------------------------------------------------------------- streams


def test_stream_rate_age_and_down():
    s = core.StreamStats(stale_after_s=0.5, window_s=2.0)
    assert not s.ok(0.0) and s.age_s(0.0) is None
    for k in range(20):  # 10 Hz for 2 s
        s.rx(k * 0.1, seq=k, stamp=k * 0.1)
    assert s.rate_hz(1.95) == pytest.approx(10.0, abs=0.6)
    assert s.ok(2.0) and not s.ok(2.5)
    assert s.rate_hz(10.0) == 0.0  # a stopped stream decays to 0 Hz, not frozen
    assert s.summary(10.0)["ok"] is False and s.summary(10.0)["seq"] == 19


def test_source_latency_only_for_wall_clock_stamps():
    s = core.StreamStats(1.0)
    s.rx(100.0, seq=1, stamp=1_000_000.0 - 0.02)  # stamped in Unix time, 20 ms before arrival
    assert s.summary(100.0, wall_now=1_000_000.0)["source_latency_ms"] == pytest.approx(20.0)
    s.rx(100.0, seq=2, stamp=12.5)  # sim time: no meaningful latency
    assert s.summary(100.0, wall_now=1_000_000.0)["source_latency_ms"] is None


def test_seq_latency_pairs_frames_with_derived_messages():
    lat = core.SeqLatency(keep=4)
    lat.source(7, 10.0)
    assert lat.derived(7, 10.035) == pytest.approx(35.0)
    assert lat.derived(99, 11.0) == pytest.approx(35.0)  # unknown seq: keeps the last value
    for k in range(10):
        lat.source(k, float(k))
    assert len(lat._arrivals) == 4


def test_yaw_from_quaternion():
    for yaw in (0.0, 0.5, -2.0, math.pi - 0.01):
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        assert yaw_from_quaternion(q) == pytest.approx(yaw)


# --------------------------------------------------------------------------- trial


def test_trial_view_follows_events():
    t = core.TrialView()
    t.on_event("env_loaded", {"env": "e1", "working_areas": [{"name": "a"}]}, 0.0)
    t.on_event("trial_started", {"env": "e1"}, 0.0)
    t.on_event("collision", {"obstacle": "wall", "count": 1, "x": 0, "y": 0}, 1.0)
    t.on_event("progress", {"collisions": 1, "areas": [{"inside": True, "dwell_s": 0.4}]}, 1.5)
    assert t.collisions == 1 and t.progress["areas"][0]["dwell_s"] == 0.4
    t.on_event("trial_summary", {"outcome": "goal", "collisions": 1}, 9.0)
    d = t.to_dict()
    assert d["outcome"] == "goal" and d["env"]["env"] == "e1"
    assert [e["kind"] for e in d["events"]][:2] == ["trial_summary", "collision"]
    assert "working_areas" not in d["events"][-1]["data"]  # geometry kept out of the list
    t.on_event("reset", {}, 10.0)
    assert t.outcome is None and t.collisions == 0
    t.set_env({"env": "other"})
    assert t.env["env"] == "e1"  # env_loaded wins


# --------------------------------------------------------------------------- pictures


def test_camera_overlay_blends_saliency_where_salient():
    rgb = np.full((40, 60, 3), 100, np.uint8)
    assert core.camera_image(rgb, None) is rgb
    sal = np.zeros((20, 30), np.float32)
    sal[:, 15:] = 1.0  # right half salient, half size
    out = core.camera_image(rgb, sal, alpha=0.5)
    assert out.shape == rgb.shape
    assert np.abs(out[:, :25].astype(int) - 100).max() <= 1  # untouched where not salient
    assert np.abs(out[:, 40:].astype(int) - 100).max() > 20  # tinted where salient


def test_jpeg_and_png_round_trip():
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[..., 0] = 220  # red, in RGB order
    back = cv2.imdecode(np.frombuffer(core.encode_jpeg(rgb, 90), np.uint8), cv2.IMREAD_COLOR)
    assert back[..., 2].mean() > 200 and back[..., 0].mean() < 30  # BGR: red channel last
    back = cv2.imdecode(np.frombuffer(core.encode_png(rgb), np.uint8), cv2.IMREAD_COLOR)
    assert (back[..., 2] == 220).all()


def test_sample_grid_puts_plus_y_up_and_cells_where_the_contract_says():
    # 4 x 4 cells of 1 m, origin (0, 0); one marked cell: row 3 (y in [3, 4)), column 1
    # (x in [1, 2))
    data = np.zeros((4, 4), np.float32)
    data[3, 1] = 1.0
    view = core.View(cx=2.0, cy=2.0, side_m=4.0, px=4)  # one pixel per cell
    out = core.sample_grid(core.Grid(data, (0.0, 0.0), 1.0), view, -1.0, np.float32)
    # +y up: the top image row is y in [3, 4); column 1 is x in [1, 2)
    assert out[0, 1] == 1.0 and out.sum() == 1.0
    # outside the grid: the fill value
    far = core.View(cx=100.0, cy=100.0, side_m=4.0, px=4)
    assert (core.sample_grid(core.Grid(data, (0.0, 0.0), 1.0), far, -1.0, np.float32) == -1).all()


def test_occupancy_shades():
    g = core.occupancy_gray(np.array([[-1, 0, 100, 50]], np.int8))
    assert g[0, 0] == 110 and g[0, 1] > 200 and g[0, 2] == 0 and 0 < g[0, 3] < g[0, 1]


def test_topdown_draws_maps_robot_force_and_areas():
    occ = np.full((100, 100), 0, np.int8)  # 2 m x 2 m free, 2 cm cells
    occ[:, 90:] = 100  # a wall at x >= 1.8 m
    att = np.zeros((100, 100), np.float32)
    att[:, 90:] = 1.0  # ...that the operator saw
    view = core.View(cx=1.0, cy=1.0, side_m=2.0, px=200)
    img = core.topdown_image(
        view,
        core.Grid(occ, (0.0, 0.0), 0.02),
        core.Grid(att, (0.0, 0.0), 0.02),
        robot={"x": 1.0, "y": 1.0, "yaw": 0.0, "ok": True},
        force_xy=(-8.0, 0.0),
        areas=[{"center": [0.5, 0.5], "half_size": [0.2, 0.2], "yaw_deg": 0, "done": True}],
    )
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8
    wall = img[110, 195]
    assert wall[0] > 150 and wall[2] < 60  # occupied + attended: orange tint
    assert img[110, 160].min() > 200  # free: light (away from drawings)
    arrow = img[100, 40:95]  # force points backwards (-x)
    assert ((arrow[:, 0] > 200) & (arrow[:, 1] < 80)).any()
    area_edge = img[200 - 70, 30:70]  # y = 0.7 m edge of the area
    assert ((area_edge[:, 1] > 150) & (area_edge[:, 0] < 100)).any()  # done: green
    blank = core.topdown_image(view)  # no data at all: still a picture
    assert blank.shape == (200, 200, 3)


# --------------------------------------------------------------------------- browser backend


def test_parse_axes_clamps_and_rejects():
    assert parse_axes(2.0, -3, "gamepad") == (1.0, -1.0, "gamepad")
    for bad in ((float("nan"), 0), (None, 0), ("1", 0), (True, 0), (0, float("inf"))):
        with pytest.raises(BrowserInputError):
            parse_axes(*bad)
    with pytest.raises(BrowserInputError):
        parse_axes(0, 0, "joystick")


def test_parse_axes_refuses_an_int_too_large_for_a_float():
    with pytest.raises(BrowserInputError, match="finite number .*an int of 1329 bits"):
        parse_axes(int("9" * 400), 0)  # float() of it raises OverflowError (was a 500)
    with pytest.raises(BrowserInputError, match="an int of"):
        parse_axes(0, 10**5000)  # too long even for repr()


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_browser_backend_goes_through_the_falcon_mapping_and_stops_when_input_stops():
    clock = Clock()
    b = BrowserBackend(workspace_half_m=0.05, input_stale_s=0.25, clock=clock)
    mapping = DeviceMapping(
        MappingParams(workspace_m=0.05, deadband_m=0.005, max_linear_mps=0.6, max_angular_radps=1.0)
    )
    assert b.update(clock()) is False and b.position() == (0.0, 0.0, 0.0)  # nothing yet
    b.set_input(1.0, 0.5)
    assert b.update(clock()) is True
    lin, ang = mapping.velocity_command(b.position())
    assert lin == pytest.approx(0.6)  # full deflection
    assert ang == pytest.approx((0.025 - 0.005) / 0.045 * 1.0)  # deadband + linear
    b.set_input(0.05, 0.0)  # inside the deadband
    assert mapping.velocity_command(b.position()) == (0.0, 0.0)
    b.set_input(-1.0, 0.0)
    clock.t = 0.3  # input stopped
    assert b.update(clock.t) is False and b.position() == (0.0, 0.0, 0.0)
    b.set_input(1.0, 0.0)
    b.release()  # page let go: zero
    assert b.update(clock.t) is True and b.position() == (0.0, 0.0, 0.0)  # at once
    clock.t = 0.6
    assert b.update(clock.t) is False  # then stale as usual
    b.set_input(1.0, 0.0)
    b.close()
    assert b.update(clock.t) is False and b.position() == (0.0, 0.0, 0.0)


def test_browser_backend_renders_nothing_but_remembers_the_force():
    b = BrowserBackend(max_force_n=9.0)
    b.write_force((30.0, 40.0, 0.0))
    assert b.rendered_force() == (0.0, 0.0, 0.0)
    assert math.hypot(*b.would_render()) == pytest.approx(9.0)


def test_browser_drive_runs_the_device_step_and_its_gate():
    from services.device.browser import BrowserDrive
    from services.device.core import DeviceParams

    clock = Clock()
    b = BrowserBackend(workspace_half_m=0.05, input_stale_s=0.25, clock=clock)
    wall = Clock()
    drive = BrowserDrive(DeviceParams(require_force=True), b, wall_clock=wall)
    assert drive.safety == "starting"
    assert drive.io_tick(0.0, 0.001) is False  # no input yet
    assert drive.command(0.0).reason == "device_stale" and drive.safety == "device_stale"
    b.set_input(1.0, 0.0, now_s=0.0)
    assert drive.io_tick(0.01, 0.001) is True
    cmd = drive.command(0.01)
    assert cmd.reason == "force_stale" and cmd.linear_mps == 0.0  # no haptics: zero
    drive.haptic_force((0.0, 0.0), "ok", 0.01)
    wall.t = 5.0
    cmd = drive.command(0.02)
    assert cmd.reason is None and cmd.linear_mps > 0.5 and drive.safety == "ok"
    drive.haptic_force((-100.0, 0.0), "ok", 0.02)  # a strong push back, clamped
    drive.io_tick(0.03, 0.001)
    assert math.hypot(*b.would_render()) == pytest.approx(b.max_force_n)
    drive.haptic_force((0.0, 0.0), "stale_odom", 0.03)
    assert drive.command(0.03).reason == "haptics_stale_odom"
    assert [c[1] for c in drive.changes] == [
        "device_stale",
        "force_stale",
        "ok",
        "haptics_stale_odom",
    ]
    assert drive.changes[2][0] == 5.0


def test_auth_throttle_allows_a_burst_then_one_try_per_refill():
    from services.console.web import AuthThrottle

    clock = Clock()
    t = AuthThrottle(burst=3, refill_s=2.0, clock=clock, max_clients=2)
    for _ in range(3):
        assert t.retry_after_s("a") is None
        t.failed("a")
    assert t.retry_after_s("a") == pytest.approx(2.0)
    assert t.retry_after_s("b") is None  # per client
    clock.t = 1.0
    assert t.retry_after_s("a") == pytest.approx(1.0)
    clock.t = 2.0
    assert t.retry_after_s("a") is None
    t.failed("a")
    assert t.retry_after_s("a") == pytest.approx(2.0)
    t.failed("b")
    t.failed("c")  # a third client: the oldest one ("a") is forgotten
    assert t.retry_after_s("a") is None


def test_body_and_content_length_parsing_say_what_is_wrong():
    from services.console.web import RequestError, content_length, parse_body

    assert parse_body(b"") == {} and parse_body(b'{"x": 12}') == {"x": 12}
    for raw, why in (
        (b'{"x": ' + b"1" * 4000 + b"}", "digits"),
        (b"[" * 1500 + b"]" * 1500, "nested too deeply"),
        (b'{"x": ' + b"[" * 1500 + b"]" * 1500 + b"}", "nested too deeply"),
        (b"{nope", "not JSON"),
        (b"[1]", "JSON object"),
    ):
        with pytest.raises(RequestError, match=why):
            parse_body(raw)
    assert content_length(None) == 0 and content_length(" 12 ") == 12
    for bad in ("abc", "-1", "1_000", "\u00b2", "9" * 5000):
        with pytest.raises(RequestError, match="Content-Length"):
            content_length(bad)


# --------------------------------------------------------------------------- config


def test_commented_config_file_matches_the_defaults():
    from pathlib import Path

    from common.config import load_service_config
    from services.console.config import ConsoleConfig
    from services.device.config import DeviceConfig

    path = Path(__file__).resolve().parents[1] / "deploy" / "config" / "console.json5"
    cfg, rt = load_service_config(ConsoleConfig, path)
    default = ConsoleConfig()
    for name, value in default.to_dict().items():
        if name != "device":
            assert getattr(cfg, name) == value, name
    # the browser device: the device service's mapping and safety, a lower I/O rate
    for name in (
        "deadband_m",
        "workspace_m",
        "max_linear_mps",
        "max_angular_radps",
        "max_force_n",
        "device_stale_s",
        "force_stale_s",
        "require_force",
    ):
        assert getattr(cfg.device, name) == getattr(DeviceConfig(), name), name
    assert cfg.device.rate_hz == default.device.rate_hz == 200.0


def test_config_errors_name_the_field():
    from common.config import build_section
    from services.console.config import ConsoleConfig

    for field, value in (
        ("port", 70000),
        ("keyboard_deflection", 1.5),
        ("input_stale_s", 0),
        ("map_px", 8),
        ("host", ""),
    ):
        with pytest.raises(ValueError, match=f"console.{field}"):
            build_section(ConsoleConfig, {field: value})
    with pytest.raises(ValueError, match="device.max_linear_mps"):
        build_section(ConsoleConfig, {"device": {"max_linear_mps": -1}})


# --------------------------------------------------------------------------- token (web.py, pure)


def test_loopback_addresses():
    from services.console.web import is_loopback

    for host in ("127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost", "LOCALHOST"):
        assert is_loopback(host), host
    for host in ("0.0.0.0", "::", "", "192.168.1.10", "10.0.0.2", "robot.local", "fe80::1"):
        assert not is_loopback(host), host


def test_token_from_header_bearer_or_cookie():
    from email.message import Message

    from services.console.web import presented_token, token_matches

    def headers(**kv):
        m = Message()
        for k, v in kv.items():
            m[k.replace("_", "-")] = v
        return m

    assert presented_token(headers()) is None
    assert presented_token(headers(X_AME_Token=" abc ")) == "abc"
    assert presented_token(headers(Authorization="Bearer xyz")) == "xyz"
    assert presented_token(headers(Authorization="Basic xyz")) is None
    assert presented_token(headers(Cookie="a=1; ame_console_token=tok123; b=2")) == "tok123"
    assert presented_token(headers(Cookie='a="unterminated')) is None
    assert token_matches("tok123", "tok123") and not token_matches("tok12", "tok123")
    assert not token_matches(None, "tok123")


def test_console_token_config_is_checked():
    from common.config import build_section
    from services.console.config import ConsoleConfig

    assert build_section(ConsoleConfig, {"token": "a" * 12}).token == "a" * 12
    for bad in ("short", "has space in it!", "semi;colon;token", "x" * 257):
        with pytest.raises(ValueError, match="console.token") as exc:
            build_section(ConsoleConfig, {"token": bad})
        assert bad not in str(exc.value)  # a secret is not echoed
