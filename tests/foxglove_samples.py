"""Small AME messages with known values, for the Foxglove tests."""

from __future__ import annotations

import numpy as np

from common.geometry import yaw_quaternion
from common.schema import AttentivenessMap, OccupancyGrid, Odometry, RgbdFrame


def frame(seq: int, rng=None, h: int = 6, w: int = 8) -> RgbdFrame:
    rng = rng or np.random.default_rng(seq)
    t = np.eye(4)
    t[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]  # optical, looking +x
    t[:3, 3] = [1.1, 2.0, 0.9]
    return RgbdFrame(
        10.0 + seq * 0.1,
        seq,
        w,
        h,
        (8.0, 8.0, 4.0, 3.0),
        rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        rng.uniform(0.3, 5.0, (h, w)).astype(np.float32),
        t,
    )


def odom(seq: int = 1, x: float = 1.0, y: float = 2.0, yaw: float = 0.5) -> Odometry:
    return Odometry(
        10.0 + seq * 0.1, seq, (x, y, 0.0), yaw_quaternion(yaw), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    )


def occupancy(seq: int = 1, value: int = 100) -> OccupancyGrid:
    data = np.zeros((4, 5), np.int8)
    data[0, 0] = -1
    data[2, 3] = value
    return OccupancyGrid(10.0, seq, 0.05, (0.5, -1.25), data)


def attentiveness(seq: int = 1) -> AttentivenessMap:
    data = np.linspace(0.0, 1.0, 40 * 30, dtype=np.float32).reshape(30, 40)
    return AttentivenessMap(10.0, seq, 0.1, (-1.0, -0.5), data)
