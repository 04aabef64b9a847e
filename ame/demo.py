"""``ame demo``: the whole distributed pipeline on this host, one E1 trial, a report.

It starts every service as its own process over Zenoh (the profile
``deploy/demo.json5``: router, sim, saliency, mapper, memory, haptics, and the
device service with a simulated operator's hand on the simulated Falcon), resets
the trial, shows progress while the simulated operator drives the task, and
writes a report folder:

- ``metrics.json``: the trial summary (completion time, collisions, distance,
  average speed) and the average force the operator felt;
- ``trajectory.png``: top-down trajectory with force arrows (the paper's Fig. 7);
- ``attentiveness.png``: attentiveness-map snapshots over time (Fig. 5), taken
  with ``get`` on ``map/attentiveness`` like any user would;
- ``saliency.png``: a few camera frames with their saliency overlaid;
- ``README.md``: what is in the folder.

Everything it shows comes off the Zenoh keys of the running services.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from ame.launcher import Launcher, load_profile, resolve_profile_path
from ame.tools import get_one, service_status
from common.geometry import yaw_from_quaternion
from common.keys import Keys
from common.runtime import client_config, free_port
from common.schema import (
    AttentivenessMap,
    HapticForce,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SaliencyMap,
    SchemaError,
    SimCommand,
    SimEvent,
)
from services.study.report import (
    plot_attentiveness_snapshots,
    plot_saliency_overlays,
    plot_trajectory,
)

SNAPSHOT_EVERY_S = 20.0
FRAMES_TO_KEEP = 3


class Collector:
    """Subscribes to the running system and keeps what the report needs."""

    def __init__(self, session: zenoh.Session, keys: Keys):
        self.s, self.k = session, keys
        self.lock = threading.Lock()
        self.odom: list[tuple] = []
        self.forces: list[tuple] = []
        self.events: list[dict] = []
        self.progress: dict = {}
        self.summary: dict | None = None
        self.frames: dict[int, RgbdFrame] = {}
        self.overlays: list[dict] = []
        self.env: dict | None = None
        self._last_odom_t = -1.0
        self._last_force_t = 0.0
        self._next_frame_t = 15.0
        self.subs = [
            session.declare_subscriber(keys.odom, self._on_odom),
            session.declare_subscriber(keys.haptics_force, self._on_force),
            session.declare_subscriber(keys.sim_events, self._on_event),
            session.declare_subscriber(keys.camera_rgbd, self._on_frame),
            session.declare_subscriber(keys.saliency, self._on_saliency),
        ]

    def _on_odom(self, sample):
        try:
            m = Odometry.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        if m.stamp - self._last_odom_t >= 0.1:
            self._last_odom_t = m.stamp
            q = m.orientation
            yaw = yaw_from_quaternion(q)
            with self.lock:
                self.odom.append((m.stamp, m.position[0], m.position[1], yaw))

    def _on_force(self, sample):
        now = time.monotonic()
        if now - self._last_force_t < 0.05:
            return
        self._last_force_t = now
        try:
            m = HapticForce.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        gpf = m.force_gpf or m.force
        with self.lock:
            self.forces.append((now, m.force[0], m.force[1], gpf[0], gpf[1], m.mode))

    def _on_event(self, sample):
        try:
            e = SimEvent.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        with self.lock:
            if e.kind == "progress":
                self.progress = e.data
                return
            self.events.append({"stamp_s": e.stamp, "kind": e.kind, "data": e.data})
            if e.kind == "trial_summary":
                self.summary = e.data

    def _on_frame(self, sample):
        try:
            f = RgbdFrame.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        with self.lock:
            if len(self.overlays) < FRAMES_TO_KEEP and f.stamp >= self._next_frame_t:
                self.frames = {f.seq: f}

    def _on_saliency(self, sample):
        try:
            s = SaliencyMap.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        with self.lock:
            f = self.frames.pop(s.seq, None)
            if f is not None and len(self.overlays) < FRAMES_TO_KEEP:
                self.overlays.append({"t": f.stamp, "rgb": f.rgb, "saliency": s.saliency})
                self._next_frame_t = f.stamp + 45.0

    def close(self):
        for s in self.subs:
            s.undeclare()


def snapshot(session, keys, robot_xy, half_m: float = 4.0) -> dict | None:
    x, y = robot_xy
    win = f"x0={x - half_m};y0={y - half_m};x1={x + half_m};y1={y + half_m}"
    try:
        attn = AttentivenessMap.decode(get_one(session, f"{keys.map_attentiveness}?{win}"))
        occ = OccupancyGrid.decode(get_one(session, f"{keys.map_occupancy}?{win}"))
    except (RuntimeError, SchemaError):
        return None
    return {
        "t": attn.stamp,
        "robot_xy": (x, y),
        "attn": attn.data,
        "origin": attn.origin,
        "res": attn.resolution_m,
        "occ": occ.data,
        "occ_origin": occ.origin,
    }


def trace_from(col: Collector) -> dict:
    """Trajectory with the force nearest in time to each pose (both resampled at 10 Hz)."""
    od = np.array([o[:4] for o in col.odom]) if col.odom else np.zeros((0, 4))
    tr = {k: [] for k in ("t", "x", "y", "yaw", "fx", "fy", "fx_gpf", "fy_gpf")}
    if not len(od) or not col.forces:
        return tr
    fo = np.array([f[:5] for f in col.forces])
    # map force wall times onto sim time through the odometry's own pace (RTF ~1)
    t_f = fo[:, 0] - fo[-1, 0] + od[-1, 0]
    for t, x, y, yaw in od:
        k = int(np.argmin(np.abs(t_f - t)))
        for name, v in zip(tr, (t, x, y, yaw, *fo[k, 1:5]), strict=True):
            tr[name].append(float(v))
    return tr


def write_report(out: Path, col: Collector, snaps: list, env: dict, metrics: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float))
    (out / "events.json").write_text(json.dumps(col.events, indent=1, default=float))
    tr = trace_from(col)
    plot_trajectory(
        tr,
        env,
        out / "trajectory.png",
        title="E1, AMGPF: trajectory and force (red: rendered, grey: plain GPF)",
    )
    if snaps:
        plot_attentiveness_snapshots(snaps, out / "attentiveness.png")
    if col.overlays:
        plot_saliency_overlays(col.overlays, out / "saliency.png")
    lines = [
        "# AME demo report",
        "",
        "One E1 trial, AMGPF, driven by a simulated operator through the distributed "
        "services (each its own process, over Zenoh).",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    for k, v in metrics.items():
        if isinstance(v, (int, float, str, bool)):
            lines.append(f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |")
    lines += [
        "",
        "- `trajectory.png`: top-down path with force arrows (paper Fig. 7)",
        "- `attentiveness.png`: attentiveness map around the robot over time (Fig. 5)",
        "- `saliency.png`: camera frames with their saliency",
        "- `metrics.json`, `events.json`: the numbers and the simulator's events",
        "",
    ]
    (out / "README.md").write_text("\n".join(lines))


def sim_env(session, keys: Keys, deadline: float) -> dict | None:
    """The simulator's environment description from its status (None by ``deadline``)."""
    env = None
    while env is None and time.monotonic() < deadline:
        try:
            env = service_status(session, keys, "sim").get("sim", {}).get("env")
        except RuntimeError:
            pass
        if env is None:
            time.sleep(0.5)
    return env


def wait_operator_ready(session, keys: Keys, deadline: float) -> bool:
    """Until ``deadline`` at most: the simulated operator (device service) out of its
    waiting phase, i.e. it knows the task."""
    while time.monotonic() < deadline:
        try:
            phase = service_status(session, keys, "device").get("operator", {}).get("phase")
            if phase not in (None, "waiting"):
                return True
        except RuntimeError:
            pass
        time.sleep(0.3)
    return False


def _progress_line(pr: dict) -> tuple[float, str]:
    t = float(pr.get("elapsed_s") or 0.0)
    areas = pr.get("areas") or []
    done = sum(bool(a.get("done")) for a in areas)
    dwell = max((a.get("dwell_s") or 0.0 for a in areas if a.get("inside")), default=0)
    return t, (
        f"  t={t:6.1f} s  areas {done}/{len(areas)}  dwell {dwell:4.1f} s  "
        f"collisions {pr.get('collisions', 0)}  "
        f"distance {pr.get('distance_m', 0):5.1f} m "
    )


def follow_trial(session, keys: Keys, col: Collector, timeout_s: float) -> list:
    """Print the trial's progress until its summary arrives (or ``timeout_s``), taking
    an attentiveness snapshot every SNAPSHOT_EVERY_S of trial time; returns them."""
    snaps: list = []
    next_snap = 5.0
    tty, next_line = sys.stdout.isatty(), 0.0
    t0 = time.monotonic()
    while col.summary is None and time.monotonic() - t0 < timeout_s:
        time.sleep(0.5)
        t, line = _progress_line(col.progress or {})
        if tty:
            print("\r" + line, end="", flush=True)
        elif time.monotonic() >= next_line:
            print(line, flush=True)
            next_line = time.monotonic() + 15.0
        if t >= next_snap and col.odom:
            snap = snapshot(session, keys, col.odom[-1][1:3])
            if snap:
                snaps.append(snap)
            next_snap = t + SNAPSHOT_EVERY_S
    if tty:
        print()
    return snaps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="ame demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", help="report folder (default reports/demo-<time>)")
    p.add_argument("--profile", default="demo", help="profile to start (default: demo)")
    p.add_argument("--subject", type=int, default=1, help="simulated subject (seed)")
    p.add_argument(
        "--timeout",
        type=float,
        default=480.0,
        help="give up after this many seconds of trial (default 480)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=0,
        help="router port (default: a free one, so a running system is untouched)",
    )
    args = p.parse_args(argv)
    out = Path(args.out or f"reports/demo-{time.strftime('%Y%m%d-%H%M%S')}")
    port = args.port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        prof = load_profile(resolve_profile_path(args.profile), connect=endpoint)
    except ValueError as exc:
        p.exit(2, f"ame demo: {exc}\n")
    for spec in prof.services:
        if spec.name == "device":
            spec.command += ["--subject", str(args.subject)]
    out.parent.mkdir(parents=True, exist_ok=True)
    log = open(out.with_suffix(".log"), "w")
    print(f"ame demo: starting {len(prof.services)} services (logs: {log.name})")
    launcher = Launcher(prof, ready_timeout_s=90.0, out=log)
    runner = threading.Thread(target=launcher.run, daemon=True, name="launcher")
    keys = Keys(prof.robot)
    code = 1
    session = None
    try:
        runner.start()
        deadline = time.monotonic() + 120
        if not launcher.wait_started(deadline, runner):
            print("ame demo: not every service came up; see the log", file=sys.stderr)
            return 1
        session = zenoh.open(client_config(endpoint))
        env = sim_env(session, keys, deadline)
        col = Collector(session, keys)
        wait_operator_ready(session, keys, deadline)  # it knows the task: start a fresh trial
        session.put(keys.sim_control, SimCommand(time.time(), 1, "reset").encode())
        print("ame demo: all services up; the simulated operator is driving E1 with AMGPF")
        snaps = follow_trial(session, keys, col, args.timeout)
        if col.summary is None:
            session.put(keys.sim_control, SimCommand(time.time(), 2, "stop").encode())
            t1 = time.monotonic()
            while col.summary is None and time.monotonic() - t1 < 5:
                time.sleep(0.2)
        forces = np.array([f[1:3] for f in col.forces]) if col.forces else np.zeros((0, 2))
        gpf = np.array([f[3:5] for f in col.forces]) if col.forces else np.zeros((0, 2))
        metrics = dict(col.summary or {"outcome": "no summary"})
        metrics["average_repulsive_force_n"] = (
            float(np.linalg.norm(forces, axis=1).mean()) if len(forces) else 0.0
        )
        metrics["average_gpf_force_n"] = (
            float(np.linalg.norm(gpf, axis=1).mean()) if len(gpf) else 0.0
        )
        metrics["subject"] = args.subject
        col.close()
        write_report(out, col, snaps, env or {}, metrics)
        print(
            f"ame demo: {metrics.get('outcome')}: completion "
            f"{metrics.get('completion_time_s', float('nan')):.1f} s, collisions "
            f"{metrics.get('collisions')}, distance {metrics.get('distance_m', 0):.1f} m"
        )
        print(f"ame demo: report in {out}/")
        code = 0 if metrics.get("outcome") == "goal" else 3
    except KeyboardInterrupt:
        print("\name demo: interrupted")
        code = 130
    finally:
        if session is not None:
            session.close()
        launcher.stop.set()
        runner.join(timeout=30)
        log.close()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
