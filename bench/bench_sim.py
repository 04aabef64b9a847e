"""Simulator benchmarks: lockstep physics speed and the live node's sustained rates.

    python bench/bench_sim.py                  # 60 s of sim per physics case, 30 s live
    python bench/bench_sim.py --sim-s 20 --live-s 15   # shorter (shared machines)

1. Lockstep physics, no rendering, E1 and E2, a scripted drive (forward, turns): real-time
   factor of (a) bare ``mj_step`` with zero torques (the baseline: what MuJoCo alone costs,
   the robot falls over), (b) the full ``SimCore.step`` (LQR, contacts, trial).
   Target: (b) >= 20x real time.
2. Lockstep with rendering every 0.1 s of sim time (10 Hz) at 160x120 and 640x480.
3. The live node ``python -m services.sim`` pinned to one CPU core, 640x480 RGB-D at
   10 Hz and odometry at 200 Hz at real-time factor 1: achieved rates measured from the
   messages received here (another core), the real-time factor from sim-time stamps,
   and odometry arrival jitter. Target: 10 Hz and 200 Hz sustained.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import zenoh  # noqa: E402

from bench.report import Column, Report  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.schema import Odometry, RgbdFrame, VelocityCommand, now_s  # noqa: E402
from services.sim.core import SimCore, SimCoreParams  # noqa: E402
from services.sim.render import CameraSpec  # noqa: E402
from tests.kit import client_config, free_port, router_config, wait_for  # noqa: E402

K = Keys()


def script(t: float) -> tuple[float, float]:
    """A drive: accelerate, cruise, turn back and forth, stop."""
    phase = t % 20.0
    if phase < 8.0:
        return 0.5, 0.0
    if phase < 12.0:
        return 0.3, 0.6 * math.sin(phase)
    if phase < 16.0:
        return -0.3, 0.0
    return 0.0, 0.8


def bare_rtf(env: str, sim_s: float) -> float:
    core = SimCore(env)
    m, d = core.model, core.data
    n = round(sim_s / m.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return sim_s / (time.perf_counter() - t0)


def core_rtf(env: str, sim_s: float, render: CameraSpec | None = None) -> tuple[float, bool]:
    core = SimCore(env, SimCoreParams(camera=render or CameraSpec()))
    chunk = 0.1 if render else 0.01
    steps = round(sim_s / chunk)
    if render:
        core.render()  # GL context creation outside the timing
    t0 = time.perf_counter()
    for k in range(steps):
        core.step(*script(k * chunk), chunk)
        if render:
            core.render()
    wall = time.perf_counter() - t0
    fallen = core.fallen
    core.close()
    return sim_s / wall, fallen


class Meter:
    def __init__(self):
        self.lock = threading.Lock()
        self.odom_wall, self.odom_stamp, self.frame_wall, self.frame_stamp = [], [], [], []

    def on_odom(self, sample):
        o = Odometry.decode(sample.payload.to_bytes())
        with self.lock:
            self.odom_wall.append(time.monotonic())
            self.odom_stamp.append(o.stamp)

    def on_frame(self, sample):
        f = RgbdFrame.decode(sample.payload.to_bytes())
        with self.lock:
            self.frame_wall.append(time.monotonic())
            self.frame_stamp.append(f.stamp)


def live(live_s: float, core_id: int) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config(endpoint))
    session = zenoh.open(client_config(endpoint))
    meter = Meter()
    subs = [
        session.declare_subscriber(K.odom, meter.on_odom),
        session.declare_subscriber(K.camera_rgbd, meter.on_frame),
    ]
    env = dict(os.environ, LP_NUM_THREADS="1", MUJOCO_GL="egl")
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.sim", "--connect", endpoint, "--log-level", "WARNING"],
        cwd=ROOT,
        env=env,
        start_new_session=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {core_id}),
    )
    stop = threading.Event()

    def drive():
        seq = 0
        while not stop.wait(0.05):
            seq += 1
            v, w = script(seq * 0.05)
            session.put(
                K.cmd_vel, VelocityCommand(stamp=now_s(), seq=seq, linear=v, angular=w).encode()
            )

    driver = threading.Thread(target=drive, daemon=True)
    driver.start()
    try:
        wait_for(lambda: len(meter.frame_wall) > 5, 60.0, what="first frames")
        t_start = time.monotonic() + 2.0  # skip start-up
        time.sleep(2.0 + live_s)
        t_end = time.monotonic()
    finally:
        stop.set()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=15)
        for s in subs:
            s.undeclare()
        session.close()
        router.close()
    with meter.lock:
        ow, os_ = np.array(meter.odom_wall), np.array(meter.odom_stamp)
        fw = np.array(meter.frame_wall)
    osel, fsel = (ow >= t_start) & (ow < t_end), (fw >= t_start) & (fw < t_end)
    span = t_end - t_start
    gaps = np.diff(ow[osel]) * 1e3
    return {
        "odom_hz": osel.sum() / span,
        "frame_hz": fsel.sum() / span,
        "rtf": (os_[osel][-1] - os_[osel][0]) / (ow[osel][-1] - ow[osel][0]),
        "odom_gap_p99_ms": float(np.percentile(gaps, 99)),
        "odom_gap_max_ms": float(gaps.max()),
        "exit_code": rc,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=60.0, help="sim seconds per physics case")
    ap.add_argument("--live-s", type=float, default=30.0, help="wall seconds of live run")
    ap.add_argument("--core", type=int, default=0, help="CPU core for the live node")
    ap.add_argument("--skip-live", action="store_true")
    ap.add_argument("--skip-lockstep", action="store_true")
    args = ap.parse_args()
    rows = []
    envs_ = () if args.skip_lockstep else ("e1_hallway", "e2_warehouse")
    specs = () if args.skip_lockstep else (CameraSpec(160, 120), CameraSpec(640, 480))
    for env in envs_:
        rtf = bare_rtf(env, args.sim_s)
        rows.append((f"physics bare mj_step (baseline), {env}", rtf, "x RT", "-"))
        rtf, fallen = core_rtf(env, args.sim_s)
        rows.append(
            (
                f"physics + LQR + trial, {env}",
                rtf,
                "x RT",
                ("PASS" if rtf >= 20 and not fallen else "FAIL") + " (>= 20x)",
            )
        )
    short = max(5.0, args.sim_s / 6)
    for spec in specs:
        rtf, _ = core_rtf("e1_hallway", short, spec)
        name = f"lockstep + RGB-D {spec.width_px}x{spec.height_px} @10 Hz sim, e1"
        rows.append((name, rtf, "x RT", "-"))
    if not args.skip_live:
        r = live(args.live_s, args.core)
        rows += [
            (
                "live node, 1 core: RGB-D 640x480",
                r["frame_hz"],
                "Hz",
                ("PASS" if r["frame_hz"] >= 9.5 else "FAIL") + " (10 Hz)",
            ),
            (
                "live node, 1 core: odometry",
                r["odom_hz"],
                "Hz",
                ("PASS" if r["odom_hz"] >= 195 else "FAIL") + " (200 Hz)",
            ),
            ("live node, 1 core: real-time factor", r["rtf"], "", "-"),
            ("live node: odometry gap p99", r["odom_gap_p99_ms"], "ms", "-"),
            ("live node: odometry gap max", r["odom_gap_max_ms"], "ms", "-"),
            ("live node: exit code after SIGINT", r["exit_code"], "", "-"),
        ]
    print()
    rep = Report("bench_sim", args)
    table = rep.table(
        "simulator",
        [
            Column("case", width=max(len(r[0]) for r in rows)),
            Column("result", "", ".4g", 8),
            "unit",
            "target",
        ],
    )
    for row in rows:
        table.row(*row)
    rep.save()


if __name__ == "__main__":
    main()
