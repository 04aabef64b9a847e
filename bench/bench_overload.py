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

from tests.overload import SERVICES, percentiles, run_overload  # noqa: E402


def _fmt(p: dict) -> str:
    if not p.get("n"):
        return "-"
    return (f"{p['p50_ms']:7.1f} {p['p95_ms']:7.1f} {p['p99_ms']:7.1f} {p['max_ms']:7.1f} "
            f"(n={p['n']})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per variant")
    ap.add_argument("--factors", default="1,3", help="rate factors to compare (default 1,3)")
    ap.add_argument("--full-rate", action="store_true",
                    help="haptics at its shipped 1 kHz (default: 250 Hz, to share the CPU)")
    args = ap.parse_args(argv)
    results = []
    for factor in (float(f) for f in args.factors.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            print(f"running {factor:g}x ({factor * 10:g} Hz) for {args.duration:g} s ...",
                  flush=True)
            results.append((factor, run_overload(Path(tmp), args.duration, factor,
                                                 light=not args.full_rate)))
    warm = min(10.0, args.duration / 3)
    print("\nlatency, ms:                      p50     p95     p99     max")
    for factor, r in results:
        print(f"\n== {factor:g}x: {r.frames_sent} frames at {r.rate_hz:g} Hz for "
              f"{r.duration_s:g} s; service exited: {r.exited}")
        for which, label in (("saliency", "frame -> saliency   "),
                             ("visible", "frame -> map/visible")):
            first, last = r.thirds(which)
            print(f"  {label}         {_fmt(percentiles(r.latencies(which)))}")
            print(f"    first third            {_fmt(percentiles(first))}")
            print(f"    last third             {_fmt(percentiles(last))}")
        sent = max(r.frames_sent, 1)
        print(f"  processed: saliency {len(r.saliency_latency_s)} "
              f"({100 * len(r.saliency_latency_s) / sent:.0f} %), map/visible "
              f"{len(r.visible_latency_s)} ({100 * len(r.visible_latency_s) / sent:.0f} %)")
        print(f"  dropped_stale: {r.dropped()}")
        print(f"  RSS MB (after {warm:g} s warm-up / peak / end):")
        rss = r.rss_summary(warm)
        for name in SERVICES:
            if name in rss:
                x = rss[name]
                print(f"    {name:<9} {x['after_warmup_mb']:7.1f} {x['peak_mb']:7.1f} "
                      f"{x['end_mb']:7.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
