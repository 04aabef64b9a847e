"""ROS 2 bridge benchmark: one SLAM map (nav_msgs/OccupancyGrid) into AME.

    python bench/bench_ros2_slam.py            # 20 repetitions per row
    python bench/bench_ros2_slam.py --reps 5

For RTAB-Map-like 5 cm grids of 40 m and 60 m side (9 M cells at 2 cm), whole (no
map_window_m), median and p95 in ms, in the same run:
  - rosbags CDR decode of the OccupancyGrid (what every /map costs the bridge; baseline);
  - grid_from_ros kept at 5 cm (the check and copy only);
  - grid_from_ros resampled onto AME's 2 cm cells (the default), and with a turned origin;
  - the AME OccupancyGrid msgpack encode of the 2 cm result;
  - haptics' update_occupancy on it (decode excluded: the obstacle extraction of one map).
RTAB-Map publishes /map at its detection rate (1 Hz by default).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import Column, Report  # noqa: E402
from common.schema import OccupancyGrid  # noqa: E402
from services.haptics.core import HapticsEngine  # noqa: E402
from services.ros2.cdr import Codec  # noqa: E402
from services.ros2.core import RosGrid  # noqa: E402
from services.ros2.slam import grid_from_ros  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
from bench_ros2 import timed  # noqa: E402  (one timing helper for both ROS 2 benches)


def slam_grid(side_m, res=0.05, seed=0):
    n = int(round(side_m / res))
    rng = np.random.default_rng(seed)
    data = np.where(rng.random((n, n)) < 0.05, 100, 0).astype(np.int8)
    data[: n // 5] = -1
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20)
    args = ap.parse_args(argv)
    codec = Codec("jazzy")
    rep = Report("bench_ros2_slam", args)
    table = rep.table(
        "one SLAM map into AME",
        [
            Column("map", width=16),
            Column("step", width=34),
            Column("median", "ms", ".2f"),
            Column("p95", "ms", ".2f"),
        ],
    )
    results = [bench_side(codec, side, args.reps, table) for side in (40.0, 60.0)]
    print()
    for text in results:
        rep.note(text)
    rep.save()
    return 0


def bench_side(codec, side: float, reps: int, table) -> str:
    turn = (0.0, 0.0, math.sin(0.15), math.cos(0.15))
    data = slam_grid(side)
    n = data.shape[0]
    origin = (-side / 2 + 0.013, -side / 2, 0.0)
    payload = codec.encode(
        "nav_msgs/msg/OccupancyGrid",
        codec.occupancy_grid(RosGrid(0.05, n, n, origin[:2], data.reshape(-1)), 1, 0, "map"),
    )
    msg = codec.decode("nav_msgs/msg/OccupancyGrid", payload)
    flat = msg.data
    g2 = grid_from_ros(0.05, n, n, origin, (0, 0, 0, 1), flat, 0.02)
    ame = OccupancyGrid(stamp=1.0, seq=1, resolution_m=0.02, origin=g2.origin_xy, data=g2.data)
    eng = HapticsEngine()
    eng.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    rows = [
        ("CDR decode (baseline)", lambda: codec.decode("nav_msgs/msg/OccupancyGrid", payload)),
        (
            "kept at 5 cm",
            lambda: grid_from_ros(0.05, n, n, (-side / 2, -side / 2, 0), (0, 0, 0, 1), flat),
        ),
        (
            "resampled onto 2 cm",
            lambda: grid_from_ros(0.05, n, n, origin, (0, 0, 0, 1), flat, 0.02),
        ),
        (
            "resampled, origin turned 17 deg",
            lambda: grid_from_ros(0.05, n, n, origin, turn, flat, 0.02, 64_000_000),
        ),
        ("AME OccupancyGrid encode (2 cm)", ame.encode),
        (
            "haptics update_occupancy (2 cm)",
            lambda: eng.update_occupancy(g2.data, g2.origin_xy, 0.02, 0.0),
        ),
    ]
    label = f"{side:.0f} m, {n}x{n}"
    for name, fn in rows:
        med, p95 = timed(fn, reps)
        table.row(label, name, med, p95)
    return (
        f"{label}: 2 cm result {g2.data.shape[1]}x{g2.data.shape[0]} cells, "
        f"{g2.data.nbytes / 1e6:.1f} MB"
    )


if __name__ == "__main__":
    sys.exit(main())
