"""Memory benchmark: update cost, its (in)dependence on the explored area, window queries.

    python bench/bench_memory.py [--updates 60] [--queries 30]

In the same run:

1. one update with 20 000 visible cells: the lazy tiled core (``AttentivenessMemory``)
   against the naive eager baseline (``EagerMemory``: decay every cell of a dense grid
   at every update), each with 10 m^2 and 10 000 m^2 already explored;
2. a 10 m x 10 m window: in-process (tile blocks vs a per-cell lookup baseline) and end
   to end through Zenoh (``session.get`` on ``map/attentiveness`` of a running memory
   node, reply decoded), msgpack and JSON.

Targets: lazy update <= 1 ms at 20 000 cells; lazy 10 m^2 vs 10 000 m^2 differ < 20 %;
10 m x 10 m window through Zenoh <= 20 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from bench.report import Column, Report  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.schema import AttentivenessMap  # noqa: E402
from services.memory.config import MemoryConfig  # noqa: E402
from services.memory.core import AttentivenessMemory, MemoryParams  # noqa: E402
from services.memory.node import MemoryNode  # noqa: E402
from services.memory.reference import EagerMemory  # noqa: E402
from tests.kit import client_config, free_port, router_config, start_service_thread  # noqa: E402,E501

RES = 0.02
N_VISIBLE = 20_000


def visible_sets(n_sets: int, rng, side_cells: int = 158):
    """Robot-like visible sets: 20 000 cells (obstacle surfaces) drawn from a fixed
    158 x 158 cell patch (10 m^2) centred on the origin, with fresh saliency each time."""
    out = []
    for _ in range(n_sets):
        flat = rng.choice(side_cells * side_cells, N_VISIBLE, replace=False)
        cells = np.stack([flat % side_cells, flat // side_cells], 1) - side_cells // 2
        sal = rng.random(N_VISIBLE).astype(np.float32)
        out.append((cells.astype(np.int32), sal))
    return out


def explore(mem, side_m: float) -> None:
    """Fill an explored square of ``side_m`` (every cell touched once), at t < 0."""
    n = int(round(side_m / RES))
    rows_per = max(1, N_VISIBLE // n)
    t = -1000.0
    for j0 in range(0, n, rows_per):
        jj, ii = np.mgrid[j0 : min(n, j0 + rows_per), 0:n]
        cells = np.stack([ii.ravel(), jj.ravel()], 1).astype(np.int32) - n // 2
        mem.update(t, cells, np.full(len(cells), 0.5, np.float32))
        t += 0.1


def time_updates(mem, sets, t0: float):
    """(wall, cpu) seconds per update."""
    out = []
    for k, (cells, sal) in enumerate(sets):
        t1, c1 = time.perf_counter(), time.thread_time()
        mem.update(t0 + 0.1 * (k + 1), cells, sal)
        out.append((time.perf_counter() - t1, time.thread_time() - c1))
    return out


class EagerAt:
    """EagerMemory over a square centred on the origin (cells shifted into its grid)."""

    def __init__(self, side_m: float):
        self.n = int(round(side_m / RES))
        self.e = EagerMemory(self.n, self.n, MemoryParams())

    def update(self, t, cells, sal):
        c = cells.astype(np.int64) + self.n // 2
        self.e.update(t, c, sal)


def stats(times):
    """median wall ms, p90 wall ms, n, median cpu ms (times: wall or (wall, cpu) seconds)."""
    pairs = [t if isinstance(t, tuple) else (t, float("nan")) for t in times]
    ms = sorted(1e3 * w for w, _ in pairs)
    cpu = statistics.median(1e3 * c for _, c in pairs)
    return statistics.median(ms), ms[min(len(ms) - 1, int(0.9 * len(ms)))], len(ms), cpu


def bench_updates(n_updates: int, rep: Report) -> tuple[dict, bool]:
    rng = np.random.default_rng(0)
    sets = visible_sets(n_updates, rng)
    res = {}
    for side, label in ((3.16, "10 m^2"), (100.0, "10 000 m^2")):
        lazy = AttentivenessMemory(MemoryParams())
        explore(lazy, side)
        lazy.update(-1.0, *sets[0])  # warm-up in the visible region
        res[("lazy", label)] = stats(time_updates(lazy, sets, 0.0)) + (lazy.n_tiles,)
        del lazy
        eager = EagerAt(side)
        n_eager = min(n_updates, 10 if side < 50 else 3)
        res[("eager", label)] = stats(time_updates(eager, sets[:n_eager], 0.0)) + (None,)
        del eager
    print(
        f"load average before the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
        "(cpu ms = this thread's CPU time)"
    )
    table = rep.table(
        "update, 20 000 visible cells",
        [
            Column("update, 20 000 visible cells", width=30),
            Column("explored", width=10),
            Column("median", "ms", ".3f"),
            Column("p90", "ms", ".3f"),
            Column("cpu", "ms", ".3f"),
            Column("n", "", "d"),
            Column("tiles", "", "d"),
        ],
    )
    for (kind, label), (med, p90, n, cpu, tiles) in res.items():
        name = "lazy tiles (core)" if kind == "lazy" else "eager dense (naive baseline)"
        table.row(name, label, med, p90, cpu, n, tiles if tiles else None)
    small, big = res[("lazy", "10 m^2")][0], res[("lazy", "10 000 m^2")][0]
    diff = abs(big - small) / small
    ok = max(small, big) <= 1.0 and diff < 0.2
    print()
    rep.note(
        f"lazy: {small:.3f} ms vs {big:.3f} ms (10 m^2 vs 10 000 m^2), "
        f"differ {100 * diff:.1f} % (< 20 %: {'PASS' if diff < 0.2 else 'FAIL'}); <= 1 ms: "
        f"{'PASS' if max(small, big) <= 1.0 else 'FAIL'}"
    )
    return res, ok


def per_cell_window(mem, i0, j0, i1, j1):
    """Baseline: look every cell of the window up on its own (no tile blocks)."""
    jj, ii = np.mgrid[j0:j1, i0:i1]
    return mem.values_at_cells(ii.ravel(), jj.ravel()).reshape(jj.shape).astype(np.float32)


def bench_queries(n_queries: int, rep: Report) -> bool:
    cfg = MemoryConfig()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config(endpoint))
    node = start_service_thread(MemoryNode, cfg, endpoint)
    session = zenoh.open(client_config(endpoint))
    keys = Keys()
    try:
        with node.node.lock:
            explore(node.node.mem, 100.0)  # 10 000 m^2 explored
            node.node.mem.update(0.0, *visible_sets(1, np.random.default_rng(1))[0])
        mem = node.node.mem
        i0, j0, i1, j1 = -250, -250, 250, 250  # 10 m x 10 m
        rows = []
        t = []
        for _ in range(n_queries):
            t1 = time.perf_counter()
            mem.window_cells(i0, j0, i1, j1)
            t.append(time.perf_counter() - t1)
        rows.append(("in-process, tile blocks (core)", t))
        t = []
        for _ in range(max(3, n_queries // 5)):
            t1 = time.perf_counter()
            per_cell_window(mem, i0, j0, i1, j1)
            t.append(time.perf_counter() - t1)
        rows.append(("in-process, per-cell lookup (baseline)", t))
        sel = f"{keys.map_attentiveness}?x0=-5;y0=-5;x1=5;y1=5"
        for fmt, decode in (
            ("msgpack", lambda b: AttentivenessMap.decode(b).data),
            ("json", lambda b: json.loads(b)["data"]),
        ):
            t = []
            for _ in range(n_queries if fmt == "msgpack" else max(3, n_queries // 5)):
                t1 = time.perf_counter()
                replies = list(
                    session.get(sel + (";format=json" if fmt == "json" else ""), timeout=5.0)
                )
                data = decode(replies[0].ok.payload.to_bytes())
                t.append(time.perf_counter() - t1)
            rows.append((f"through Zenoh, get + decode, {fmt}", t))
            assert len(data) == 500
        print()
        title = "10 m x 10 m window (500 x 500), 10 000 m^2 map"
        table = rep.table(
            title,
            [
                Column(title, width=48),
                Column("median", "ms", ".2f"),
                Column("p90", "ms", ".2f"),
                Column("n", "", "d"),
            ],
        )
        for name, ts in rows:
            med, p90, n, _ = stats(ts)
            table.row(name, med, p90, n)
        e2e = stats(rows[2][1])[0]
        print()
        rep.note(
            f"window through Zenoh (msgpack): {e2e:.2f} ms (<= 20 ms: "
            f"{'PASS' if e2e <= 20 else 'FAIL'})"
        )
        return e2e <= 20
    finally:
        session.close()
        node.stop()
        router.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--queries", type=int, default=30)
    args = ap.parse_args(argv)
    rep = Report("bench_memory", args)
    _, ok_updates = bench_updates(args.updates, rep)
    ok_queries = bench_queries(args.queries, rep)
    rep.save()
    return 0 if ok_updates and ok_queries else 1


if __name__ == "__main__":
    sys.exit(main())
