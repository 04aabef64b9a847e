"""Mapper service through Zenoh: seq join, poses from odometry, occupancy, and the
mapper + memory chain (a salient box rises in view and decays once occluded)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys

import msgpack
import numpy as np
import pytest

from common.keys import Keys
from common.schema import OccupancyGrid, Odometry, RgbdFrame, SaliencyMap, VisibleCells
from services.mapper.config import MapperConfig
from services.mapper.core import MapperParams, Reprojector
from services.mapper.node import MapperNode
from services.mapper.scene import Box, intrinsics, look_at, render
from services.memory.config import MemoryConfig
from services.memory.node import MemoryNode
from tests.kit import Putter, start_service_thread, wait_for

KEYS = Keys()
W, H = 120, 90
K = intrinsics(W, H)
WALL = Box((2.0, 0.3, 0.0), (2.2, 1.7, 1.4), 0.2)  # taller than the camera
TARGET = Box((3.0, 0.8, 0.0), (3.4, 1.2, 0.5), 0.9)  # salient box behind the wall
POSE_SEE = look_at((0.0, -2.0, 0.6), math.atan2(3.0, 3.2))  # sees the box past the wall
POSE_HIDDEN = look_at((0.0, 1.0, 0.6), 0.0)  # the wall hides the box


def frame(seq, stamp, T, with_pose=True, sal_scale=1):
    depth, sal = render([WALL, TARGET], T, K, W, H)
    f = RgbdFrame(
        stamp=stamp,
        seq=seq,
        width=W,
        height=H,
        K=K,
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth,
        T_world_camera=T if with_pose else None,
    )
    s = SaliencyMap(
        stamp=stamp,
        seq=seq,
        source="itti",
        saliency=np.ascontiguousarray(sal[::sal_scale, ::sal_scale]),
    )
    return f, s


def in_target(cells, res=0.02):
    x = (cells[:, 0] + 0.5) * res
    y = (cells[:, 1] + 0.5) * res
    return (x > 3.0) & (x < 3.4) & (y > 0.8) & (y < 1.2)


class Listener:
    def __init__(self, session, key, cls):
        self.msgs = []
        self.sub = session.declare_subscriber(
            key, lambda smp: self.msgs.append(cls.decode(smp.payload.to_bytes()))
        )

    def seqs(self):
        return [m.seq for m in self.msgs]


def get_one(session, selector):
    """The reply to a get, polling while no queryable is reachable yet."""
    return wait_for(
        lambda: next(iter(session.get(selector, timeout=3.0)), None),
        10.0,
        what=f"a reply to {selector}",
    )


def counters(session, service):
    rep = get_one(session, KEYS.config(service) + "?format=json")
    return json.loads(rep.ok.payload.to_bytes())["counters"]["custom"]


@pytest.fixture
def mapper(zenoh_router, request):
    cfg = getattr(request, "param", None) or MapperConfig(
        join_timeout_s=0.3, occupancy_period_s=0.1
    )
    h = start_service_thread(MapperNode, cfg, zenoh_router)
    yield h
    h.stop()


def send(session, f, s):
    session.put(KEYS.camera_rgbd, f.encode())
    if s is not None:
        session.put(KEYS.saliency, s.encode())


def test_frames_are_joined_by_seq_and_mapped(mapper, zsession):
    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    f, s = frame(7, 1.5, POSE_SEE, sal_scale=3)  # saliency at a third of the size
    z.put(KEYS.saliency, s.encode())  # saliency may arrive first
    z.put(KEYS.camera_rgbd, f.encode())
    wait_for(lambda: vis.msgs, 10.0, what="VisibleCells")
    m = vis.msgs[0]
    assert m.seq == 7 and m.stamp == 1.5 and m.camera_xy == pytest.approx((0.0, -2.0))
    want = Reprojector(MapperConfig()).project(f.depth, K, POSE_SEE, s.saliency)
    assert np.array_equal(m.cells, want.cells)
    assert np.allclose(m.saliency, want.saliency)
    assert in_target(m.cells).sum() > 10
    wait_for(lambda: occ.msgs, 10.0, what="OccupancyGrid")
    g = occ.msgs[-1]
    assert g.data.shape == (1000, 1000) and (g.data == 100).any() and (g.data == 0).any()
    # get: a window around the wall face, and one cell
    rep = get_one(z, KEYS.map_occupancy + "?x0=1.9;y0=0.9;x1=2.1;y1=1.1")
    win = OccupancyGrid.decode(rep.ok.payload.to_bytes())
    assert win.origin == pytest.approx((1.9, 0.9)) and (win.data == 100).any()
    rep = get_one(z, KEYS.map_occupancy + "?x=1.0;y=-0.5;format=json")
    assert json.loads(rep.ok.payload.to_bytes())["value"] == 0  # floor in view: free


def test_frame_without_saliency_is_dropped_never_guessed(mapper, zsession):
    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    f, _ = frame(1, 0.1, POSE_SEE)
    send(z, f, None)
    wait_for(
        lambda: counters(z, "mapper").get("dropped_no_saliency", 0) == 1, 10.0, what="join timeout"
    )
    late = SaliencyMap(stamp=0.1, seq=1, source="itti", saliency=np.ones((H, W), np.float32))
    z.put(KEYS.saliency, late.encode())  # too late: no frame to pair with
    f2, s2 = frame(2, 0.2, POSE_SEE)
    send(z, f2, s2)
    wait_for(lambda: vis.msgs, 10.0, what="VisibleCells")
    assert vis.seqs() == [2]


def odom(stamp, x, y, yaw):
    return Odometry(
        stamp=stamp,
        seq=0,
        position=(x, y, 0.0),
        orientation=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
        linear_velocity=(0.0, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
    )


def test_pose_from_interpolated_odometry_and_extrinsic(mapper, zsession):
    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    cfg = MapperConfig()
    base_T_cam = np.array(cfg.base_T_camera).reshape(4, 4)
    # odometry at 0.0 and 0.1 s: the base moves from x = -0.1 to x = 0.1; frame at 0.05
    z.put(KEYS.odom, odom(0.0, -0.1, 0.0, 0.0).encode())
    z.put(KEYS.odom, odom(0.1, 0.1, 0.0, 0.0).encode())
    T_base = np.eye(4)
    T_cam = T_base @ base_T_cam
    f, s = frame(3, 0.05, T_cam, with_pose=False)
    wait_for(lambda: counters(z, "mapper") is not None, 5.0)
    send(z, f, s)
    wait_for(lambda: vis.msgs, 10.0, what="VisibleCells from an odometry pose")
    want = Reprojector(MapperParams()).project(f.depth, K, T_cam, s.saliency)
    assert vis.msgs[0].camera_xy == pytest.approx((T_cam[0, 3], T_cam[1, 3]))
    assert np.array_equal(vis.msgs[0].cells, want.cells)
    # a frame far from any odometry sample is dropped with a warning
    f, s = frame(4, 5.0, T_cam, with_pose=False)
    send(z, f, s)
    wait_for(
        lambda: counters(z, "mapper").get("dropped_no_pose", 0) == 1, 10.0, what="dropped_no_pose"
    )
    assert vis.seqs() == [3]


def test_bad_frames_are_rejected_and_the_map_kept(mapper, zsession):
    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    f, s = frame(1, 0.1, POSE_SEE)
    send(z, f, s)
    wait_for(lambda: vis.msgs, 10.0, what="first frame mapped")
    sel = KEYS.map_occupancy + "?x0=0;y0=-3;x1=4;y1=2"

    def grid():
        return OccupancyGrid.decode(get_one(z, sel).ok.payload.to_bytes()).data

    before = grid()

    def counters_json():
        rep = get_one(z, KEYS.config("mapper") + "?format=json")
        return json.loads(rep.ok.payload.to_bytes())["counters"]

    skew = POSE_SEE.copy()
    skew[:3, :3] *= 2.0  # not a rotation
    f2, s2 = frame(2, 0.2, POSE_SEE)
    send(z, RgbdFrame(**{**f2.__dict__, "T_world_camera": skew}), s2)
    wait_for(
        lambda: counters_json()["custom"].get(f"rejected:{KEYS.camera_rgbd}", 0) == 1,
        10.0,
        what="non-rigid pose rejected",
    )
    f3, s3 = frame(3, 0.3, POSE_SEE)  # its saliency is NaN: undecodable
    bad_sal = s3.to_dict()
    nan = np.full((H, W), np.nan, np.float32)
    bad_sal["saliency"] = {"dtype": "<f4", "shape": [H, W], "data": nan.tobytes()}
    z.put(KEYS.camera_rgbd, f3.encode())
    z.put(KEYS.saliency, msgpack.packb(bad_sal))
    wait_for(
        lambda: counters_json()["custom"].get("dropped_no_saliency", 0) == 1,
        10.0,
        what="frame without usable saliency dropped",
    )
    assert counters_json()["inputs"][KEYS.saliency]["decode_errors"] == 1
    z.put(KEYS.camera_rgbd, b"garbage")
    wait_for(
        lambda: counters_json()["inputs"][KEYS.camera_rgbd]["decode_errors"] == 1,
        10.0,
        what="garbage frame counted",
    )
    assert vis.seqs() == [1]
    assert np.array_equal(grid(), before)


def test_malformed_query_gets_an_error_reply(mapper, zsession):
    z = Putter(zsession())
    rep = get_one(z, KEYS.map_occupancy + "?x0=1;y0=oops;x1=2;y1=2")
    assert rep.ok is None and b"not a number" in rep.err.payload.to_bytes()


def test_salient_box_rises_in_view_and_decays_once_occluded(zenoh_router, zsession):
    mapper = start_service_thread(MapperNode, MapperConfig(), zenoh_router)
    memory = start_service_thread(MemoryNode, MemoryConfig(), zenoh_router)
    try:
        z = Putter(zsession())
        vis = Listener(z, KEYS.map_visible, VisibleCells)
        see, hidden = frame(0, 0.0, POSE_SEE), frame(0, 0.0, POSE_HIDDEN)

        def step(k, pair):
            f, s = pair
            f = RgbdFrame(**{**f.__dict__, "seq": k, "stamp": 0.1 * k})
            s = SaliencyMap(**{**s.__dict__, "seq": k, "stamp": 0.1 * k})
            send(z, f, s)
            wait_for(lambda: k in vis.seqs(), 10.0, what=f"VisibleCells {k}")
            return vis.msgs[-1]

        def target_value(stamp):
            def ready():
                rep = list(
                    z.get(
                        KEYS.map_attentiveness
                        + "?x0=3.0;y0=0.8;x1=3.4;y1=1.2&format=json".replace("&", ";"),
                        timeout=3.0,
                    )
                )
                if not rep or rep[0].ok is None:
                    return None
                body = json.loads(rep[0].ok.payload.to_bytes())
                return body if body["stamp"] == pytest.approx(stamp) else None

            return np.array(wait_for(ready, 10.0, what=f"map at {stamp}")["data"])

        for k in range(10):  # 1 s looking at the box
            m = step(k, see)
            assert in_target(m.cells).any()
        seen = target_value(0.9)
        assert seen.max() > 0.3
        for k in range(10, 20):  # 1 s with the wall in between
            m = step(k, hidden)
            assert not in_target(m.cells).any()  # occluded: not visible
        later = target_value(1.9)
        hit = seen > 0
        assert np.allclose(later[hit], seen[hit] * 0.96**10, rtol=1e-4)
    finally:
        memory.stop()
        mapper.stop()


def test_process_exits_cleanly_on_sigterm(zenoh_router, zsession):
    z = Putter(zsession())
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.mapper", "--connect", zenoh_router],
        cwd=os.path.dirname(os.path.dirname(__file__)),
        start_new_session=True,
    )
    try:
        wait_for(
            lambda: list(z.liveliness().get(KEYS.alive("mapper"), timeout=1.0)),
            20.0,
            what="mapper alive",
        )
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_out_of_order_frames_dropped_and_clock_reset_accepted(mapper, zsession):
    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    send(z, *frame(1, 5.0, POSE_SEE))
    wait_for(lambda: vis.seqs() == [1], 10.0, what="frame 1")
    send(z, *frame(2, 4.5, POSE_SEE))  # older than the last mapped frame
    wait_for(
        lambda: counters(z, "mapper").get("dropped_out_of_order", 0) == 1,
        10.0,
        what="out-of-order frame dropped",
    )
    send(z, *frame(3, 0.1, POSE_SEE))  # the source clock restarted
    wait_for(lambda: vis.seqs() == [1, 3], 10.0, what="frame after the clock reset")
    assert counters(z, "mapper")["clock_resets"] == 1


@pytest.mark.parametrize(
    "mapper",
    [MapperConfig(join_timeout_s=0.3, occupancy_period_s=0.1, occupancy_source="external")],
    indirect=True,
)
def test_external_occupancy_source_maps_visible_cells_and_publishes_no_occupancy(mapper, zsession):
    import time

    z = Putter(zsession())
    vis = Listener(z, KEYS.map_visible, VisibleCells)
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    f, s = frame(3, 2.0, POSE_SEE)
    send(z, f, s)
    wait_for(lambda: vis.msgs, 10.0, what="VisibleCells")
    assert in_target(vis.msgs[0].cells).sum() > 10  # saliency still mapped
    # five occupancy periods later still no grid, and nobody answers a get for one
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        assert not occ.msgs, "the mapper published occupancy with an external source"
        time.sleep(0.05)
    assert not list(z.get(KEYS.map_occupancy, timeout=0.5))
    assert mapper.node.occ.grid.n_tiles == 0  # nothing built either
