"""Haptics benchmarks: force computation, 1 kHz loop period, odom->force latency, calibration.

    python bench/bench_haptics.py                 # 60 s loop-period run
    python bench/bench_haptics.py --seconds 20    # shorter (shared machines)

1. Force computation (AMGPF + GPF pair, as computed per tick) with 2 000 and 20 000 cells in
   range, median over repetitions, against a naive per-cell Python loop of the same equations.
2. The 1 kHz loop of ``python -m services.haptics`` in its own process, fed odometry (100 Hz),
   an occupancy map and attentiveness (10 Hz): period from consecutive HapticForce stamps
   (source clock, so transport jitter is excluded), median / p99 / max; with normal
   scheduling (the default) and with ``realtime_priority=10`` (SCHED_FIFO loop thread).
3. Odometry in -> HapticForce out through Zenoh (router in this process, tcp loopback): time from
   put(odom) to the arrival of the first force computed from it (the odometry alternates
   between two positions with different forces), median / p95.
4. GPF calibration: |GPF| with the robot static at working-area centres (synthetic desk, and the
   E1/E2 environments' obstacle footprints rasterised at 2 cm when the sim package is present).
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
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import Column, Report  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.schema import AttentivenessMap, HapticForce, OccupancyGrid, Odometry  # noqa: E402
from services.haptics.config import HapticsConfig  # noqa: E402
from services.haptics.core import (  # noqa: E402
    GpfParams,
    Workspace,
    attention_factor,
    extract_obstacles,
    forces,
)
from tests.kit import client_config, free_port, router_config, wait_for  # noqa: E402

K = Keys()


# ---------------------------------------------------------------- 1. computation


def naive_force(xs, ys, attn, robot, vel, p: GpfParams, gamma: float):
    """Eqs. 6-11 one cell at a time in plain Python (the baseline): (AMGPF, GPF) in N."""
    cells = []  # (R, factor, tx, ty)
    for x, y, m in zip(xs.tolist(), ys.tolist(), attn.tolist(), strict=True):
        dx, dy = x - robot[0], y - robot[1]
        dist = math.sqrt(dx * dx + dy * dy)
        if dist > p.obstacle_radius_m:
            continue
        ux, uy = (dx / dist, dy / dist) if dist > 0 else (0.0, 0.0)
        d = max(dist - p.footprint_radius_m, p.min_distance_m)
        v = ux * vel[0] + uy * vel[1]
        r_t = max(v / d - 1.0 / p.t_safe_s, 0.0) if v > 0 else 0.0
        r_d = max(1.0 / d - 1.0 / p.d_safe_m, 0.0)
        cells.append((min(p.gain * (r_t + p.alpha * r_d), 1.0), 1.0 - gamma * m, -ux, -uy))

    def total(use_attention: bool):
        fx = fy = wsum = 0.0
        for r, fac, tx, ty in cells:
            ra = r * fac if use_attention else r
            w = ra**p.n
            wsum += w
            fx += w * ra * tx
            fy += w * ra * ty
        return (
            (0.0, 0.0) if wsum <= 0 else (fx / wsum * p.force_scale_n, fy / wsum * p.force_scale_n)
        )

    return total(True), total(False)


def scene(n: int, rng, p: GpfParams):
    r = rng.uniform(p.footprint_radius_m, p.obstacle_radius_m, n)
    a = rng.uniform(-math.pi, math.pi, n)
    return r * np.cos(a), r * np.sin(a), rng.uniform(0, 1, n)


def median_us(fn, reps: int) -> float:
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return float(np.median(t)) * 1e6


def compute_row(n: int, reps: int, naive_reps: int, p: GpfParams, rng) -> tuple:
    xs, ys, m = scene(n, rng, p)
    vel = (0.3, 0.1)
    ws, fac = Workspace(n), attention_factor(m, p.gamma)  # as the engine holds them

    def vectorised():
        return forces(xs, ys, None, (0.0, 0.0), vel, p, ws=ws, factor=fac)

    def naive():
        return naive_force(xs, ys, m, (0.0, 0.0), vel, p, p.gamma)

    a, b = vectorised(), naive()
    assert np.allclose(a.amgpf, b[0], atol=1e-9) and np.allclose(a.gpf, b[1], atol=1e-9)
    t_vec, t_naive = median_us(vectorised, reps), median_us(naive, naive_reps)
    return n, t_vec, t_naive, t_naive / t_vec, 100.0 if n == 2000 else 1000.0


def bench_compute(p: GpfParams) -> list[tuple]:
    rng = np.random.default_rng(0)
    return [compute_row(2000, 400, 20, p, rng), compute_row(20000, 100, 5, p, rng)]


# ---------------------------------------------------------------- 4. calibration


def rect_cells(x0, x1, y0, y1, res=0.02):
    xs = np.arange(x0, x1 - 1e-9, res) + res / 2
    ys = np.arange(y0, y1 - 1e-9, res) + res / 2
    gx, gy = np.meshgrid(xs, ys)
    return gx.ravel(), gy.ravel()


def synthetic_rows(p: GpfParams) -> list[tuple]:
    """A 1.2 m x 0.6 m desk whose front face is at y = 0; robot at (0, -c)."""
    rows = []
    for label, cells in (
        ("desk top filled 1.2x0.6", rect_cells(-0.6, 0.6, 0.0, 0.6)),
        ("desk front face only", rect_cells(-0.6, 0.6, 0.0, 0.02)),
    ):
        for c in (0.35, 0.40, 0.45):
            f = forces(cells[0], cells[1], None, (0.0, -c), (0.0, 0.0), p)
            rows.append((label, f"{c:.2f} m from face", float(np.hypot(*f.gpf))))
    return rows


def env_grid(env_name: str, res: float = 0.02):
    """Ground-truth occupancy of an environment: obstacle footprints rasterised."""
    import mujoco

    from services.sim.envs import build_spec, load_env
    from services.sim.envs import extract_obstacles as env_obstacles

    env = load_env(env_name)
    model = build_spec(env, 0.002).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    obstacles = env_obstacles(model, data)
    boxes = [b for o in obstacles for b in o.boxes]
    discs = [d for o in obstacles for d in o.discs]
    ext = [(cx, cy, math.hypot(hx, hy)) for cx, cy, hx, hy, _ in boxes] + discs
    arr = np.array(ext)
    x0, y0 = (arr[:, 0] - arr[:, 2]).min() - 1.0, (arr[:, 1] - arr[:, 2]).min() - 1.0
    w = int(((arr[:, 0] + arr[:, 2]).max() + 1.0 - x0) / res)
    h = int(((arr[:, 1] + arr[:, 2]).max() + 1.0 - y0) / res)
    gx, gy = np.meshgrid(x0 + (np.arange(w) + 0.5) * res, y0 + (np.arange(h) + 0.5) * res)
    grid = np.zeros((h, w), np.int8)
    for cx, cy, hx, hy, yaw in boxes:
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = gx - cx, gy - cy
        grid[(np.abs(c * dx + s * dy) <= hx) & (np.abs(-s * dx + c * dy) <= hy)] = 100
    for cx, cy, r in discs:
        grid[(gx - cx) ** 2 + (gy - cy) ** 2 <= r * r] = 100
    return env, grid, (x0, y0)


def env_rows(p: GpfParams) -> list[tuple]:
    rows = []
    for name in ("e1", "e2"):
        env, grid, origin = env_grid(name)
        for area in env.working_areas:
            xs, ys = extract_obstacles(grid, origin, 0.02, area.center, p.obstacle_radius_m)
            f = forces(xs, ys, np.ones(xs.size), area.center, (0.0, 0.0), p)
            rows.append(
                (
                    f"{env.name}/{area.name}",
                    area.center,
                    float(np.hypot(*f.gpf)),
                    float(np.hypot(*f.amgpf)),
                    xs.size,
                )
            )
    return rows


# ---------------------------------------------------------------- 2 + 3. the node


def odom_at(seq: int, y: float) -> Odometry:
    return Odometry(
        stamp=time.time(),
        seq=seq,
        position=(0.0, y, 0.0),
        orientation=(1.0, 0.0, 0.0, 0.0),
        linear_velocity=(0.0, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
    )


def desk_grid() -> OccupancyGrid:
    """The synthetic desk (front face at y = 0) in a 4 m x 4 m, 2 cm grid."""
    res, origin = 0.02, (-2.0, -2.0)
    data = np.zeros((200, 200), np.int8)
    data[100:130, 70:130] = 100  # x in [-0.6, 0.6), y in [0, 0.6)
    return OccupancyGrid(stamp=time.time(), seq=1, resolution_m=res, origin=origin, data=data)


class NodeRun:
    """A router here, ``python -m services.haptics`` in its own process, a client session."""

    def __init__(self, realtime_priority: int = 0):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.router = zenoh.open(router_config(self.endpoint))
        self.session = zenoh.open(client_config(self.endpoint))
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "services.haptics",
                "--connect",
                self.endpoint,
                "--log-level",
                "ERROR",
                "--set",
                f"realtime_priority={realtime_priority}",
            ],
            cwd=ROOT,
            start_new_session=True,
        )
        self.stamps: list[tuple[int, float]] = []
        self.on_force = None
        self.record = False
        self.sub = self.session.declare_subscriber(K.haptics_force, self._on)

    def _on(self, sample):
        arrived = time.perf_counter()
        msg = HapticForce.decode(sample.payload.to_bytes())
        if self.record:
            self.stamps.append((msg.seq, msg.stamp))
        cb = self.on_force
        if cb is not None:
            cb(msg, arrived)

    def close(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.sub.undeclare()
        self.session.close()
        self.router.close()


def feed(run: NodeRun, stop: threading.Event, y: float = -0.40):
    grid = desk_grid()
    attn = AttentivenessMap(
        stamp=time.time(),
        seq=1,
        resolution_m=0.02,
        origin=(-2.0, -2.0),
        data=np.full((200, 200), 0.5, np.float32),
    )
    seq = 0
    next_map = 0.0
    while not stop.is_set():
        seq += 1
        now = time.monotonic()
        run.session.put(K.odom, odom_at(seq, y).encode())
        if now >= next_map:
            run.session.put(K.map_occupancy, grid.encode())
            run.session.put(K.map_attentiveness, attn.encode())
            next_map = now + 0.1
        stop.wait(0.01)


def loop_period(run: NodeRun, seconds: float) -> dict:
    stop = threading.Event()
    t = threading.Thread(target=feed, args=(run, stop), daemon=True)
    t.start()
    wait_for(lambda: run.on_force is None and _got_ok(run), timeout_s=15.0, what="ok forces")
    time.sleep(1.0)  # warm-up (JIT-free, but caches and the first extraction)
    run.stamps.clear()
    run.record = True
    time.sleep(seconds)
    run.record = False
    stop.set()
    t.join(2.0)
    seqs = np.array([s for s, _ in run.stamps])
    st = np.array([x for _, x in run.stamps])
    consecutive = np.diff(seqs) == 1
    periods = np.diff(st)[consecutive] * 1e3
    return {
        "n": int(periods.size),
        "lost": int((np.diff(seqs) - 1).clip(0).sum()),
        "median": float(np.median(periods)),
        "p99": float(np.percentile(periods, 99)),
        "max": float(periods.max()),
        "over_1p5": int((periods > 1.5).sum()),
    }


_last_status = {"s": None}


def _got_ok(run: NodeRun) -> bool:
    def cb(msg, _t):
        _last_status["s"] = msg.status

    run.on_force = cb
    ok = wait_for(lambda: _last_status["s"] == "ok", timeout_s=15.0, what="status ok")
    run.on_force = None
    return ok


def _got_ok_after_feed(run: NodeRun) -> None:
    """Odometry and maps for a moment, so the node is in steady state before timing."""
    stop = threading.Event()
    t = threading.Thread(target=feed, args=(run, stop), daemon=True)
    t.start()
    try:
        _got_ok(run)
    finally:
        stop.set()
        t.join(2.0)


def latency(run: NodeRun, p: GpfParams, samples: int) -> dict:
    """put(odom at A or B) -> first force that matches the new position."""
    grid = desk_grid()
    expect = {}
    for y in (-0.40, -0.60):
        xs, ys = extract_obstacles(
            grid.data, grid.origin, grid.resolution_m, (0.0, y), p.obstacle_radius_m + 0.5
        )
        expect[y] = forces(xs, ys, None, (0.0, y), (0.0, 0.0), p).gpf  # attentiveness absent
    run.session.put(K.map_occupancy, grid.encode())
    pending = {"y": None, "t0": None}
    lat: list[float] = []
    done = threading.Event()

    def cb(msg, arrived):
        y = pending["y"]
        if y is None or msg.status != "ok":
            return
        if np.allclose(msg.force_gpf, expect[y], atol=1e-6):
            lat.append(arrived - pending["t0"])
            pending["y"] = None
            done.set()

    run.on_force = cb
    seq = 10_000_000
    for k in range(samples + 5):
        y = -0.40 if k % 2 else -0.60
        seq += 1
        msg = odom_at(seq, y).encode()
        done.clear()
        pending["t0"] = time.perf_counter()
        pending["y"] = y
        run.session.put(K.odom, msg)
        done.wait(0.5)
        time.sleep(0.02 + 0.01 * (k % 3))  # 20-40 ms apart, so odometry never goes stale
        run.session.put(K.map_occupancy, grid.encode()) if k % 20 == 0 else None
    run.on_force = None
    ms = np.array(lat[5:]) * 1e3
    return {
        "n": int(ms.size),
        "median": float(np.median(ms)),
        "p95": float(np.percentile(ms, 95)),
        "max": float(ms.max()),
    }


# ---------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="loop-period run (default 60)")
    ap.add_argument("--latency-samples", type=int, default=300)
    ap.add_argument("--skip-node", action="store_true", help="only computation + calibration")
    args = ap.parse_args(argv)
    cfg = HapticsConfig()
    p = cfg  # the config section is the core's GpfParams

    rep = Report("bench_haptics", args)
    print("## 1. Force computation (AMGPF + GPF pair per tick), median")
    t = rep.table(
        "force computation (AMGPF + GPF pair per tick), median",
        [
            Column("cells", "", "d"),
            Column("vectorised", "us", ".1f"),
            Column("naive loop", "us", ".1f"),
            Column("speed-up", "x", ".0f"),
            Column("target", "us", ".0f"),
        ],
    )
    for n, vec, naive, sp, target in bench_compute(p):
        t.row(n, vec, naive, sp, target)

    print(
        "\n## 4. GPF calibration (robot static, defaults: alpha %.2f, G %.2f, force_scale %.1f N,"
        " footprint %.2f m)" % (p.alpha, p.gain, p.force_scale_n, p.footprint_radius_m)
    )
    t = rep.table(
        "GPF calibration, synthetic geometry",
        [
            Column("geometry", width=28),
            Column("robot", width=18),
            Column("GPF magnitude", "N", ".2f"),
        ],
    )
    for label, where, mag in synthetic_rows(p):
        t.row(label, where, mag)
    try:
        rows = env_rows(p)
    except Exception as exc:  # noqa: BLE001 - the sim package is optional here
        print(f"(E1/E2 environments unavailable: {exc.__class__.__name__}: {exc})")
        rows = []
    if rows:
        print()
        t = rep.table(
            "GPF calibration, E1/E2 working areas",
            [
                Column("working area (centre)", width=36),
                Column("cells", "", "d"),
                Column("GPF magnitude", "N", ".2f"),
                Column("AMGPF magnitude, m=1", "N", ".2f"),
            ],
        )
        for name, centre, gpf, amgpf, n in rows:
            t.row(f"{name} {tuple(round(c, 2) for c in centre)}", n, gpf, amgpf)
        g = [r[2] for r in rows]
        t.row("mean over working areas", None, float(np.mean(g)), None)
        print()
        rep.note(
            f"GPF magnitude over working areas: mean {np.mean(g):.2f} N, min {min(g):.2f}, "
            f"max {max(g):.2f} (paper: ~10 N)"
        )

    if args.skip_node:
        rep.save()
        return 0
    print(
        f"\n## 2. 1 kHz loop period (own process, {args.seconds:.0f} s each, from HapticForce "
        "source stamps; 1 800 cells in range, odometry 100 Hz, maps 10 Hz)"
    )
    t = rep.table(
        "1 kHz loop period",
        [
            Column("scheduling", width=22),
            Column("periods", "", "d"),
            Column("lost", "", "d"),
            Column("median", "ms", ".3f"),
            Column("p99", "ms", ".3f"),
            Column("max", "ms", ".2f"),
            Column("> 1.5 ms", "", "d"),
            "target",
        ],
    )
    for label, prio in (("normal (default)", 0), ("SCHED_FIFO 10", 10)):
        run = NodeRun(prio)
        try:
            lp = loop_period(run, args.seconds)
        finally:
            run.close()
        t.row(
            label,
            lp["n"],
            lp["lost"],
            lp["median"],
            lp["p99"],
            lp["max"],
            lp["over_1p5"],
            "p99 <= 1.5 ms",
        )
    print(
        "\n## 3. Odometry in -> force out through Zenoh (router + client here, node process,"
        " normal scheduling)"
    )
    run = NodeRun()
    try:
        _got_ok_after_feed(run)
        la = latency(run, p, args.latency_samples)
    finally:
        run.close()
    t = rep.table(
        "odometry in -> force out through Zenoh",
        [
            Column("samples", "", "d"),
            Column("median", "ms", ".3f"),
            Column("p95", "ms", ".3f"),
            Column("max", "ms", ".2f"),
            "target",
        ],
    )
    t.row(la["n"], la["median"], la["p95"], la["max"], "p95 <= 3 ms")
    rep.save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
