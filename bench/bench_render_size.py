"""Which render size can the study use? Time for a fixed obstacle to reach m = 0.5.

    python bench/bench_render_size.py [--sizes 160x120 320x240 640x480] [--rate-hz 10]

The robot stands still in E1, ``--distance-m`` in front of workstation 1 and facing
it; the lockstep perception chain (saliency -> mapper -> memory, the study's own
code) runs at ``--rate-hz``. For each render size the table gives the time until the
mean attentiveness over the workstation's occupied cells reaches 0.5, and that
mean after 1 s, 2 s and 5 s. Eq. 3 normalises the attention rate over the visible
cells, and how many 2 cm cells a frame reaches depends on its pixels, so the render
size is not neutral; the study uses the smallest size whose time-to-0.5 is within
20 % of 640x480's (docs/study.md).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from bench.report import Column, Report  # noqa: E402
from services.sim.core import SimCore, SimCoreParams  # noqa: E402
from services.sim.render import CameraSpec  # noqa: E402
from services.study.pipeline import ChainParams, Perception  # noqa: E402


def obstacle_cells(perception: Perception, obstacle, margin_m: float = 0.06):
    """(i, j) of occupied map cells on ``obstacle``'s footprint (within a margin)."""
    res = perception.cfg.mapper.resolution_m
    xs = [b[0] for b in obstacle.boxes] + [d[0] for d in obstacle.discs]
    ys = [b[1] for b in obstacle.boxes] + [d[1] for d in obstacle.discs]
    r = 1.5
    (ox, oy), grid = perception.occ.window(min(xs) - r, min(ys) - r, max(xs) + r, max(ys) + r)
    rows, cols = np.nonzero(grid == 100)
    cx, cy = ox + (cols + 0.5) * res, oy + (rows + 0.5) * res
    keep = np.array(
        [obstacle.distance_m((x, y)) <= margin_m for x, y in zip(cx, cy, strict=True)], dtype=bool
    )
    return (np.floor(cx[keep] / res).astype(np.int64), np.floor(cy[keep] / res).astype(np.int64))


def time_to_half(
    size: tuple[int, int], rate_hz: float, distance_m: float, horizon_s: float
) -> dict:
    w, h = size
    sim = SimCore(
        "e1_hallway",
        SimCoreParams(camera=CameraSpec(width_px=w, height_px=h), camera_rate_hz=rate_hz),
        seed=1,
    )
    ws = next(o for o in sim.obstacles if o.name == "workstation_1")
    area = sim.env.working_areas[0]
    face_y = area.center[1] + 0.40  # the workstation's front face
    sim.place((area.center[0], face_y - distance_m), yaw_deg=90.0)
    perception = Perception(ChainParams())
    period = 1.0 / rate_hz
    t, t_half, at = 0.0, math.nan, {}
    wall0 = time.perf_counter()
    n = 0
    while t <= horizon_s + 1e-9:
        sim.step(0.0, 0.0, period)
        f = sim.render()
        perception.frame(f.stamp_s, f.rgb, f.depth, f.K, f.T_world_camera)
        n += 1
        t = n * period
        i, j = obstacle_cells(perception, ws)
        m = float(perception.mem.values_at_cells(i, j).mean()) if len(i) else 0.0
        for mark in (1.0, 2.0, 5.0):
            if mark not in at and t >= mark - 1e-9:
                at[mark] = m
        if math.isnan(t_half) and m >= 0.5:
            t_half = t
    sim.close()
    return {
        "size": f"{w}x{h}",
        "t_half_s": t_half,
        "m": at,
        "cells": int(len(i)),
        "wall_per_frame_ms": 1000 * (time.perf_counter() - wall0) / n,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", nargs="+", default=["160x120", "320x240", "640x480"])
    p.add_argument("--rate-hz", type=float, default=10.0)
    p.add_argument("--distance-m", type=float, default=1.5)
    p.add_argument("--horizon-s", type=float, default=6.0)
    args = p.parse_args()
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes]
    rows = [time_to_half(s, args.rate_hz, args.distance_m, args.horizon_s) for s in sizes]
    ref = next((r for r in rows if r["size"] == "640x480"), rows[-1])
    print(
        f"\nstanding {args.distance_m} m in front of E1 workstation 1, AME at {args.rate_hz:g} Hz\n"
    )
    rep = Report("bench_render_size", args)
    table = rep.table(
        "attentiveness build-up by render size",
        [
            "render",
            Column("time to m = 0.5", "s", ".1f"),
            Column(f"vs {ref['size']}", "%", "+.0f"),
            Column("m at 1 s", "", ".2f"),
            Column("m at 2 s", "", ".2f"),
            Column("m at 5 s", "", ".2f"),
            Column("occupied cells", "", "d"),
            Column("per frame", "ms", ".0f"),
        ],
    )
    for r in rows:
        rel = r["t_half_s"] / ref["t_half_s"] - 1 if ref["t_half_s"] > 0 else math.nan
        table.row(
            r["size"],
            r["t_half_s"],
            100 * rel,
            r["m"].get(1.0, math.nan),
            r["m"].get(2.0, math.nan),
            r["m"].get(5.0, math.nan),
            r["cells"],
            r["wall_per_frame_ms"],
        )
    ok = [r for r in rows if abs(r["t_half_s"] / ref["t_half_s"] - 1) <= 0.2]
    if ok:
        print()
        rep.note(f"smallest size within 20 % of {ref['size']}: {ok[0]['size']}")
    rep.save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
