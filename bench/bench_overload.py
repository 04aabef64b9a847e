"""Overload benchmark: camera frames at 1x and 3x the nominal rate through the real services.

Runs saliency, mapper, memory and haptics (``ame up`` on a free loopback port) and
plays the camera host from this process: 640x480 RgbdFrames at N x 10 Hz plus
odometry at 200 Hz, for ``--duration`` seconds per variant (default 60, the issue's
figure). Prints, per variant: frames sent and processed, dropped_stale counters,
latency percentiles from publishing a frame to its SaliencyMap and its VisibleCells
arriving back, the latency in the first and last third (growth = queueing), and
each service's RSS after warm-up, peak and at the end.

    python bench/bench_overload.py                     # 1x and 3x, 60 s each
    python bench/bench_overload.py --duration 20 --factors 3
    python bench/bench_overload.py --full-rate         # haptics at 1 kHz as shipped
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import Column, Report  # noqa: E402
from tests.overload import SERVICES, percentiles, run_overload  # noqa: E402


def _latency(p: dict) -> tuple:
    """p50, p95, p99, max in ms and the count (None where nothing arrived)."""
    if not p.get("n"):
        return (None, None, None, None, 0)
    return (p["p50_ms"], p["p95_ms"], p["p99_ms"], p["max_ms"], p["n"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per variant")
    ap.add_argument("--factors", default="1,3", help="rate factors to compare (default 1,3)")
    ap.add_argument(
        "--full-rate",
        action="store_true",
        help="haptics at its shipped 1 kHz (default: 250 Hz, to share the CPU)",
    )
    args = ap.parse_args(argv)
    rep = Report("bench_overload", args)
    results = []
    for factor in (float(f) for f in args.factors.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            print(
                f"running {factor:g}x ({factor * 10:g} Hz) for {args.duration:g} s ...", flush=True
            )
            results.append(
                (factor, run_overload(Path(tmp), args.duration, factor, light=not args.full_rate))
            )
    warm = min(10.0, args.duration / 3)
    print()
    counts = rep.table(
        "frames",
        [
            Column("factor", "x", "g"),
            Column("frames sent", "", "d"),
            Column("rate", "Hz", "g"),
            Column("duration", "s", "g"),
            Column("saliency maps", "", "d"),
            Column("saliency", "%", ".0f"),
            Column("map/visible", "", "d"),
            Column("map/visible", "%", ".0f"),
            "dropped_stale",
            "service exited",
        ],
    )
    for factor, r in results:
        sent = max(r.frames_sent, 1)
        n_sal, n_vis = len(r.saliency_latency_s), len(r.visible_latency_s)
        counts.row(
            factor,
            r.frames_sent,
            r.rate_hz,
            r.duration_s,
            n_sal,
            100 * n_sal / sent,
            n_vis,
            100 * n_vis / sent,
            str(r.dropped()),
            str(r.exited),
        )
    print()
    lat = rep.table(
        "latency from publishing a frame",
        [
            Column("factor", "x", "g"),
            Column("to", width=20),
            Column("part", width=11),
            Column("p50", "ms", ".1f"),
            Column("p95", "ms", ".1f"),
            Column("p99", "ms", ".1f"),
            Column("max", "ms", ".1f"),
            Column("n", "", "d"),
        ],
    )
    for factor, r in results:
        for which, label in (("saliency", "saliency"), ("visible", "map/visible")):
            first, last = r.thirds(which)
            for part, values in (
                ("all", r.latencies(which)),
                ("first third", first),
                ("last third", last),
            ):
                lat.row(factor, label, part, *_latency(percentiles(values)))
    print()
    mem = rep.table(
        f"RSS after {warm:g} s warm-up, peak and at the end",
        [
            Column("factor", "x", "g"),
            Column("service", width=9),
            Column("after warm-up", "MB", ".1f"),
            Column("peak", "MB", ".1f"),
            Column("end", "MB", ".1f"),
        ],
    )
    for factor, r in results:
        rss = r.rss_summary(warm)
        for name in SERVICES:
            if name in rss:
                x = rss[name]
                mem.row(factor, name, x["after_warmup_mb"], x["peak_mb"], x["end_mb"])
    rep.save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
