"""ROS 2 bridge benchmark: the cost of one RealSense-sized frame through the bridge.

    python bench/bench_ros2.py               # 640x480, 200 repetitions
    python bench/bench_ros2.py --reps 50

Per 640x480 frame (colour rgb8 + aligned depth 16UC1 + CameraInfo), median and p95 over the
repetitions, in the same run:
  - rosbags CDR decode of the colour Image, the depth Image and the CameraInfo;
  - the core conversions (colour -> RGB, depth mm -> float32 m, K);
  - the AME RgbdFrame msgpack encode that follows (the baseline every frame source pays);
  - the whole path per frame (decode + convert + encode);
and per 1000x1000 occupancy grid (the mapper's 20 m window) the OccupancyGrid build + CDR
encode. The bridge receives frames at up to 30 Hz (33 ms each) and publishes 10 Hz.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import Column, Report  # noqa: E402
from common.schema import RgbdFrame  # noqa: E402
from services.ros2.cdr import Codec  # noqa: E402
from services.ros2.core import color_to_rgb, depth_to_metres, intrinsics, occupancy_to_ros  # noqa: E402


def timed(fn, reps):
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(out)), float(np.percentile(out, 95))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args(argv)
    w, h, reps = args.width, args.height, args.reps
    c = Codec("jazzy")
    T = c.T
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    mm = rng.integers(300, 5000, (h, w)).astype("<u2")
    hdr = c.header(1, 0, "camera_color_optical_frame")
    color_cdr = c.encode(
        "sensor_msgs/msg/Image",
        T["sensor_msgs/msg/Image"](
            header=hdr,
            height=h,
            width=w,
            encoding="rgb8",
            is_bigendian=0,
            step=3 * w,
            data=rgb.reshape(-1),
        ),
    )
    depth_cdr = c.encode(
        "sensor_msgs/msg/Image",
        T["sensor_msgs/msg/Image"](
            header=hdr,
            height=h,
            width=w,
            encoding="16UC1",
            is_bigendian=0,
            step=2 * w,
            data=mm.view(np.uint8).reshape(-1),
        ),
    )
    roi = T["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    info_cdr = c.encode(
        "sensor_msgs/msg/CameraInfo",
        T["sensor_msgs/msg/CameraInfo"](
            header=hdr,
            height=h,
            width=w,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([600.0, 0, w / 2, 0, 600.0, h / 2, 0, 0, 1]),
            r=np.eye(3).reshape(-1),
            p=np.zeros(12),
            binning_x=0,
            binning_y=0,
            roi=roi,
        ),
    )

    def decode():
        return (
            c.decode("sensor_msgs/msg/Image", color_cdr),
            c.decode("sensor_msgs/msg/Image", depth_cdr),
            c.decode("sensor_msgs/msg/CameraInfo", info_cdr),
        )

    cm, dm, im = decode()

    def convert():
        return (
            color_to_rgb(cm.height, cm.width, cm.encoding, cm.is_bigendian, cm.step, cm.data),
            depth_to_metres(
                dm.height, dm.width, dm.encoding, dm.is_bigendian, dm.step, dm.data, 0.0, 20.0
            ),
            intrinsics(im.height, im.width, im.k),
        )

    out_rgb, out_depth, (K, _, _) = convert()

    def encode():
        return RgbdFrame(
            stamp=1.0, seq=1, width=w, height=h, K=K, rgb=out_rgb, depth=out_depth
        ).encode()

    def whole():
        a, b, i = decode()
        r = color_to_rgb(a.height, a.width, a.encoding, a.is_bigendian, a.step, a.data)
        d = depth_to_metres(
            b.height, b.width, b.encoding, b.is_bigendian, b.step, b.data, 0.0, 20.0
        )
        k, _, _ = intrinsics(i.height, i.width, i.k)
        RgbdFrame(stamp=1.0, seq=1, width=w, height=h, K=k, rgb=r, depth=d).encode()

    grid = rng.choice(np.array([-1, 0, 100], np.int8), (1000, 1000))

    def grid_out():
        g = occupancy_to_ros(grid, 0.02, (-10.0, -10.0))
        c.encode("nav_msgs/msg/OccupancyGrid", c.occupancy_grid(g, 1, 0, "odom"))

    rows = [
        ("CDR decode: colour + depth + CameraInfo (rosbags)", decode),
        ("convert: RGB, depth mm -> m, K (core)", convert),
        ("AME RgbdFrame encode (baseline)", encode),
        ("whole frame: decode + convert + encode", whole),
        ("OccupancyGrid 1000x1000: build + CDR encode", grid_out),
    ]
    print(f"ROS 2 bridge, {w}x{h} frames, {reps} repetitions")
    rep = Report("bench_ros2", args)
    table = rep.table(
        f"ROS 2 bridge, {w}x{h} frames",
        [Column("step", width=52), Column("median", "ms", ".2f"), Column("p95", "ms", ".2f")],
    )
    for name, fn in rows:
        fn()
        med, p95 = timed(fn, reps)
        table.row(name, med, p95)
    rep.save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
