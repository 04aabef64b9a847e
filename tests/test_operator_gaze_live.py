"""The live gaze path over real Zenoh: the simulated operator inside the device service
publishes operator/gaze; the eye-tracker service (source operator) turns it into the
saliency map, as it does for a real tracker."""

from __future__ import annotations

import os
import threading
import time

import msgpack
import numpy as np
import pytest

from ame.operator_device import OperatorDeviceNode
from common.keys import Keys
from common.schema import GazePoint, Odometry, RgbdFrame, SaliencyMap
from services.device.config import DeviceConfig
from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.core import gaze_pixel
from services.eyetracker.node import EyetrackerNode
from services.sim.core import SimCore, SimCoreParams
from services.sim.render import CameraSpec
from tests.kit import Collector, start_service_thread, wait_for

os.environ.setdefault("MUJOCO_GL", "egl")
K = Keys()


@pytest.fixture(scope="module")
def world():
    sim = SimCore("e1_hallway", SimCoreParams(camera=CameraSpec(width_px=96, height_px=72)), seed=1)
    area = sim.env.working_areas[0]
    sim.place((area.center[0], area.center[1] + 0.40 - 1.5), yaw_deg=90.0)
    sim.step(0.0, 0.0, 0.1)
    f = sim.render()
    odo = sim.odometry()
    desc = sim.describe()
    sim.close()
    return f, odo, desc


def test_simulated_gaze_drives_the_eyetracker(zenoh_router, zsession, world):
    f, odo, desc = world
    s = zsession("peer")
    sim_cfg = s.declare_queryable(
        K.config("sim"), lambda q: q.reply(K.config("sim"), msgpack.packb({"sim": {"env": desc}}))
    )
    gaze = Collector(s, K.operator_gaze, GazePoint)
    maps = Collector(s, K.saliency, SaliencyMap)
    device = start_service_thread(
        OperatorDeviceNode, DeviceConfig(), zenoh_router, subject=2, gaze=True, gaze_rate_hz=60.0
    )
    tracker = start_service_thread(
        EyetrackerNode, EyetrackerConfig(source="operator"), zenoh_router
    )
    stop = threading.Event()

    def feed():
        t0, seq = time.monotonic(), 0
        while not stop.is_set():
            t = 10.0 + time.monotonic() - t0  # sim time
            seq += 1
            s.put(
                K.odom,
                Odometry(
                    stamp=t,
                    seq=seq,
                    position=tuple(odo.position),
                    orientation=tuple(odo.orientation),
                    linear_velocity=(0.0, 0.0, 0.0),
                    angular_velocity=(0.0, 0.0, 0.0),
                ).encode(),
            )
            if seq % 5 == 0:
                s.put(
                    K.camera_rgbd,
                    RgbdFrame(
                        stamp=t,
                        seq=seq // 5,
                        width=f.rgb.shape[1],
                        height=f.rgb.shape[0],
                        K=tuple(f.K),
                        rgb=f.rgb,
                        depth=f.depth,
                        T_world_camera=f.T_world_camera,
                    ).encode(),
                )
            stop.wait(0.02)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        assert wait_for(lambda: len(gaze.all()) >= 60 and len(maps.all()) >= 10, timeout_s=20.0), (
            len(gaze.all()),
            len(maps.all()),
        )
    finally:
        stop.set()
        feeder.join(timeout=2.0)
        tracker.stop()
        device.stop()
        sim_cfg.undeclare()
    points = [g for g in gaze.all() if g.on_surface]
    assert len(points) > 30
    assert all(0.0 <= g.x <= 1.0 and 0.0 <= g.y <= 1.0 for g in points)
    assert len({(round(g.x, 3), round(g.y, 3)) for g in points}) > 3  # it moves its eyes
    # every map is a fovea around a gaze point the operator published
    w, h = f.rgb.shape[1], f.rgb.shape[0]
    uvs = np.array([gaze_pixel(g.x, g.y, w, h) for g in points])
    for m in maps.all():
        assert m.source == "gaze"
        r, c = np.unravel_index(np.argmax(m.saliency), m.saliency.shape)
        assert np.min(np.hypot(uvs[:, 0] - c, uvs[:, 1] - r)) <= 1.0
