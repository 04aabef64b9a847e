"""Haptics node through real Zenoh sessions: modes, fail-safe, bad input, process lifecycle."""

from __future__ import annotations

import math
import os
import threading
import time

import msgpack
import numpy as np
import pytest

from common.keys import Keys
from common.schema import (
    AttentivenessMap,
    HapticForce,
    HapticModeCommand,
    OccupancyGrid,
    Odometry,
    VelocityCommand,
)
from services.device.config import DeviceConfig
from services.device.node import DeviceNode
from services.haptics.config import HapticsConfig
from services.haptics.node import HapticsNode
from tests.kit import interrupt, service_process, start_service_thread, wait_for

K = Keys()
RES = 0.05
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def wall_grid() -> OccupancyGrid:
    data = np.zeros((60, 60), np.int8)  # 3 m x 3 m, origin (-1.5, -1.5)
    data[:, 40] = 100  # wall at x = 0.525: 0.525 m ahead of a robot at the origin
    return OccupancyGrid(stamp=time.time(), seq=1, resolution_m=RES, origin=(-1.5, -1.5), data=data)


def attn_map(value: float) -> AttentivenessMap:
    return AttentivenessMap(
        stamp=time.time(),
        seq=1,
        resolution_m=RES,
        origin=(-1.5, -1.5),
        data=np.full((60, 60), value, np.float32),
    )


def odom(seq: int, vx: float = 0.0) -> Odometry:
    return Odometry(
        stamp=time.time(),
        seq=seq,
        position=(0.0, 0.0, 0.0),
        orientation=(1.0, 0.0, 0.0, 0.0),
        linear_velocity=(vx, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
    )


class Repeater:
    """Publishes make(seq) on key every period_s until stop() (a stand-in service)."""

    def __init__(self, session, key, make, period_s):
        self._s, self._key, self._make, self._period = session, key, make, period_s
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        seq = 0
        while not self._stop.is_set():
            seq += 1
            self._s.put(self._key, self._make(seq).encode())
            self._stop.wait(self._period)

    def stop(self):
        self._stop.set()
        self._t.join(2.0)


class Latest:
    """Keeps the latest decoded message and a count."""

    def __init__(self, session, key, cls):
        self.msg, self.count, self._cls = None, 0, cls
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        self.msg = self._cls.decode(sample.payload.to_bytes())
        self.count += 1


def cfg(**kw) -> HapticsConfig:
    base = {"odom_stale_s": 0.3, "attentiveness_stale_s": 0.5, "occupancy_stale_s": 5.0}
    base.update(kw)
    return HapticsConfig(**base)


@pytest.fixture
def haptics(zenoh_router):
    node = start_service_thread(HapticsNode, cfg(), zenoh_router)
    yield node
    node.stop()


def test_force_stream_modes_and_gpf(haptics, zsession):
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    wait_for(lambda: forces.msg and forces.msg.status == "no_odom", what="no_odom force")
    rep = Repeater(s, K.odom, odom, 0.02)
    try:
        s.put(K.map_occupancy, wall_grid().encode())
        wait_for(
            lambda: forces.msg.status == "ok" and forces.msg.force[0] < -1.0,
            what="repulsion from the wall ahead",
        )
        m = forces.msg
        assert m.mode == "amgpf" and not m.attentiveness_ok and m.force == m.force_gpf
        assert m.n_obstacles > 0 and abs(m.force[1]) < 1e-9
        s.put(K.haptics_mode, "lh")
        wait_for(lambda: forces.msg.mode == "lh", what="LH mode")
        assert forces.msg.force == (0.0, 0.0) and forces.msg.force_gpf[0] < -1.0
        s.put(K.haptics_mode, HapticModeCommand(stamp=0.0, seq=1, mode="gpf").encode())
        wait_for(lambda: forces.msg.mode == "gpf", what="GPF mode")
        assert forces.msg.force == forces.msg.force_gpf
    finally:
        rep.stop()


def test_memory_stops_forces_return_to_gpf(haptics, zsession):
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    rep = Repeater(s, K.odom, odom, 0.02)
    memory = Repeater(s, K.map_attentiveness, lambda q: attn_map(1.0), 0.1)
    try:
        s.put(K.map_occupancy, wall_grid().encode())
        wait_for(lambda: forces.msg and forces.msg.attentiveness_ok, what="attentiveness used")
        m = forces.msg
        assert m.force[0] == pytest.approx(0.35 * m.force_gpf[0], rel=1e-6)
        memory.stop()  # the memory service goes away
        t0 = time.monotonic()
        wait_for(
            lambda: not forces.msg.attentiveness_ok,
            timeout_s=0.5 + 2.0,
            what="attentiveness considered stale",
        )
        elapsed = time.monotonic() - t0
        m = forces.msg
        assert m.force == m.force_gpf and m.force[0] < -1.0
        assert elapsed < 0.5 + 2.0  # within the stale threshold plus a generous margin
    finally:
        rep.stop()
        memory.stop()


def test_stop_odometry_zeroes_force_and_cmd_vel(zenoh_router, zsession):
    hap = start_service_thread(HapticsNode, cfg(), zenoh_router)
    dev = start_service_thread(DeviceNode, DeviceConfig(sim_script="forward"), zenoh_router)
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    cmd = Latest(s, K.cmd_vel, VelocityCommand)
    rep = Repeater(s, K.odom, odom, 0.02)
    try:  # no map: no repulsion pushes the scripted hand back
        wait_for(
            lambda: cmd.msg and cmd.msg.linear > 0.05,
            timeout_s=8.0,
            what="scripted operator driving forward",
        )
        rep.stop()
        wait_for(lambda: forces.msg.status == "stale_odom", what="stale odometry")
        assert forces.msg.force == (0.0, 0.0)
        wait_for(
            lambda: cmd.msg.linear == 0.0 and cmd.msg.angular == 0.0,
            what="cmd_vel zeroed after odometry stopped",
        )
    finally:
        rep.stop()
        dev.stop()
        hap.stop()


def nan_odometry() -> bytes:
    d = odom(1).to_dict()
    d["linear_velocity"] = [math.nan, 0.0, 0.0]
    return msgpack.packb(d, use_bin_type=True)


def test_bad_input_on_every_key_is_counted_and_the_loop_keeps_running(haptics, zsession):
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    rep = Repeater(s, K.odom, odom, 0.02)
    try:
        s.put(K.map_occupancy, wall_grid().encode())
        wait_for(lambda: forces.msg and forces.msg.status == "ok", what="ok force")
        for key in (K.odom, K.map_occupancy, K.map_attentiveness, K.haptics_mode):
            s.put(key, b"\x00garbage")
        s.put(K.odom, nan_odometry())
        s.put(K.haptics_mode, "warp-speed")
        s.put(K.map_attentiveness, attn_map(0.5).encode().replace(b"<f4", b"<f8"))
        before = forces.count
        status = wait_for(lambda: _bad_counts(s), what="bad inputs counted")
        inputs = status["counters"]["inputs"]
        for key in (K.odom, K.map_occupancy, K.map_attentiveness):
            assert inputs[key]["decode_errors"] >= 1, key
        assert inputs[K.haptics_mode]["decode_errors"] == 2  # neither message nor mode text
        wait_for(lambda: forces.count > before + 200, what="forces still flowing")
        assert forces.msg.status == "ok" and forces.msg.mode == "amgpf"
        assert status["loop"]["ticks"] > 0
    finally:
        rep.stop()


def _bad_counts(session):
    import json

    replies = list(session.get(K.config("haptics") + "?format=json", timeout=2.0))
    if not replies or not replies[0].ok:
        return None
    body = json.loads(replies[0].ok.payload.to_bytes())
    inputs = body["counters"]["inputs"]
    keys = (K.odom, K.map_occupancy, K.map_attentiveness)
    if (
        all(inputs.get(k, {}).get("decode_errors", 0) >= 1 for k in keys)
        and inputs.get(K.haptics_mode, {}).get("decode_errors", 0) >= 2
    ):
        return body
    return None


def test_process_starts_publishes_and_exits_cleanly_on_sigint(zenoh_router, zsession):
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    with service_process("services.haptics", "--connect", zenoh_router) as proc:
        wait_for(lambda: forces.count > 100, timeout_s=15.0, what="forces from the process")
        assert interrupt(proc) == 0


def test_config_files_load_and_match_the_core_defaults():
    import dataclasses

    from common.config import load_service_config
    from services.haptics.core import GpfParams, HapticsParams

    hcfg, _ = load_service_config(HapticsConfig, os.path.join(ROOT, "deploy/config/haptics.json5"))
    assert dataclasses.replace(hcfg, realtime_priority=0) == HapticsConfig()
    # the config section is the core's parameters: the same fields, the same defaults
    for core in (GpfParams, HapticsParams):
        for f in dataclasses.fields(core):
            assert getattr(HapticsConfig(), f.name) == getattr(core(), f.name), f.name
    dcfg, _ = load_service_config(DeviceConfig, os.path.join(ROOT, "deploy/config/device.json5"))
    assert dataclasses.replace(dcfg, realtime_priority=0) == DeviceConfig()
    with pytest.raises(ValueError, match="haptics.gamma"):
        load_service_config(HapticsConfig, None, {"gamma": 2.0})


def test_realtime_priority_refused_is_a_warning(monkeypatch, caplog):
    import logging

    from common import realtime

    def refuse(*_args):
        raise PermissionError("not permitted")

    log = logging.getLogger("ame.haptics.test")
    assert realtime.set_realtime(0, log) is False
    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.WARNING):
        assert realtime.set_realtime(10, log) is False
    assert "realtime_priority 10 refused" in caplog.text


def test_backlog_of_old_odometry_counts_as_stale(haptics, zsession):
    """After a network cut a router may deliver the queued odometry at once: each
    sample has just arrived, but its stamp says it is old, so the force stays safe."""
    s = zsession()
    forces = Latest(s, K.haptics_force, HapticForce)
    sent = []
    rep = Repeater(s, K.odom, lambda q: sent.append(odom(q)) or sent[-1], 0.02)
    try:
        s.put(K.map_occupancy, wall_grid().encode())
        wait_for(lambda: forces.msg and forces.msg.status == "ok", what="ok force")
        rep.stop()
        t_last = sent[-1].stamp
        time.sleep(1.5)  # the cut itself: nothing arrives for 1.5 s
        wait_for(lambda: forces.msg.status == "stale_odom", what="stale during the cut")
        # the backlog: what was sent during the first second of the cut, delivered now
        during = []
        for k in range(1, 51):
            s.put(
                K.odom,
                Odometry(
                    stamp=t_last + 0.02 * k,
                    seq=1000 + k,
                    position=(0.0, 0.0, 0.0),
                    orientation=(1.0, 0.0, 0.0, 0.0),
                    linear_velocity=(0.3, 0.0, 0.0),
                    angular_velocity=(0.0, 0.0, 0.0),
                ).encode(),
            )
            if k >= 10:
                during.append(forces.msg.status)
            time.sleep(0.002)
        # by arrival time alone these samples are fresh and the status would be "ok"
        assert set(during) == {"stale_odom"}, during
        rep = Repeater(s, K.odom, odom, 0.02)
        wait_for(lambda: forces.msg.status == "ok", timeout_s=3.0, what="recovered")
    finally:
        rep.stop()
