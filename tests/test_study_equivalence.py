"""The lockstep chain and the distributed services agree on the same recorded input.

A short drive is recorded from the simulator (RGB-D frames with their poses, and
odometry). The same frames go (a) through the lockstep chain of
services/study/pipeline.py and (b) over Zenoh through the saliency, mapper, memory
and haptics services. Both must give the same attentiveness map and, for the same
odometry, the same force.

Both paths run the same step objects (SaliencyStep, MapperStep, MemoryStep,
HapticsStep), so this checks the transport: encoding and decoding, the mapper's
join of frames with their saliency, the publication of the windows, the haptics
loop; not two copies of the logic.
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
    HapticForce,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SchemaError,
)
from services.haptics.config import HapticsConfig
from services.haptics.core import HapticsStep
from services.haptics.node import HapticsNode
from services.mapper.config import MapperConfig
from services.mapper.node import MapperNode
from services.memory.config import MemoryConfig
from services.memory.node import MemoryNode
from services.saliency.config import SaliencyConfig
from services.saliency.node import SaliencyNode
from services.study.pipeline import Configs, Perception
from tests.kit import start_service_thread, wait_for

os.environ.setdefault("MUJOCO_GL", "egl")
KEYS = Keys("eq")


@pytest.fixture(scope="module")
def recording():
    """Twelve frames (1.2 s at 10 Hz) of a drive toward the first workstation of E1."""
    from services.sim.core import SimCore, SimSettings
    from services.sim.render import CameraSpec

    core = SimCore("e1_hallway", SimSettings(camera=CameraSpec(width_px=96, height_px=72)))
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


def configs() -> Configs:
    return Configs(
        saliency=SaliencyConfig(),
        mapper=MapperConfig(occupancy_period_s=0.2),
        memory=MemoryConfig(publish_period_s=0.05),
        haptics=HapticsConfig(),
    )


def test_lockstep_and_services_agree(recording, zenoh_router, zsession):
    frames, odoms = recording
    cfg = configs()

    # (a) lockstep
    lock = Perception(cfg)
    for f in frames:
        lock.frame(f.stamp_s, f.rgb, f.depth, f.K, f.T_world_camera)
    lock_attn, lock_origin, _ = lock.attentiveness_window()
    lock_occ, lock_occ_origin, _ = lock.occupancy_window()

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
    try:
        s = zsession()
        for name in ("saliency", "mapper", "memory", "haptics"):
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

        # the same force for the same odometry
        o = odoms[-1]
        step = HapticsStep(cfg.haptics)
        step.occupancy(lock_occ, lock_occ_origin, cfg.mapper.resolution_m, 0.0)
        step.attentiveness(lock_attn, lock_origin, cfg.memory.resolution_m, 0.0)
        step.odometry(0.0, o.position, o.orientation, o.linear_velocity, 0.0)
        expected = step.tick(0.0)
        assert expected.attentiveness_ok and expected.n_obstacles > 0
        assert np.hypot(*expected.force) > 0.1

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
