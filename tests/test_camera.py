"""Camera service: core conversions, retry when the device is lost (a fake source), and the
real librealsense pipeline replaying a software-device recording of a synthetic scene into the
unchanged mapper, which puts the box's face in the right cells."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from common.keys import Keys
from common.schema import Odometry, RgbdFrame, SaliencyMap, VisibleCells
from services.camera.config import CameraConfig
from services.camera.core import DeviceClock, NoDevice, RateLimiter, depth_to_metres, intrinsics_K
from services.camera.node import CameraNode
from services.mapper.config import MapperConfig
from tests.kit import (
    Putter,
    ServiceThread,
    runtime_for,
    service_process,
    start_service_thread,
    wait_for,
)

KEYS = Keys()


def test_depth_units_to_metres_and_invalid_to_zero():
    raw = np.array([[0, 1000], [2500, 9000]], np.uint16)
    d = depth_to_metres(raw, 0.001, min_m=0.3, max_m=8.0)
    assert d.dtype == np.float32 and np.allclose(d, [[0, 1.0], [2.5, 0.0]])
    with pytest.raises(ValueError):
        depth_to_metres(raw, 0.0)
    with pytest.raises(ValueError):
        intrinsics_K(0.0, 1.0, 0.0, 0.0)


def test_device_clock_maps_to_the_host_clock():
    c = DeviceClock()
    assert c.host_time(1_700_000_000_500.0, "global_time", 5.0) == 1_700_000_000.5
    t1 = c.host_time(1000.0, "hardware_clock", 100.020)  # 20 ms transport delay
    t2 = c.host_time(1033.0, "hardware_clock", 100.043)  # 10 ms: a better offset
    assert t1 == pytest.approx(100.020) and t2 == pytest.approx(100.043)
    assert c.host_time(1066.0, "hardware_clock", 100.200) == pytest.approx(100.076)
    assert c.host_time(10.0, "hardware_clock", 101.0) == pytest.approx(101.0)  # device reset
    assert c.resets == 1


def test_rate_limiter_takes_every_third_frame_of_30_hz():
    r = RateLimiter(10.0)
    stamps = [k / 30 + (0.002 if k % 2 else 0.0) for k in range(30)]
    passed = [k for k, t in enumerate(stamps) if r.ready(t)]
    assert passed == list(range(0, 30, 3))
    assert r.ready(0.0)  # a clock reset starts again


class FakeSource:
    """Frames, then an unplug (reads time out, reopening fails), then frames again."""

    name = "fake"

    def __init__(self):
        self.script = ["frame"] * 3 + ["lost"] + ["refuse"] * 2 + ["frame"] * 50
        self.opens = 0
        self.lock = threading.Lock()
        self.t = 0.0

    def _next(self):
        with self.lock:
            return self.script.pop(0) if self.script else "frame"

    def open(self):
        self.opens += 1
        if self.script and self.script[0] == "refuse":
            self._next()
            raise NoDevice("no device")

    def read(self, timeout_s):
        step = self._next()
        if step == "lost":
            return None
        time.sleep(0.01)
        self.t += 100.0
        return _cap(self.t)

    def close(self):
        pass


def _cap(t_ms):
    return SimpleNamespace(
        color=np.zeros((4, 6, 3), np.uint8),
        depth_raw=np.full((4, 6), 1200, np.uint16),
        depth_scale_m=0.001,
        intrinsics=(5.0, 5.0, 2.5, 1.5),
        timestamp_ms=t_ms,
        domain="system_time",
        host_s=time.time(),
    )


def test_a_lost_device_is_retried_and_no_frame_is_invented(zenoh_router, zsession):
    z = zsession()
    frames = []
    z.declare_subscriber(
        KEYS.camera_rgbd, lambda s: frames.append(RgbdFrame.decode(s.payload.to_bytes()))
    )
    src = FakeSource()
    cfg = CameraConfig(frame_timeout_s=0.05, retry_period_s=0.05)
    h = start_service_thread(CameraNode, cfg, zenoh_router, source=src)
    try:
        wait_for(lambda: len(frames) >= 6, 10.0, what="frames after the device came back")
        c = h.node.counters.snapshot()["custom"]
        assert c["device_lost"] == 1 and c["open_failures"] == 2 and src.opens == 4
        assert [f.seq for f in frames[:6]] == [1, 2, 3, 4, 5, 6]  # none made up
        assert np.allclose(frames[0].depth, 1.2) and frames[0].K == (5.0, 5.0, 2.5, 1.5)
    finally:
        h.stop()


# ---------------------------------------------------------------- real librealsense pipeline


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    scene = pytest.importorskip("tests.realsense_scene")
    path = tmp_path_factory.mktemp("rs") / f"scene{scene.recording_suffix()}"
    scene.record(str(path), frames=20)
    return scene, path


def _camera_cfg(scene, path, **kw):
    return CameraConfig(
        width_px=scene.W, height_px=scene.H, stream_rate_hz=scene.FPS, playback_path=str(path), **kw
    )


class Robot:
    """Stands in for the robot and the saliency service: odometry at the origin at 100 Hz
    (host clock stamps) and a uniform SaliencyMap for every frame."""

    def __init__(self, session):
        self.z = Putter(session)
        self.stop = threading.Event()
        self.frames: list[RgbdFrame] = []
        self.visible: list[VisibleCells] = []
        session.declare_subscriber(KEYS.camera_rgbd, self._on_frame)
        session.declare_subscriber(
            KEYS.map_visible,
            lambda s: self.visible.append(VisibleCells.decode(s.payload.to_bytes())),
        )
        self.z.put(KEYS.odom, self._odom())
        self.z.put(
            KEYS.saliency,
            SaliencyMap(
                stamp=0.0, seq=0, source="test", saliency=np.zeros((2, 2), np.float32)
            ).encode(),
        )
        self.thread = threading.Thread(target=self._odom_loop, daemon=True)
        self.thread.start()

    def _odom(self):
        return Odometry(
            stamp=time.time(),
            seq=1,
            position=(0.0, 0.0, 0.0),
            orientation=(1.0, 0.0, 0.0, 0.0),
            linear_velocity=(0.0, 0.0, 0.0),
            angular_velocity=(0.0, 0.0, 0.0),
        ).encode()

    def _odom_loop(self):
        while not self.stop.wait(0.01):
            self.z.put(KEYS.odom, self._odom())

    def _on_frame(self, sample):
        f = RgbdFrame.decode(sample.payload.to_bytes())
        self.frames.append(f)
        self.z.put(
            KEYS.saliency,
            SaliencyMap(
                stamp=f.stamp,
                seq=f.seq,
                source="test",
                saliency=np.full(f.depth.shape, 0.5, np.float32),
            ).encode(),
        )


def test_playback_through_the_pipeline_reaches_the_mapper_box_face_in_place(
    recording, zenoh_router, zsession
):
    scene, path = recording
    mapper = start_service_thread(
        __import__("services.mapper.node", fromlist=["x"]).MapperNode,
        MapperConfig(odom_gap_max_s=0.3),
        zenoh_router,
    )
    robot = Robot(zsession())
    cam = ServiceThread(CameraNode(_camera_cfg(scene, path), runtime_for(zenoh_router)))
    try:
        wait_for(lambda: mapper.node.session is not None, 5.0)
        cam.start()
        wait_for(lambda: cam.node.stop_event.is_set(), 30.0, what="the end of the playback")
        # the mapper keeps only its newest frame when busy (2 shared cores): >= 3 mapped
        wait_for(
            lambda: len(robot.visible) >= 3,
            10.0,
            what=f"frames mapped (mapper: {mapper.node.counters.snapshot()})",
        )
    finally:
        robot.stop.set()
        cam.stop()
        mapper.stop()
    rgb, mm, depth_m = scene.scene()
    f = robot.frames[0]
    assert (f.width, f.height) == (scene.W, scene.H)
    assert f.K == pytest.approx(scene.K, abs=1e-4)  # the colour stream's intrinsics
    assert np.array_equal(f.rgb, rgb)
    # metres; rs.align may leave a few pixels without depth (0) where it rounds
    valid = f.depth > 0
    assert np.allclose(f.depth[valid], mm[valid] / 1000.0, atol=1e-5)
    assert valid.sum() >= 0.9 * (mm > 0).sum()
    assert abs(f.stamp - time.time()) < 60  # device clock -> host clock
    stamps = np.array([fr.stamp for fr in robot.frames])  # 20 frames at 30 Hz -> 10 Hz
    assert 3 <= len(stamps) <= 8 and np.all(np.diff(stamps) >= 0.094)
    cells = np.concatenate([v.cells for v in robot.visible])
    res = 0.02
    x, y = (cells[:, 0] + 0.5) * res, (cells[:, 1] + 0.5) * res
    face = (np.abs(y) < 0.25) & (x < 3.0)
    assert face.sum() > 50
    assert np.all(np.abs(x[face] - 2.0) <= 0.02 + res / 2)  # the face at x = 2.0 m, 2 cm
    assert len(set(cells[face, 1])) >= 20  # spans its 0.5 m width
    wall = x > 3.0
    assert np.all(np.abs(x[wall] - 4.0) <= 0.02 + res / 2)


def test_process_replays_and_exits_0_at_the_end(recording, zenoh_router, zsession):
    scene, path = recording
    z = zsession()
    frames = []
    z.declare_subscriber(KEYS.camera_rgbd, lambda s: frames.append(s))
    with service_process(
        "services.camera",
        "--connect",
        zenoh_router,
        "--playback",
        str(path),
        "--set",
        f"width_px={scene.W}",
        "--set",
        f"height_px={scene.H}",
    ) as p:
        wait_for(lambda: len(frames) >= 3, 30.0, what="frames from the process")
        assert p.wait(timeout=30) == 0


def test_missing_device_exits_3_with_one_line(zenoh_router):
    pytest.importorskip(
        "pyrealsense2",
        reason="pyrealsense2 (extra ame[realsense]) or libusb-1.0 missing",
        exc_type=ImportError,
    )
    from services.camera import realsense

    if realsense.devices():
        pytest.skip("a RealSense device is connected")
    with service_process("services.camera", "--connect", zenoh_router) as p:
        assert p.wait(timeout=30) == 3
        err = p.stderr.read().decode().strip().splitlines()
    assert err[-1].startswith("camera: no RealSense device found")
