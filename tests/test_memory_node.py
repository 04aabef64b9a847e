"""Memory service through Zenoh: rise and decay, queries, bad input, snapshots, process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import msgpack
import numpy as np
import pytest

from common.keys import Keys
from common.schema import AttentivenessMap, Odometry, VisibleCells
from services.memory.config import MemoryConfig
from services.memory.node import MemoryNode
from tests.kit import Putter, start_service_thread, wait_for

KEYS = Keys()
RES = 0.02
OBSTACLE = np.array([[50 + a, b] for a in range(5) for b in range(5)], np.int32)  # x ~ 1 m
WALL = np.array([[150, b] for b in range(-100, 100)], np.int32)  # x = 3 m


def visible(stamp, seq, with_obstacle, camera_xy=(0.0, 0.0)):
    cells = np.concatenate([OBSTACLE, WALL]) if with_obstacle else WALL
    sal = np.full(len(cells), 0.2, np.float32)
    if with_obstacle:
        sal[: len(OBSTACLE)] = 0.9
    return VisibleCells(
        stamp=stamp, seq=seq, resolution_m=RES, cells=cells, saliency=sal, camera_xy=camera_xy
    )


def get_one(session, selector):
    """The reply to a get, polling while no queryable is reachable yet (a node just
    started: its queryable's route may not have reached this session)."""
    return wait_for(
        lambda: next(iter(session.get(selector, timeout=3.0)), None),
        10.0,
        what=f"a reply to {selector}",
    )


def get_json(session, selector):
    rep = get_one(session, f"{KEYS.map_attentiveness}?{selector}")
    if rep.ok is None:
        raise ValueError(rep.err.payload.to_bytes().decode())
    return json.loads(rep.ok.payload.to_bytes())


def point(session, x, y):
    return get_json(session, f"x={x};y={y};format=json")


def wait_map_time(session, stamp):
    def reached():
        try:
            return point(session, 0, 0)["stamp"] == pytest.approx(stamp)
        except TimeoutError:
            return False

    wait_for(reached, 15.0, what=f"map time {stamp}")


@pytest.fixture
def memory(zenoh_router, request):
    cfg = getattr(request, "param", None) or MemoryConfig()
    handle = start_service_thread(MemoryNode, cfg, zenoh_router)
    yield handle
    handle.stop()


def test_attentiveness_rises_in_view_then_decays(memory, zsession):
    s = Putter(zsession())
    seen = []
    s.declare_subscriber(
        KEYS.map_attentiveness,
        lambda smp: seen.append(AttentivenessMap.decode(smp.payload.to_bytes())),
    )
    x, y = 51 * RES + 0.01, 2 * RES + 0.01  # an obstacle cell
    seq = 0
    values = []
    for stop in (0.3, 1.0):  # obstacle in view
        while seq * 0.1 <= stop + 1e-9:
            s.put(KEYS.map_visible, visible(seq * 0.1, seq, True).encode())
            seq += 1
        wait_map_time(s, (seq - 1) * 0.1)
        values.append(point(s, x, y)["value"])
    assert 0.0 < values[0] < values[1] <= 1.0
    t_in = (seq - 1) * 0.1
    for _ in range(20):  # obstacle out of view, 2 s
        s.put(KEYS.map_visible, visible(seq * 0.1, seq, False).encode())
        seq += 1
    t_out = (seq - 1) * 0.1
    wait_map_time(s, t_out)
    v_out = point(s, x, y)["value"]
    assert v_out == pytest.approx(values[1] * 0.96 ** round((t_out - t_in) / 0.1), rel=1e-4)
    # the 10 Hz window around the robot shows the same value
    wait_for(lambda: seen and seen[-1].stamp == pytest.approx(t_out), 5.0, what="window")
    m = seen[-1]
    col = int(round((x - m.origin[0]) / RES - 0.5))
    row = int(round((y - m.origin[1]) / RES - 0.5))
    assert m.data[row, col] == pytest.approx(v_out, rel=1e-4)
    assert m.data.shape == (400, 400)  # window_m = 8 at 2 cm


def test_window_whole_and_msgpack_replies(memory, zsession):
    s = Putter(zsession())
    s.put(KEYS.map_visible, visible(0.0, 0, True).encode())
    wait_map_time(s, 0.0)
    win = get_json(s, "x0=0.9;y0=-0.1;x1=1.2;y1=0.2;format=json")
    data = np.array(win["data"])
    assert data.shape == (win["height"], win["width"]) == (15, 15)
    assert data.max() > 0 and win["origin"] == pytest.approx([0.9, -0.1])
    rep = get_one(s, KEYS.map_attentiveness)
    whole = AttentivenessMap.decode(rep.ok.payload.to_bytes())
    assert whole.data.shape[1] * RES >= 3.0 - 1.0  # spans obstacle to wall
    assert whole.data.max() > 0


@pytest.mark.parametrize(
    "selector",
    [
        "x=1",
        "x0=0;y0=0;x1=1",
        "x=abc;y=0",
        "x0=1;y0=0;x1=0;y1=1",
        "bogus=1",
        "format=yaml",
        "x=inf;y=0",
    ],
)
def test_malformed_parameters_get_an_error_reply(memory, zsession, selector):
    s = Putter(zsession())
    with pytest.raises(ValueError, match="bad parameters"):
        get_json(s, selector)


def test_too_large_query_is_refused(zenoh_router, zsession):
    h = start_service_thread(MemoryNode, MemoryConfig(max_query_cells=1000), zenoh_router)
    try:
        s = Putter(zsession())
        with pytest.raises(ValueError, match="max_query_cells"):
            get_json(s, "x0=0;y0=0;x1=10;y1=10")
    finally:
        h.stop()


def test_bad_input_is_rejected_and_the_map_kept(memory, zsession):
    s = Putter(zsession())
    s.put(KEYS.map_visible, visible(0.0, 0, True).encode())
    wait_map_time(s, 0.0)
    before = point(s, 1.01, 0.01)["value"]
    nan = visible(0.1, 1, True).to_dict()
    sal = np.full(len(OBSTACLE) + len(WALL), np.nan, np.float32)
    nan["saliency"] = {"dtype": "<f4", "shape": [len(sal)], "data": sal.tobytes()}
    s.put(KEYS.map_visible, msgpack.packb(nan))
    short = visible(0.2, 2, True).to_dict()
    short["saliency"] = {"dtype": "<f4", "shape": [3], "data": np.zeros(3, np.float32).tobytes()}
    s.put(KEYS.map_visible, msgpack.packb(short))
    s.put(KEYS.map_visible, b"\x93not msgpack at all")
    s.put(
        KEYS.map_visible,
        VisibleCells(
            stamp=0.3, seq=3, resolution_m=0.05, cells=OBSTACLE, saliency=np.ones(25, np.float32)
        ).encode(),
    )

    def counters():
        rep = get_one(s, KEYS.config("memory") + "?format=json")
        return json.loads(rep.ok.payload.to_bytes())["counters"]

    def rejected_all():
        c = counters()
        dec = c["inputs"][KEYS.map_visible]["decode_errors"]
        return dec >= 3 and c["custom"].get(f"rejected:{KEYS.map_visible}", 0) >= 1

    wait_for(rejected_all, 5.0, what="rejections counted")
    after = point(s, 1.01, 0.01)
    assert after["value"] == pytest.approx(before) and after["stamp"] == 0.0


def test_snapshot_restores_the_map_and_corrupt_one_is_ignored(zenoh_router, zsession, tmp_path):
    path = str(tmp_path / "memory.snapshot")
    cfg = MemoryConfig(snapshot_path=path, snapshot_period_s=0.2)
    h = start_service_thread(MemoryNode, cfg, zenoh_router)
    s = Putter(zsession())
    try:
        for k in range(5):
            s.put(KEYS.map_visible, visible(0.1 * k, k, True).encode())
        wait_map_time(s, 0.4)
        value = point(s, 1.01, 0.01)["value"]
        wait_for(lambda: os.path.exists(path), 5.0, what="periodic snapshot")
    finally:
        h.stop()  # writes the final snapshot
    h = start_service_thread(MemoryNode, cfg, zenoh_router)
    try:
        restored = point(s, 1.01, 0.01)
        assert restored["value"] == pytest.approx(value) and restored["stamp"] == pytest.approx(0.4)
    finally:
        h.stop()
    with open(path, "r+b") as f:  # damage it
        f.seek(20)
        f.write(b"\x00" * 64)
    h = start_service_thread(MemoryNode, cfg, zenoh_router)
    try:
        assert h.node.counters.snapshot()["custom"]["snapshot_rejected"] == 1
        assert point(s, 1.01, 0.01)["value"] == 0.0
    finally:
        h.node.cfg = MemoryConfig()  # keep the damaged file as is
        h.stop()


def test_process_starts_serves_and_exits_cleanly_on_sigint(zenoh_router, zsession):
    s = Putter(zsession())
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.memory", "--connect", zenoh_router],
        cwd=os.path.dirname(os.path.dirname(__file__)),
        start_new_session=True,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for(
            lambda: list(s.liveliness().get(KEYS.alive("memory"), timeout=1.0)),
            20.0,
            what="memory alive",
        )
        s.put(KEYS.map_visible, visible(0.0, 0, True).encode())
        wait_map_time(s, 0.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.parametrize("memory", [MemoryConfig(position_source="odom")], indirect=True)
def test_window_follows_odometry_and_survives_a_clock_reset(memory, zsession):
    s = Putter(zsession())
    seen = []
    s.declare_subscriber(
        KEYS.map_attentiveness,
        lambda smp: seen.append(AttentivenessMap.decode(smp.payload.to_bytes())),
    )
    s.put(
        KEYS.odom,
        Odometry(
            stamp=100.0,
            seq=1,
            position=(10.0, -4.0, 0.0),
            orientation=(1.0, 0.0, 0.0, 0.0),
            linear_velocity=(0.0, 0.0, 0.0),
            angular_velocity=(0.0, 0.0, 0.0),
        ).encode(),
    )
    s.put(KEYS.map_visible, visible(100.0, 1, True, camera_xy=(0.0, 0.0)).encode())
    wait_map_time(s, 100.0)
    wait_for(lambda: seen and seen[-1].stamp == 100.0, 5.0, what="window")
    assert seen[-1].origin == pytest.approx((6.0, -8.0))  # 8 m window centred on odometry
    value = point(s, 1.01, 0.01)["value"]
    s.put(KEYS.map_visible, visible(0.5, 2, False).encode())  # simulator restarted its clock
    wait_map_time(s, 0.5)
    assert point(s, 1.01, 0.01)["value"] == pytest.approx(value * 0.96, rel=1e-4)
    rep = get_one(s, KEYS.config("memory") + "?format=json")
    assert json.loads(rep.ok.payload.to_bytes())["counters"]["custom"]["clock_resets"] == 1
