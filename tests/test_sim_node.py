"""Sim node through Zenoh: in-thread behaviour and a process test (SIGINT -> exit 0)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
import zenoh

os.environ.setdefault("MUJOCO_GL", "egl")

from common.keys import Keys  # noqa: E402
from common.schema import Odometry, RgbdFrame, SimCommand, SimEvent, VelocityCommand, now_s  # noqa: E402
from services.sim.config import SimConfig  # noqa: E402
from services.sim.node import SimNode  # noqa: E402
from tests.kit import start_service_thread, wait_for  # noqa: E402

KEYS = Keys("satyrr")
SMALL = {"width_px": 160, "height_px": 120}


class Collect:
    """Thread-safe record of decoded messages on one key."""

    def __init__(self, session: zenoh.Session, key: str, cls):
        self.items, self._lock, self._cls = [], threading.Lock(), cls
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        msg = self._cls.decode(sample.payload.to_bytes())
        with self._lock:
            self.items.append(msg)

    def snapshot(self):
        with self._lock:
            return list(self.items)

    def kinds(self):
        return [e.kind for e in self.snapshot()]


def test_node_drives_publishes_and_obeys_control(zenoh_router, zsession):
    s = zsession()
    odom = Collect(s, KEYS.odom, Odometry)
    frames = Collect(s, KEYS.camera_rgbd, RgbdFrame)
    events = Collect(s, KEYS.sim_events, SimEvent)
    node = start_service_thread(SimNode, SimConfig(**SMALL, cmd_stale_s=0.2), zenoh_router)
    try:
        wait_for(lambda: len(odom.snapshot()) > 20 and frames.snapshot(), 20.0, what="streams")
        f = frames.snapshot()[-1]
        assert (f.width, f.height) == (160, 120) and f.T_world_camera.shape == (4, 4)
        assert abs(f.T_world_camera[2, 3] - 0.9) < 0.05  # head camera ~0.9 m up
        assert {"reset", "env_loaded", "trial_started"} <= set(events.kinds())

        seq = [0]

        def drive(v):
            seq[0] += 1
            s.put(
                KEYS.cmd_vel,
                VelocityCommand(stamp=now_s(), seq=seq[0], linear=v, angular=0.0).encode(),
            )

        def moved():
            drive(0.6)
            return odom.snapshot()[-1].position[0] > 0.4

        wait_for(moved, 15.0, period_s=0.05, what="robot drives forward on cmd_vel")
        # stop sending: the command goes stale and the robot comes to rest
        wait_for(
            lambda: abs(odom.snapshot()[-1].linear_velocity[0]) < 0.05,
            10.0,
            what="stale cmd_vel -> stop",
        )
        stamps = np.array([o.stamp for o in odom.snapshot()[-50:]])
        assert np.allclose(np.diff(stamps), 0.005, atol=1e-6)  # 200 Hz in sim time

        s.put(
            KEYS.sim_control,
            SimCommand(stamp=now_s(), seq=1, command="load", env="nowhere").encode(),
        )  # rejected
        s.put(KEYS.sim_control, SimCommand(stamp=now_s(), seq=2, command="load", env="e2").encode())
        wait_for(
            lambda: any(
                e.kind == "env_loaded" and e.data["env"] == "e2_warehouse"
                for e in events.snapshot()
            ),
            15.0,
            what="env e2 loaded",
        )
        n_frames = len(frames.snapshot())
        wait_for(lambda: len(frames.snapshot()) > n_frames + 2, 15.0, what="frames after load")
        assert abs(odom.snapshot()[-1].position[0]) < 0.1  # back at the start
        s.put(KEYS.sim_control, SimCommand(stamp=now_s(), seq=3, command="stop").encode())
        wait_for(lambda: "trial_summary" in events.kinds(), 10.0, what="summary")
        summ = [e for e in events.snapshot() if e.kind == "trial_summary"][-1].data
        assert summ["outcome"] == "stopped" and summ["env"] == "e2_warehouse"
        custom = node.node.counters.snapshot()["custom"]
        assert custom.get(f"rejected:{KEYS.sim_control}") == 1
    finally:
        node.stop()


def test_process_starts_streams_and_exits_cleanly_on_sigint(zenoh_router, zsession):
    s = zsession()
    odom = Collect(s, KEYS.odom, Odometry)
    frames = Collect(s, KEYS.camera_rgbd, RgbdFrame)
    cmd = [
        sys.executable,
        "-m",
        "services.sim",
        "--connect",
        zenoh_router,
        "--set",
        "width_px=160",
        "--set",
        "height_px=120",
        "--log-level",
        "WARNING",
    ]
    proc = subprocess.Popen(
        cmd,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    try:
        wait_for(
            lambda: len(odom.snapshot()) > 10 and frames.snapshot(),
            30.0,
            what="odometry and frames from the process",
        )
        alive = s.liveliness().get(KEYS.alive("sim"), timeout=2.0)
        assert any(r.ok is not None for r in alive)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, err.decode()[-2000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)  # no leftovers
