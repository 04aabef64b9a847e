"""Overload run shared by tests/test_reliability.py and bench/bench_overload.py.

Starts saliency, mapper, memory and haptics (real services, ``ame up``) and plays
the camera/odometry host from this process: RgbdFrames at ``rate_factor`` times the
nominal camera rate (deploy/config/sim.json5: 10 Hz at 640x480) and odometry at its
nominal 200 Hz, for ``duration_s``. Measures, by frame ``seq``:

- latency from publishing a frame to its SaliencyMap and its VisibleCells arriving
  back here (percentiles; frames that were dropped as stale have none),
- the share of frames processed and the services' ``dropped_stale`` counters,
- each service's resident memory (RSS), sampled every 0.5 s: after warm-up, peak, end.
"""

from __future__ import annotations

import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil
import zenoh

from common.schema import ENCODING, Odometry, RgbdFrame, SaliencyMap, VisibleCells
from tests.hostlayout import Up, ame_json, pipeline_profile
from tests.kit import client_config, free_port, wait_for

SERVICES = ("saliency", "mapper", "memory", "haptics")
NOMINAL_HZ, WIDTH, HEIGHT, ODOM_HZ = 10.0, 640, 480, 200.0

# camera 0.5 m above the floor looking along world +x (camera x right, y down, z forward)
T_WORLD_CAMERA = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0]]
)


def scene(k: int, width: int = WIDTH, height: int = HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """A grey room with a bright box that moves sideways with ``k``: rgb and depth."""
    rgb = np.full((height, width, 3), 90, np.uint8)
    depth = np.full((height, width), 3.0, np.float32)
    x0 = (width // 8) * (k % 6)
    y0 = height // 3
    rgb[y0 : y0 + height // 3, x0 : x0 + width // 6] = (230, 40, 30)
    depth[y0 : y0 + height // 3, x0 : x0 + width // 6] = 1.5
    return rgb, depth


def percentiles(values: list[float]) -> dict:
    if not values:
        return {"n": 0}
    a = np.asarray(values) * 1e3
    return {
        "n": len(values),
        "p50_ms": float(np.percentile(a, 50)),
        "p95_ms": float(np.percentile(a, 95)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


@dataclass
class OverloadResult:
    rate_hz: float
    duration_s: float
    frames_sent: int = 0
    saliency_latency_s: dict[int, float] = field(default_factory=dict)
    visible_latency_s: dict[int, float] = field(default_factory=dict)
    rss_mb: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    exited: bool = False

    def latencies(self, which: str, part: slice = slice(None)) -> list[float]:
        d = self.saliency_latency_s if which == "saliency" else self.visible_latency_s
        seqs = sorted(d)[part]
        return [d[s] for s in seqs]

    def thirds(self, which: str) -> tuple[list[float], list[float]]:
        seqs = sorted(self.saliency_latency_s if which == "saliency" else self.visible_latency_s)
        n = len(seqs) // 3
        return self.latencies(which, slice(0, n)), self.latencies(which, slice(len(seqs) - n, None))

    def rss_summary(self, warmup_s: float) -> dict[str, dict]:
        out = {}
        for name, samples in self.rss_mb.items():
            after = [m for t, m in samples if t >= warmup_s] or [m for _, m in samples]
            out[name] = {
                "after_warmup_mb": after[0],
                "peak_mb": max(m for _, m in samples),
                "end_mb": samples[-1][1],
            }
        return out

    def dropped(self) -> dict[str, int]:
        out = {}
        for svc, st in self.status.items():
            ins = st.get("counters", {}).get("inputs", {})
            out[svc] = sum(e.get("dropped_stale", 0) for e in ins.values())
        return out


def run_overload(
    tmp_path: Path,
    duration_s: float,
    rate_factor: float = 3.0,
    width: int = WIDTH,
    height: int = HEIGHT,
    light: bool = True,
) -> OverloadResult:
    """``light``: haptics at 250 Hz instead of 1 kHz (frames stay full size)."""
    robot = f"load{uuid.uuid4().hex[:6]}"
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    profile = pipeline_profile(
        tmp_path, robot, port, services=SERVICES, light=light, extra={"mapper": ["max_rays=128"]}
    )
    up = Up(profile, ready_timeout_s=120)
    res = OverloadResult(NOMINAL_HZ * rate_factor, duration_s)
    session = None
    try:
        wait_for(
            lambda: up.has(f"all {len(SERVICES) + 1} services up"),
            120,
            period_s=0.2,
            what="services ready",
        )
        session = zenoh.open(client_config(endpoint, mode="peer"))
        _play(session, up, robot, res, rate_factor, width, height)
        res.status = ame_json("status", "--robot", robot, "--connect", endpoint) or {}
        res.exited = up.has("exited with code")
    finally:
        if session is not None:
            session.close()
        up.stop()
    return res


def _play(
    session, up: Up, robot: str, res: OverloadResult, rate_factor: float, width: int, height: int
) -> None:
    sent_at: dict[int, float] = {}
    lock = threading.Lock()

    def on_result(cls, store):
        def cb(sample):
            t = time.monotonic()
            try:
                msg = cls.decode(sample.payload.to_bytes())
            except Exception:
                return
            with lock:
                if msg.seq in sent_at and msg.seq not in store:
                    store[msg.seq] = t - sent_at[msg.seq]

        return cb

    subs = [
        session.declare_subscriber(
            f"ame/{robot}/saliency", on_result(SaliencyMap, res.saliency_latency_s)
        ),
        session.declare_subscriber(
            f"ame/{robot}/map/visible", on_result(VisibleCells, res.visible_latency_s)
        ),
    ]
    enc = zenoh.Encoding(ENCODING)
    frames = session.declare_publisher(
        f"ame/{robot}/camera/rgbd", encoding=enc, congestion_control=zenoh.CongestionControl.BLOCK
    )
    odom = session.declare_publisher(f"ame/{robot}/odom", encoding=enc)
    K = (width * 0.9, width * 0.9, width / 2, height / 2)
    scenes = [scene(k, width, height) for k in range(6)]
    procs = {n: psutil.Process(up.child(n).pid) for n in SERVICES}
    res.rss_mb = {n: [] for n in SERVICES}
    stop = threading.Event()

    def odom_loop():
        seq, period, t_next = 0, 1.0 / ODOM_HZ, time.monotonic()
        while not stop.is_set():
            seq += 1
            odom.put(
                Odometry(
                    stamp=time.time(),
                    seq=seq,
                    position=(0.0, 0.0, 0.0),
                    orientation=(1.0, 0.0, 0.0, 0.0),
                    linear_velocity=(0.0, 0.0, 0.0),
                    angular_velocity=(0.0, 0.0, 0.0),
                ).encode()
            )
            t_next += period
            stop.wait(max(0.0, t_next - time.monotonic()))

    def rss_loop():
        t0 = time.monotonic()
        while not stop.wait(0.5):
            for n, pr in procs.items():
                try:
                    res.rss_mb[n].append((time.monotonic() - t0, pr.memory_info().rss / 2**20))
                except psutil.Error:
                    pass

    threads = [threading.Thread(target=f, daemon=True) for f in (odom_loop, rss_loop)]
    for t in threads:
        t.start()
    period = 1.0 / (NOMINAL_HZ * rate_factor)
    t_start = time.monotonic()
    t_next, seq = t_start, 0
    try:
        while time.monotonic() - t_start < res.duration_s:
            seq += 1
            rgb, depth = scenes[seq % len(scenes)]
            payload = RgbdFrame(
                stamp=time.time(),
                seq=seq,
                width=width,
                height=height,
                K=K,
                rgb=rgb,
                depth=depth,
                T_world_camera=T_WORLD_CAMERA,
            ).encode()
            with lock:
                sent_at[seq] = time.monotonic()
            frames.put(payload)
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                t_next = time.monotonic()  # cannot keep up: send as fast as we can
        res.frames_sent = seq
        time.sleep(2.0)  # results of the last frames still in flight
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=2.0)
        del subs
