"""Eye-tracker core and gaze sources: foveal Gaussian in degrees, gaze loss, sim/CSV/Pupil."""

import builtins
import math
import threading
import time

import msgpack
import numpy as np
import pytest

from services.eyetracker import sources
from services.eyetracker.core import (
    LOST_LOW_CONFIDENCE,
    LOST_NO_GAZE,
    LOST_OFF_SCREEN,
    LOST_TIMEOUT,
    GazeSample,
    foveal_map,
    gaze_lost_reason,
    gaze_pixel,
    sigma_px_at_centre,
)
from services.eyetracker.sources import (
    CsvGazeReplay,
    GazeSourceError,
    SimulatedGaze,
    parse_surface_message,
    read_gaze_csv,
)

K = (500.0, 400.0, 79.5, 59.5)  # 160x120 frame, principal point at the centre


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


# ------------------------------------------------------------------------ fovea


def test_fovea_peaks_at_the_gaze_pixel_and_is_one_there():
    m = foveal_map(160, 120, K, (30.0, 90.0), 2.0)
    assert m.shape == (120, 160) and m.dtype == np.float32
    assert np.unravel_index(np.argmax(m), m.shape) == (90, 30)
    assert m[90, 30] == pytest.approx(1.0)
    assert 0.0 <= m.min() and m.max() <= 1.0


def test_fovea_width_is_an_angle_converted_with_the_intrinsics():
    sigma_deg = 3.0
    m = foveal_map(160, 120, (500.0, 400.0, 80.0, 60.0), (80.0, 60.0), sigma_deg)
    sx, sy = sigma_px_at_centre((500.0, 400.0, 80.0, 60.0), sigma_deg)
    assert sx == pytest.approx(500 * math.tan(math.radians(3.0)))
    # one sigma away along each axis (pixel at integer offsets: interpolate the exact angle)
    for axis, (f, s) in enumerate([(500.0, sx), (400.0, sy)]):
        off = int(round(s))
        angle = math.atan(off / f)
        expected = math.exp(-0.5 * (angle / math.radians(sigma_deg)) ** 2)
        value = m[60, 80 + off] if axis == 0 else m[60 + off, 80]
        assert value == pytest.approx(expected, rel=1e-3)
    wide = foveal_map(160, 120, (250.0, 200.0, 80.0, 60.0), (80.0, 60.0), sigma_deg)
    assert wide[60, 100] < m[60, 100]  # shorter focal length: fewer px per degree, narrower


def test_norm_pos_origin_is_bottom_left():
    assert gaze_pixel(0.0, 0.0, 160, 120) == (-0.5, 119.5)
    assert gaze_pixel(1.0, 1.0, 160, 120) == (159.5, -0.5)
    u, v = gaze_pixel(0.25, 0.75, 160, 120)
    m = foveal_map(160, 120, K, (u, v), 1.0)
    row, col = np.unravel_index(np.argmax(m), m.shape)
    assert row < 60 and col < 80  # upper left quadrant of the image


def test_fovea_rejects_bad_arguments():
    with pytest.raises(ValueError):
        foveal_map(0, 10, K, (0, 0), 2.0)
    with pytest.raises(ValueError):
        foveal_map(10, 10, (0.0, 1.0, 5.0, 5.0), (0, 0), 2.0)
    with pytest.raises(ValueError):
        foveal_map(10, 10, K, (0, 0), 0.0)


@pytest.mark.parametrize(
    "sample,now,reason",
    [
        (None, 10.0, LOST_NO_GAZE),
        (GazeSample(9.0, 0.5, 0.5, 0.9), 10.0, LOST_TIMEOUT),
        (GazeSample(9.95, 0.5, 0.5, 0.3), 10.0, LOST_LOW_CONFIDENCE),  # blink
        (GazeSample(9.95, 0.5, 0.5, float("nan")), 10.0, LOST_LOW_CONFIDENCE),
        (GazeSample(9.95, 1.2, 0.5, 0.9), 10.0, LOST_OFF_SCREEN),
        (GazeSample(9.95, 0.5, 0.5, 0.9, on_surface=False), 10.0, LOST_OFF_SCREEN),
        (GazeSample(9.95, 0.5, 0.5, 0.9), 10.0, None),
    ],
)
def test_gaze_lost_reasons(sample, now, reason):
    assert gaze_lost_reason(sample, now, confidence_min=0.6, timeout_s=0.2) == reason


# ---------------------------------------------------------------------- sources


def test_simulated_gaze_is_deterministic_and_blinks():
    clock = FakeClock()
    a = SimulatedGaze(rate_hz=100.0, period_s=4.0, blink_every_s=1.0, blink_s=0.1, clock=clock)
    b = SimulatedGaze(rate_hz=100.0, period_s=4.0, blink_every_s=1.0, blink_s=0.1, clock=clock)
    assert a.latest() is None
    a.start()
    b.start()
    trace = []
    for i in range(400):
        clock.t = 100.0 + i * 0.01
        sa, sb = a.latest(), b.latest()
        assert sa == sb and 0.0 <= sa.x <= 1.0 and 0.0 <= sa.y <= 1.0
        trace.append(sa)
    blinks = [s for s in trace if s.confidence == 0.0]
    assert 30 <= len(blinks) <= 50  # ~0.1 s of every second
    assert len({(s.x, s.y) for s in trace}) > 300  # it moves


def write_csv(tmp_path, text):
    path = tmp_path / "gaze.csv"
    path.write_text(text)
    return path


def test_csv_replay_plays_rows_at_their_times_and_loops(tmp_path):
    path = write_csv(
        tmp_path, "t,x,y,confidence\n5.0,0.1,0.2,0.9\n5.5,0.3,0.4,0.8\n6.0,0.5,0.6,0.2\n"
    )
    clock = FakeClock(50.0)
    replay = CsvGazeReplay(path, loop=True, clock=clock)
    replay.start()
    s = replay.latest()
    assert (s.x, s.y, s.confidence, s.t_s) == (0.1, 0.2, 0.9, 50.0)
    clock.t = 50.7
    assert (replay.latest().x, replay.latest().t_s) == (0.3, 50.5)
    clock.t = 51.2
    s = replay.latest()
    assert s.x == 0.5 and s.confidence == 0.2
    clock.t = 51.6  # cycle 1.5 s: row 0 again
    s = replay.latest()
    assert s.x == 0.1 and s.t_s == pytest.approx(51.5)


def test_csv_replay_without_loop_lets_the_last_sample_age(tmp_path):
    path = write_csv(tmp_path, "t,x,y,confidence\n0,0.1,0.2,0.9\n0.1,0.3,0.4,0.9\n")
    clock = FakeClock(0.0)
    replay = CsvGazeReplay(path, loop=False, clock=clock)
    replay.start()
    clock.t = 10.0
    s = replay.latest()
    assert s.x == 0.3 and gaze_lost_reason(s, clock.t, 0.6, 0.2) == LOST_TIMEOUT


@pytest.mark.parametrize(
    "text,match",
    [
        ("t,x,y\n0,0.1,0.2\n", "missing columns"),
        ("t,x,y,confidence\n0,a,0.2,0.9\n", "not a number"),
        ("t,x,y,confidence\n1,0.1,0.2,0.9\n0,0.1,0.2,0.9\n", "not decrease"),
        ("t,x,y,confidence\n", "no gaze rows"),
    ],
)
def test_bad_csv_gives_a_clear_error(tmp_path, text, match):
    with pytest.raises(GazeSourceError, match=match):
        read_gaze_csv(write_csv(tmp_path, text))
    with pytest.raises(GazeSourceError, match="cannot read"):
        read_gaze_csv(tmp_path / "absent.csv")


def test_pupil_surface_message_parsing():
    payload = msgpack.packb(
        {
            "topic": "surfaces.screen",
            "name": "screen",
            "timestamp": 12.0,
            "gaze_on_surfaces": [
                {"norm_pos": [0.1, 0.2], "confidence": 0.9, "on_surf": True, "timestamp": 11.9},
                {"norm_pos": [0.7, 0.8], "confidence": 0.95, "on_surf": False, "timestamp": 12.0},
            ],
        }
    )
    s = parse_surface_message(payload, "screen", received_s=3.0)
    assert (s.x, s.y, s.confidence, s.on_surface, s.t_s) == (0.7, 0.8, 0.95, False, 3.0)
    assert parse_surface_message(payload, "other", 3.0) is None
    empty = msgpack.packb({"name": "screen", "gaze_on_surfaces": []})
    assert parse_surface_message(empty, "screen", 3.0) is None
    broken = {"name": "screen", "gaze_on_surfaces": [{"confidence": 1.0}]}
    assert parse_surface_message(broken, "screen", 3.0) is None


def test_pupil_source_without_pyzmq_says_how_to_install_it(monkeypatch):
    real_import = builtins.__import__

    def no_zmq(name, *args, **kwargs):
        if name == "zmq" or name.startswith("zmq."):
            raise ImportError("No module named 'zmq'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_zmq)
    with pytest.raises(GazeSourceError, match=r"pip install 'ame\[pupil\]'"):
        sources.PupilSurfaceGaze()


def test_pupil_source_against_a_fake_pupil_capture():
    zmq = pytest.importorskip("zmq")
    ctx = zmq.Context()
    rep, pub = ctx.socket(zmq.REP), ctx.socket(zmq.PUB)
    rep_port = rep.bind_to_random_port("tcp://127.0.0.1")
    pub_port = pub.bind_to_random_port("tcp://127.0.0.1")

    def remote():
        if rep.poll(5000):
            rep.recv_string()
            rep.send_string(str(pub_port))

    t = threading.Thread(target=remote, daemon=True)
    t.start()
    src = sources.PupilSurfaceGaze("127.0.0.1", rep_port, "screen")
    src.start()
    try:
        msg = msgpack.packb(
            {
                "name": "screen",
                "gaze_on_surfaces": [{"norm_pos": [0.4, 0.6], "confidence": 0.99, "on_surf": True}],
            }
        )
        deadline = time.monotonic() + 5.0
        while src.latest() is None and time.monotonic() < deadline:
            pub.send_multipart([b"surfaces.screen", msg])
            time.sleep(0.02)
        assert src.latest() is not None and src.latest().x == pytest.approx(0.4)
    finally:
        src.close()
        rep.close()
        pub.close()
        ctx.term()
