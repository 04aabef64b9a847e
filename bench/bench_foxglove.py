"""Foxglove bridge: what each AME message costs to convert, at the system's sizes and rates.

    python bench/bench_foxglove.py            # ~30 s
    python bench/bench_foxglove.py --quick

Per message type, on one CPU (cv2.setNumThreads(1)), median over repetitions:
- decode: ``common.schema`` decode + validation of the msgpack payload (every AME node pays
  this; the baseline the conversion is compared with),
- convert: ``services.foxglove.convert.Converter.convert`` (JPEG encoding, grid packing, ...),
- serialise: protobuf encoding of the results (what the SDK does per message it sends),
and the share of one core this takes at the bridge's default rate bound (camera 10 Hz,
saliency 10 Hz, maps 2 Hz, tf and force 50 Hz) and, for a recording (``ame record
--foxglove``/``ame export``, no bound), at the rate the services publish.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import Column, Report  # noqa: E402
from common.geometry import yaw_quaternion  # noqa: E402
from common.schema import (  # noqa: E402
    AttentivenessMap,
    HapticForce,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SaliencyMap,
)
from services.foxglove import convert as cv  # noqa: E402


def messages():
    rng = np.random.default_rng(0)
    t = np.eye(4)
    # a smooth picture like the sim's renders (pure noise would make JPEG look far worse)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 6)
    frame = RgbdFrame(
        1.0,
        1,
        640,
        480,
        (500.0, 500.0, 320.0, 240.0),
        rgb,
        rng.uniform(0.3, 9.0, (480, 640)).astype(np.float32),
        t,
    )
    sal = SaliencyMap(1.0, 1, "itti", rng.uniform(0, 1, (120, 160)).astype(np.float32))
    occ = OccupancyGrid(
        1.0, 1, 0.02, (-10.0, -10.0), rng.choice(np.array([-1, 0, 100], np.int8), (1000, 1000))
    )
    att = AttentivenessMap(
        1.0, 1, 0.02, (-4.0, -4.0), rng.uniform(0, 1, (400, 400)).astype(np.float32)
    )
    odom = Odometry(1.0, 1, (0.5, 0.2, 0.0), yaw_quaternion(0.3), (0.1, 0, 0), (0, 0, 0.1))
    force = HapticForce(1.0, 1, "amgpf", (2.0, -1.0), force_gpf=(3.0, -1.5))
    # (name, message, bridge bound Hz, service publish Hz)
    return frame, [
        ("RgbdFrame 640x480", frame, 10, 10),
        ("SaliencyMap 160x120", sal, 10, 10),
        ("OccupancyGrid 1000x1000", occ, 2, 2),
        ("AttentivenessMap 400x400", att, 2, 10),
        ("Odometry", odom, 50, 200),
        ("HapticForce", force, 50, 1000),
    ]


def median_us(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def serialise(outs):
    for _topic, m in outs:
        if not isinstance(m, dict):
            m.encode()


def run(reps: int, rep: Report) -> None:
    cv2.setNumThreads(1)
    frame, rows = messages()
    table = rep.table(
        "per message",
        [
            Column("message", width=24),
            "variant",
            Column("outputs", "", "d"),
            Column("decode", "us", ".0f"),
            Column("convert", "us", ".0f"),
            Column("serialise", "us", ".0f"),
            Column("convert / decode", "", ".1f"),
            Column("core at bound", "%", ".2f"),
            Column("core recording", "%", ".2f"),
        ],
    )
    for variant in ("jpeg", "raw"):
        conv = cv.Converter(cv.ConvertParams(camera_format=variant))
        conv.observe(frame)
        conv.observe(rows[4][1])
        for name, msg, bound_hz, pub_hz in rows:
            if variant == "raw" and not isinstance(msg, RgbdFrame):
                continue
            payload = msg.encode()
            cls = type(msg)
            dec = median_us(lambda p=payload, c=cls: c.decode(p), reps)
            outs = conv.convert(msg, time.time_ns())
            con = median_us(lambda m=msg, c=conv: c.convert(m, time.time_ns()), reps)
            ser = median_us(lambda o=outs: serialise(o), reps)
            per = con + ser
            table.row(
                name,
                variant,
                len(outs),
                dec,
                con,
                ser,
                con / dec,
                per * bound_hz / 1e4,
                per * pub_hz / 1e4,
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    rep = Report("bench_foxglove", args)
    run(15 if args.quick else 60, rep)
    rep.save()


if __name__ == "__main__":
    main()
