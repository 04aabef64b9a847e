"""The Foxglove bridge's pure core on hand-made inputs (no SDK, no Zenoh)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.geometry import camera_mount, quat_to_matrix, yaw_quaternion
from services.foxglove import core


def test_pacer_thins_a_burst_to_the_bound_and_keeps_the_newest():
    p = core.Pacer.for_rate(10.0)  # 0.1 s
    assert p.wait_s(0.0) is None and p.pop_due(0.0) is None
    p.put("a")
    assert p.wait_s(0.0) == 0.0 and p.pop_due(0.0) == "a"  # an idle channel sends at once
    for t, item in ((0.01, "b"), (0.02, "c"), (0.03, "d")):
        p.put(item)
        assert p.pop_due(t) is None
    assert p.wait_s(0.03) == pytest.approx(0.07)
    assert p.pop_due(0.1) == "d"  # the last of the burst goes out
    assert (p.sent, p.replaced) == (2, 2)
    assert p.pop_due(0.5) is None


def test_pacer_over_a_fast_stream_never_exceeds_its_rate():
    p = core.Pacer.for_rate(2.0)
    out = []
    for k in range(1000):  # 100 Hz for 10 s
        t = k * 0.01
        p.put(k)
        if (item := p.pop_due(t)) is not None:
            out.append((t, item))
    gaps = np.diff([t for t, _ in out])
    assert len(out) == 20 and gaps.min() >= 0.5 - 1e-9
    assert all(item == round(t / 0.01) for t, item in out)  # always the newest


def test_pacer_rejects_nonsense_rates():
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            core.Pacer.for_rate(bad)


def test_stream_health_waiting_up_quiet_and_back():
    h = core.StreamHealth({"camera": 1.0, "force": 0.5})
    assert h.summary(0.0)["camera"]["state"] == "waiting" and h.changes(5.0) == []
    h.rx("force", 10.0)
    assert h.changes(10.2) == [] and h.summary(10.2)["force"]["state"] == "up"
    assert h.changes(10.6) == [("force", True)]
    assert h.changes(11.0) == []  # reported once
    assert h.summary(11.0)["force"] == {"state": "quiet", "up": False, "age_s": 1.0, "received": 1}
    h.rx("force", 11.1)
    assert h.changes(11.2) == [("force", False)]
    assert h.summary(11.2)["camera"]["state"] == "waiting"


def test_quaternion_matrix_round_trip_and_relative_transform():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        r = quat_to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(core.matrix_to_quat_wxyz(r), q, atol=1e-9)
    base = core.pose_matrix((1.0, 2.0, 0.0), yaw_quaternion(math.pi / 2))
    cam = core.pose_matrix((1.0, 3.0, 0.9), yaw_quaternion(math.pi / 2))
    rel = core.relative_transform(base, cam)
    np.testing.assert_allclose(rel[:3, 3], [1.0, 0.0, 0.9], atol=1e-12)  # 1 m ahead, 0.9 up
    np.testing.assert_allclose(rel[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(base @ rel, cam, atol=1e-12)
    with pytest.raises(ValueError):
        quat_to_matrix((0.0, 0.0, 0.0, 0.0))


def test_cell_value_uses_the_contract_grid_convention():
    data = np.arange(12, dtype=np.float32).reshape(3, 4)  # rows along y, columns along x
    origin, res = (1.0, -1.0), 0.5
    assert core.cell_value(data, origin, res, 1.0, -1.0) == 0.0
    assert core.cell_value(data, origin, res, 2.7, -0.1) == data[1, 3]
    assert core.cell_value(data, origin, res, 0.99, -1.0) is None
    assert core.cell_value(data, origin, res, 3.0, -1.0) is None  # x = origin + 4 cells
    assert core.cell_value(data, origin, res, 1.0, 0.5) is None


def test_force_arrow_length_and_heading():
    length, yaw = core.force_arrow((0.0, -2.0), 0.1)
    assert length == pytest.approx(0.2) and yaw == pytest.approx(-math.pi / 2)
    assert core.force_arrow((0.0, 0.0), 0.1) is None
    assert core.force_arrow((math.nan, 0.0), 0.1) is None


def test_saliency_heat_is_frame_sized_with_alpha_from_saliency():
    sal = np.array([[0.0, 1.0], [0.5, 0.0]], np.float32)
    heat = core.saliency_heat_rgba(sal, 4, 4)
    assert heat.shape == (4, 4, 4) and heat.dtype == np.uint8
    assert heat[0, 0, 3] == 0 and heat[0, 3, 3] == 255  # corners keep their values
    assert tuple(heat[0, 3, :3]) == (128, 0, 0)  # JET at 1: dark red
    same = core.saliency_heat_rgba(sal, 2, 2)
    assert same[:, :, 3].tolist() == [[0, 255], [128, 0]]


def test_deploy_config_is_the_defaults_and_bad_fields_name_themselves():
    from common.config import build_section, load_service_config
    from services.foxglove.config import FoxgloveConfig

    path = Path(__file__).resolve().parent.parent / "deploy" / "config" / "foxglove.json5"
    cfg, _ = load_service_config(FoxgloveConfig, path)
    assert cfg == FoxgloveConfig() and (cfg.host, cfg.port) == ("127.0.0.1", 8765)
    for field, value in (
        ("port", 70000),
        ("camera_format", "png"),
        ("map_max_hz", 0),
        ("jpeg_quality", 5),
        ("host", ""),
    ):
        with pytest.raises(ValueError, match=f"foxglove.{field}"):
            build_section(FoxgloveConfig, {field: value})


@pytest.mark.parametrize(
    "argv, prefix",
    [
        (["foxglove"], "foxglove:"),
        (["export", "a.mcap", "b.mcap"], "ame export:"),
        (["record", "--foxglove", "x.mcap"], "ame record:"),
    ],
)
def test_without_the_sdk_each_command_says_what_to_install(argv, prefix, tmp_path):
    # sys.modules["foxglove"] = None makes "import foxglove" fail as if it were not installed
    code = (
        "import sys; sys.modules['foxglove'] = None; from ame.cli import main; "
        f"sys.exit(main({argv!r}))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(prefix) and "pip install 'ame[foxglove]'" in r.stderr


def test_saliency_blend_weights_heat_by_alpha_times_saliency():
    rgb = np.full((2, 2, 3), 100, np.uint8)
    sal = np.array([[0.0, 1.0], [1.0, 0.0]], np.float32)
    out = core.saliency_blend(rgb, sal, 0.5)
    heat = core.saliency_heat_rgba(sal, 2, 2)[:, :, :3].astype(float)
    assert out.dtype == np.uint8 and out.shape == (2, 2, 3)
    assert (out[0, 0] == 100).all() and (out[1, 1] == 100).all()  # s = 0: the frame as is
    np.testing.assert_allclose(out[0, 1], 0.5 * 100 + 0.5 * heat[0, 1], atol=1)
    assert (core.saliency_blend(rgb, sal, 0.0) == rgb).all()


def test_repeat_filter_lets_one_line_of_a_kind_through_and_counts_the_rest():
    import logging

    from services.foxglove.sdklog import RepeatFilter

    now = [0.0]
    flt = RepeatFilter(period_s=1.0, clock=lambda: now[0])
    logger = logging.getLogger("test.repeat_filter")
    logger.propagate = False
    seen: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    logger.addHandler(Keep())
    logger.addFilter(flt)
    try:
        for i in range(10_000):
            logger.error("Client 127.0.0.1:%d attempted to subscribe to unknown channel: %d", 5, i)
        logger.error("another complaint")
        assert seen == [
            "Client 127.0.0.1:5 attempted to subscribe to unknown channel: 0",
            "another complaint",
        ]
        assert flt.flush() == 0  # the period is not over: still counting
        assert flt.flush(force=True) == 1
        assert seen[-1].startswith("9999 more like this were not logged (the first: Client")
        assert flt.flush(force=True) == 0  # counted once
        now[0] = 0.5
        logger.error("Client 127.0.0.1:6 attempted to subscribe to unknown channel: 7")
        now[0] = 1.5  # a new period: the line passes, after the count of the one before
        logger.error("Client 127.0.0.1:6 attempted to subscribe to unknown channel: 8")
        assert seen[-2].startswith("1 more like this")
        assert seen[-1].endswith("channel: 8")
        logger.error("Client 127.0.0.1:6 attempted to subscribe to unknown channel: 9")
        now[0] = 2.5  # the period is over: flush says how many, without waiting for a line
        assert flt.flush() == 1 and seen[-1].startswith("1 more like this")
    finally:
        logger.removeFilter(flt)
        logger.handlers.clear()


MOUNT = [0.0, 0.0, 1.0, 0.08, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0]


def test_camera_mount_takes_a_rigid_row_major_transform_and_names_what_is_wrong():
    t = camera_mount(MOUNT)
    assert t.shape == (4, 4) and t[0, 3] == 0.08 and t[2, 3] == 0.9 and t[0, 2] == 1.0
    for bad, why in (
        (MOUNT[:15], "16 numbers"),
        ([2.0 * v for v in MOUNT[:12]] + MOUNT[12:], "not a rotation"),
        (MOUNT[:12] + [0.0, 0.0, 1.0, 1.0], "last row"),
        (MOUNT[:3] + [math.nan] + MOUNT[4:], "NaN"),
        ("0,0,1", "16 numbers"),
    ):
        with pytest.raises(ValueError, match=why):
            camera_mount(bad)


def test_the_camera_hangs_by_its_own_pose_else_by_the_mount():
    base = core.pose_matrix((1.0, 2.0, 0.0), yaw_quaternion(0.5))
    mount = camera_mount(MOUNT)
    world_camera = base @ mount
    # a frame with a pose (the sim) and the robot's pose: the pose relative to the robot
    np.testing.assert_allclose(core.camera_in_base(world_camera, base, None), mount, atol=1e-12)
    # a real camera's frame carries none: the mapper's mount
    assert core.camera_in_base(None, base, mount) is mount
    assert core.camera_in_base(world_camera, None, mount) is mount
    assert core.camera_in_base(None, base, None) is None
