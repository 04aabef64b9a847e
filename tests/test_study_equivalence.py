"""The lockstep chain and the distributed services agree on the same recorded input.

A short drive is recorded from the simulator (RGB-D frames with their poses, and
odometry). The same frames go (a) through the lockstep chain of
services/study/pipeline.py and (b) over Zenoh through the saliency, mapper, memory
haptics and device services. Both must give the same attentiveness map and, for the
same odometry and handle position, the same haptic force and the same force on the
device.

Both paths run the same step objects (SaliencyStep, MapperStep, MemoryStep,
HapticsStep, DeviceStep's I/O cycle), so this checks the transport: encoding and
decoding, the mapper's join of frames with their saliency, the publication of the
windows, the haptics loop, the device's force subscription and I/O loop; not two copies
of the logic.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from ame.tools import get_one, service_status
from common.keys import Keys
from common.schema import (
    AttentivenessMap,
    DeviceState,
    HapticForce,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SchemaError,
)
from services.device.backends import DeviceBackend
from services.device.config import DeviceConfig
from services.device.node import DeviceNode
from services.haptics.config import HapticsConfig
from services.haptics.node import HapticsNode
from services.mapper.config import MapperConfig
from services.mapper.node import MapperNode
from services.memory.config import MemoryConfig
from services.memory.node import MemoryNode
from services.saliency.config import SaliencyConfig
from services.saliency.node import SaliencyNode
from services.study.chain import HapticDevice
from services.study.pipeline import ChainParams, Perception
from tests.kit import start_service_thread, wait_for

os.environ.setdefault("MUJOCO_GL", "egl")
KEYS = Keys("eq")
HANDLE = (0.012, -0.02, 0.004)  # the handle, held still, off centre (the spring pulls)


class HeldHandle(DeviceBackend):
    """A handle held still at ``position``; renders what it is told (device frame, N)."""

    name = "held"

    def __init__(self, position=HANDLE):
        self.pos, self.force = tuple(position), (0.0, 0.0, 0.0)

    def update(self, now_s: float) -> bool:
        return True

    def position(self) -> tuple:
        return self.pos

    def write_force(self, force_xyz) -> None:
        self.force = tuple(float(v) for v in force_xyz)

    def rendered_force(self) -> tuple:
        return self.force


@pytest.fixture(scope="module")
def recording():
    """Twelve frames (1.2 s at 10 Hz) of a drive toward the first workstation of E1."""
    from services.sim.core import SimCore, SimCoreParams
    from services.sim.render import CameraSpec

    core = SimCore("e1_hallway", SimCoreParams(camera=CameraSpec(width_px=96, height_px=72)))
    core.place((7.1, 0.1), 20.0)
    frames, odoms = [], []
    for _ in range(12):
        core.step(0.3, 0.0, 0.1)
        f = core.render()
        o = core.odometry()
        frames.append(f)
        odoms.append(o)
    core.close()
    return frames, odoms


def configs() -> ChainParams:
    return ChainParams(
        saliency=SaliencyConfig(),
        mapper=MapperConfig(occupancy_period_s=0.2),
        memory=MemoryConfig(publish_period_s=0.05),
        haptics=HapticsConfig(),
        device=DeviceConfig(),
    )


def test_lockstep_and_services_agree(recording, zenoh_router, zsession):
    frames, odoms = recording
    cfg = configs()

    # (a) lockstep
    lock = Perception(cfg)
    for f in frames:
        lock.frame(f.stamp_s, f.rgb, f.depth, f.K, f.T_world_camera)
    lock_attn_win, lock_occ_win = lock.attentiveness_window(), lock.occupancy_window()
    lock_attn, lock_origin, _ = lock_attn_win
    lock_occ, lock_occ_origin, _ = lock_occ_win

    # (b) the services over Zenoh
    nodes = [
        start_service_thread(cls, c, zenoh_router, robot="eq")
        for cls, c in (
            (SaliencyNode, cfg.saliency),
            (MapperNode, cfg.mapper),
            (MemoryNode, cfg.memory),
            (HapticsNode, cfg.haptics),
        )
    ]
    nodes.append(
        start_service_thread(DeviceNode, cfg.device, zenoh_router, robot="eq", backend=HeldHandle())
    )
    try:
        s = zsession()
        for name in ("saliency", "mapper", "memory", "haptics", "device"):
            wait_for(lambda n=name: _status(s, n), timeout_s=10, what=f"{name} up")
        got = {}

        def keep(kind, cls):
            def cb(sample):
                try:
                    got[kind] = cls.decode(sample.payload.to_bytes())
                except SchemaError:
                    pass

            return cb

        subs = [
            s.declare_subscriber(KEYS.map_occupancy, keep("occ", OccupancyGrid)),
            s.declare_subscriber(KEYS.map_attentiveness, keep("attn", AttentivenessMap)),
            s.declare_subscriber(KEYS.haptics_force, keep("force", HapticForce)),
            s.declare_subscriber(KEYS.device_state, keep("device", DeviceState)),
        ]
        for k, f in enumerate(frames):
            s.put(
                KEYS.camera_rgbd,
                RgbdFrame(
                    f.stamp_s, k, f.width, f.height, f.K, f.rgb, f.depth, f.T_world_camera
                ).encode(),
            )
            # one frame at a time, so that no frame is dropped as stale
            wait_for(lambda k=k: _updates(s) >= k + 1, timeout_s=20, what=f"frame {k} mapped")
        last = frames[-1].stamp_s
        wait_for(
            lambda: "attn" in got and got["attn"].stamp == last,
            timeout_s=10,
            what="attentiveness of the last frame",
        )
        wait_for(
            lambda: "occ" in got and got["occ"].stamp == last,
            timeout_s=10,
            what="occupancy of the last frame",
        )

        # the same attentiveness map
        np.testing.assert_allclose(got["attn"].origin, lock_origin, atol=1e-9)
        np.testing.assert_allclose(got["attn"].data, lock_attn, rtol=1e-6, atol=1e-7)
        assert float(lock_attn.max()) > 0.05  # the scene was attended to at all
        whole = AttentivenessMap.decode(get_one(s, KEYS.map_attentiveness))
        assert whole.data.max() == pytest.approx(float(lock_attn.max()), rel=1e-6)
        np.testing.assert_array_equal(got["occ"].data, lock_occ)
        np.testing.assert_allclose(got["occ"].origin, lock_occ_origin, atol=1e-9)

        # the same force for the same odometry, on the same handle: the study's chain
        o = odoms[-1]
        chain = HapticDevice(cfg.haptics, cfg.device, HeldHandle())
        chain.haptics.occupancy(lock_occ_win, 0.0)
        chain.haptics.attentiveness(lock_attn_win, 0.0)
        chain.haptics.odometry(0.0, o.position, o.orientation, o.linear_velocity, 0.0)
        chain.start(0.0)
        lock_tick = chain.tick(0.001, 0.001)
        expected = lock_tick.haptics
        assert expected.attentiveness_ok and expected.n_obstacles > 0
        assert np.hypot(*expected.force) > 0.1
        lock_device = np.asarray(lock_tick.sample.force)
        spring = chain.mapping.base_force(HANDLE, (0.0, 0.0, 0.0))
        assert np.linalg.norm(lock_device - spring) > 0.1  # the repulsion reached the device
        assert lock_tick.command.reason is None

        def force_matches():
            s.put(
                KEYS.odom,
                Odometry(
                    time.time(), 1, o.position, o.orientation, o.linear_velocity, o.angular_velocity
                ).encode(),
            )
            f = got.get("force")
            return (
                f is not None
                and f.status == "ok"
                and f.attentiveness_ok
                and np.allclose(f.force, expected.force, rtol=1e-5, atol=1e-6)
            )

        wait_for(
            force_matches,
            timeout_s=10,
            period_s=0.05,
            what=f"service force {got.get('force')} == lockstep {expected.force}",
        )

        def device_matches():
            force_matches()  # keep the odometry, and so the haptic force, fresh
            d = got.get("device")
            return (
                d is not None
                and d.ok
                and np.allclose(d.position, HANDLE)
                and np.allclose(d.force, lock_device, rtol=1e-5, atol=1e-6)
            )

        wait_for(
            device_matches,
            timeout_s=10,
            period_s=0.05,
            what=f"device service force {got.get('device')} == lockstep {lock_device}",
        )
        for sub in subs:
            sub.undeclare()
    finally:
        for n in reversed(nodes):
            n.stop()


def _status(session, name):
    try:
        return service_status(session, KEYS, name, timeout_s=1.0)
    except RuntimeError:
        return None


def _updates(session) -> int:
    st = _status(session, "memory")
    return 0 if st is None else st["counters"]["custom"].get("updates", 0)
