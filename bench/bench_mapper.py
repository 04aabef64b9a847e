"""Mapper benchmark: time per 640x480 depth frame (reprojection, visible set, occupancy).

    python bench/bench_mapper.py [--frames 40] [--naive-frames 4]

Compares, in the same run and on the same rendered frames, the vectorised core
(``Reprojector`` + ``OccupancyMap``) with the plain reference in
``services/mapper/reference.py`` (matrix reprojection, sort-based minimum per
cell, rays traced one by one). Target: core median <= 8 ms per frame.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from bench.report import Column, Report  # noqa: E402
from services.mapper.core import MapperParams, OccupancyMap, Reprojector  # noqa: E402
from services.mapper.reference import NaiveMapper  # noqa: E402
from services.mapper.scene import Box, intrinsics, look_at, render, room  # noqa: E402

TARGET_MS = 8.0


def scene_frames(n_poses: int, width: int, height: int):
    """A 10 m x 8 m room with furniture, seen from poses along a path."""
    rng = np.random.default_rng(0)
    boxes = room(8.0) + [
        Box((2.0, 1.0, 0.0), (2.6, 1.8, 0.75), 0.8),
        Box((5.0, 5.5, 0.0), (5.5, 6.0, 1.0), 0.6),
        Box((6.5, 1.0, 0.0), (7.9, 1.4, 1.8), 0.4),
        Box((3.5, 6.8, 0.0), (4.5, 7.9, 0.45), 0.9),
        Box((4.2, 3.0, 0.0), (4.5, 3.3, 1.1), 0.7),
    ]
    off = np.array([0.0071, 0.0043, 0.0])  # faces off the cell boundaries
    boxes = [Box(tuple(np.add(b.lo, off)), tuple(np.add(b.hi, off)), b.saliency) for b in boxes]
    K = intrinsics(width, height, hfov_deg=69.5)
    frames = []
    for k in range(n_poses):
        a = 2 * math.pi * k / n_poses
        x, y = 4.0 + 2.0 * math.cos(a), 4.0 + 2.0 * math.sin(a)
        T = look_at((x, y, 0.9), a + math.pi / 2 + rng.normal(0, 0.2), 0.25)
        depth, sal = render(boxes, T, K, width, height)
        frames.append((depth, K, T, sal))
    return frames


def time_core(frames, n: int, params: MapperParams):
    rp, occ = Reprojector(params), OccupancyMap(params)
    for depth, K, T, sal in frames:  # warm-up: caches, first tiles
        p = rp.project(depth, K, T, sal)
        occ.integrate(p.touched, p.occupied)
    out, cells = [], []
    for k in range(n):
        depth, K, T, sal = frames[k % len(frames)]
        t0, c0 = time.perf_counter(), time.thread_time()
        p = rp.project(depth, K, T, sal)
        occ.integrate(p.touched, p.occupied)
        out.append((time.perf_counter() - t0, time.thread_time() - c0))
        cells.append(len(p.cells))
    return out, cells


def time_naive(frames, n: int, params: MapperParams):
    nm = NaiveMapper(params)
    out, cells = [], []
    for k in range(n):
        depth, K, T, sal = frames[k % len(frames)]
        t0, c0 = time.perf_counter(), time.thread_time()
        vis = nm.process(depth, K, T, sal)
        out.append((time.perf_counter() - t0, time.thread_time() - c0))
        cells.append(len(vis))
    return out, cells


def row(table, name, times, cells, target=None):
    ms = sorted(1e3 * w for w, _ in times)
    cpu = statistics.median(1e3 * c for _, c in times)
    med = statistics.median(ms)
    p90 = ms[min(len(ms) - 1, int(0.9 * len(ms)))]
    verdict = "" if target is None else ("PASS" if med <= target else "FAIL")
    table.row(name, med, p90, cpu, len(ms), int(statistics.median(cells)), verdict)
    return med


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--naive-frames", type=int, default=8)
    args = ap.parse_args(argv)
    rep = Report("bench_mapper", args)
    frames = scene_frames(8, 640, 480)
    base = MapperParams()
    pts = [int(np.count_nonzero(f[0])) for f in frames]
    print(
        f"640x480 depth, {len(frames)} poses in a furnished 8 m room, "
        f"median {int(statistics.median(pts))} valid pixels per frame; beta = 0.02 m"
    )
    print(
        f"load average before the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
        "(wall-clock times suffer on a shared machine; cpu ms = this thread's CPU time)"
    )
    t = rep.table(
        "per 640x480 depth frame",
        [
            Column("variant", width=34),
            Column("median", "ms", ".2f"),
            Column("p90", "ms", ".2f"),
            Column("cpu", "ms", ".2f"),
            Column("frames", "", "d"),
            Column("vis cells", "", "d"),
            Column(f"<= {TARGET_MS:g} ms"),
        ],
    )
    med = row(t, "core (max_rays=256, default)", *time_core(frames, args.frames, base), TARGET_MS)
    for rays in (0, 1024):
        p = MapperParams(max_rays=rays)
        row(t, f"core (max_rays={rays})", *time_core(frames, args.frames, p))
    naive = row(t, "naive reference (max_rays=256)", *time_naive(frames, args.naive_frames, base))
    print()
    rep.note(
        f"core vs naive: {naive / med:.1f}x faster; target {TARGET_MS} ms: "
        f"{'PASS' if med <= TARGET_MS else 'FAIL'}"
    )
    rep.save()
    return 0 if med <= TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
