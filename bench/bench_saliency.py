"""Saliency benchmarks: per-frame core time on one core, downscale effects, node fps via Zenoh.

    python bench/bench_saliency.py                 # full run (~1-2 min)
    python bench/bench_saliency.py --quick         # fewer repetitions (shared machines)

1. Per-frame time of the saliency core (Itti S_m + depth S_d + fusion) at 640x480 and
   1024x768, pinned to one CPU with cv2.setNumThreads(1): the fast core at start_level 0
   (the faithful model), 1 and 2, with the default glibc allocator and with the allocator
   setting the node uses (common.tuning.keep_freed_memory), against the
   straightforward full-resolution float64 implementation of the same model
   (services.saliency.reference) in the same run.
2. Effect of start_level 1 and 2 on the output, against start_level 0: correlation, mean
   and max absolute difference of S_m, distance of the most salient point, and the
   pop-out hit rate on singleton displays.
3. ``python -m services.saliency`` in its own process (pinned to one CPU), fed 640x480
   RgbdFrames through a Zenoh router in this process: delivered maps per second and
   frame-to-map latency when offered 30 Hz, and the sustained rate when offered 100 Hz.
4. The round trip, one frame at a time: a 640x480 RgbdFrame put on ``camera/rgbd`` ->
   its SaliencyMap received (and decoded) here, through the same router, next to the
   core's time on the same frame, an echo process that answers each frame with a
   ready-made map payload of the same size (the transport alone), the in-process cost
   of each serialisation step, and pySaliencyMap (the implementation the paper used)
   on the same frame when it can be imported (``--pysaliencymap DIR``, or on sys.path;
   it is not a dependency and is never vendored: obtain it separately for this).
5. The search-array study of docs/saliency.md: 8x8 arrays (tests/test_saliency_arrays.py)
   of ten display types at 640x480, 320x240 and 160x120, 5 interior target positions x
   3 item shapes each (420 displays): targets found and the smallest and median
   margin (target peak / best distractor peak), for this model and pySaliencyMap.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.keys import Keys  # noqa: E402
from common.perception import (  # noqa: E402
    FusionParams,
    depth_saliency,
    fuse,
    to_8bit,  # noqa: E402
)
from common.schema import RgbdFrame, SaliencyMap  # noqa: E402
from common.tuning import keep_freed_memory  # noqa: E402
from services.saliency import reference  # noqa: E402
from services.saliency.core import IttiModel, IttiParams, SaliencyPipeline  # noqa: E402
from tests.kit import client_config, free_port, router_config, wait_for  # noqa: E402

K = Keys()
SIZES = [(640, 480), (1024, 768)]


def pin_to_one_cpu() -> int:
    cpu = max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)
    return cpu


def clutter(w: int, h: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic indoor-like RGB-D frame: boxes, discs, bars on a shaded wall."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    wall = 150 - 25 * (y / h) + rng.normal(0, 2.0, (h, w))
    rgb = np.clip(np.repeat(wall[..., None], 3, axis=2), 0, 255).astype(np.uint8)
    depth = np.full((h, w), 4.0, np.float32) - (2.0 * y / h).astype(np.float32)
    for _ in range(40):
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.integers(w // 40, w // 8))
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        z = float(rng.uniform(0.6, 3.5))
        kind = rng.integers(0, 3)
        mask = np.zeros((h, w), np.uint8)
        if kind == 0:
            cv2.rectangle(mask, (cx, cy), (cx + size, cy + size // 2), 255, -1)
        elif kind == 1:
            cv2.circle(mask, (cx, cy), size // 2, 255, -1)
        else:
            box = cv2.boxPoints(((cx, cy), (size // 6 + 1, size), float(rng.uniform(0, 180))))
            cv2.fillConvexPoly(mask, box.astype(np.int32), 255)
        rgb[mask > 0] = colour
        depth[mask > 0] = z
    depth[rng.random((h, w)) < 0.02] = 0.0  # dropouts
    return rgb, depth


def singleton(w: int, h: int, odd_at: tuple[int, int], kind: str):
    """Pop-out display (as in the tests): 4x3 items, one odd; returns image and odd box."""
    img = np.full((h, w, 3), 40, np.uint8)
    cw, ch = w / 4, h / 3
    for j in range(3):
        for i in range(4):
            odd = (i, j) == odd_at
            cx, cy, cell = (i + 0.5) * cw, (j + 0.5) * ch, min(cw, ch)
            if kind == "colour":
                cv2.circle(
                    img,
                    (int(cx), int(cy)),
                    int(cell * 0.22),
                    (255, 0, 0) if odd else (0, 0, 255),
                    -1,
                    cv2.LINE_AA,
                )
            elif kind == "intensity":
                cv2.circle(
                    img,
                    (int(cx), int(cy)),
                    int(cell * 0.22),
                    (255,) * 3 if odd else (110,) * 3,
                    -1,
                    cv2.LINE_AA,
                )
            else:
                box = cv2.boxPoints(((cx, cy), (cell * 0.12, cell * 0.55), 90 if odd else 0))
                cv2.fillConvexPoly(img, box.astype(np.int32), (255,) * 3, cv2.LINE_AA)
    i, j = odd_at
    return img, (i * cw, j * ch, (i + 1) * cw, (j + 1) * ch)


def stop_service(proc: subprocess.Popen) -> None:
    """SIGINT to the service's process group; SIGKILL if it has not exited within 5 s."""
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def median_ms(fn, reps: int) -> tuple[float, float, float]:
    """Wall-clock median and p90, and the median of this thread's CPU time, in ms.

    On a shared machine the wall clock includes time the core spent on other
    processes; the CPU time does not (cache and memory contention remain)."""
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return (
        float(np.median(wall)) * 1e3,
        float(np.percentile(wall, 90)) * 1e3,
        float(np.median(cpu)) * 1e3,
    )


def reference_pipeline(rgb, depth, fusion=FusionParams()):
    s_m = reference.saliency(rgb).astype(np.float32)
    return fuse(
        s_m,
        depth_saliency(depth, fusion.depth_min_m, fusion.depth_max_m, fusion.depth_min_span_m),
        fusion.k_m,
        fusion.k_d,
    )


def median_after_idle_ms(fn, reps: int, idle_s: float = 0.01) -> tuple[float, float]:
    """Median and p90 (ms) of ``fn`` when each call follows ``idle_s`` of sleep, as the
    node's calls do in the one-frame-in-flight round trip (on a shared VM an idle CPU
    comes back slower than one kept busy by back-to-back calls)."""
    fn()
    wall = []
    for _ in range(reps):
        time.sleep(idle_s)
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
    return float(np.median(wall)) * 1e3, float(np.percentile(wall, 90)) * 1e3


# ---------------------------------------------------------------------- section 1


def bench_core(reps: int, ref_reps: int) -> list[tuple]:
    frames = {size: clutter(*size, seed=1) for size in SIZES}
    rows = []

    def fast_rows(alloc: str):
        for level in (0, 1, 2):
            pipe = SaliencyPipeline(IttiParams(start_level=level))
            for size in SIZES:
                rgb, depth = frames[size]
                t = median_ms(lambda p=pipe, c=rgb, d=depth: p(c, d), reps)
                rows.append((f"fast core, start_level {level}", alloc, size, *t))

    fast_rows("glibc default")
    tuned = keep_freed_memory()
    alloc = "kept freed memory" if tuned else "glibc default (mallopt n/a)"
    fast_rows(alloc)
    for size in SIZES:
        rgb, depth = frames[size]
        t = median_ms(lambda c=rgb, d=depth: reference_pipeline(c, d), ref_reps)
        rows.append(("reference (full-res float64)", alloc, size, *t))
    return rows


def print_core(rows: list[tuple], load: float, rep) -> None:
    print("\n## 1. Saliency core per frame (S_m + S_d + fusion), one CPU\n")
    print(
        f"(1-min load average of the machine when it started: {load:.2f} on "
        f"{os.cpu_count()} CPUs)\n"
    )
    from bench.report import Column

    table = rep.table(
        "saliency core per frame, one CPU",
        [
            "implementation",
            "allocator",
            "frame",
            Column("median", "ms", ".2f"),
            Column("p90", "ms", ".2f"),
            Column("CPU median", "ms", ".2f"),
            Column("reference / this", "x", ".1f"),
        ],
    )
    ref = {r[2]: r[3] for r in rows if r[0].startswith("reference")}
    for name, alloc, size, med, p90, cpu in rows:
        ratio = ref[size] / med if size in ref else float("nan")
        table.row(name, alloc, f"{size[0]}x{size[1]}", med, p90, cpu, ratio)
    fast0 = [
        r
        for r in rows
        if r[0].endswith("start_level 0") and r[1] != "glibc default" and r[2] == (640, 480)
    ]
    if fast0:
        _, _, _, med, _, cpu = fast0[0]
        print(
            f"\nTarget <= 10 ms median at 640x480 (start_level 0, node allocator): wall "
            f"{med:.2f} ms ({'meets' if med <= 10.0 else 'MISSES'}), CPU {cpu:.2f} ms "
            f"({'meets' if cpu <= 10.0 else 'MISSES'})"
        )


# ---------------------------------------------------------------------- section 2


def bench_downscale() -> None:
    print("\n## 2. Effect of start_level on S_m (vs start_level 0, 640x480)\n")
    models = {lev: IttiModel(IttiParams(start_level=lev)) for lev in (0, 1, 2)}
    scenes = [clutter(640, 480, seed)[0] for seed in range(2, 10)]
    displays = [
        singleton(640, 480, at, kind)
        for kind in ("colour", "intensity", "orientation")
        for at in ((0, 0), (2, 1), (3, 2))
    ]
    base = [models[0](img) for img in scenes]
    print(
        "| start_level | corr (mean, min) | mean abs diff | max abs diff "
        "| peak shift px (median, max) | pop-out hits |"
    )
    print("|---|---|---:|---:|---|---:|")
    for lev in (0, 1, 2):
        corr, mad, mxd, shift = [], [], [], []
        for img, ref in zip(scenes, base, strict=True):
            s = models[lev](img)
            corr.append(np.corrcoef(s.ravel(), ref.ravel())[0, 1])
            mad.append(float(np.abs(s - ref).mean()))
            mxd.append(float(np.abs(s - ref).max()))
            a = np.array(np.unravel_index(np.argmax(s), s.shape))
            b = np.array(np.unravel_index(np.argmax(ref), ref.shape))
            shift.append(float(np.hypot(*(a - b))))
        hits = 0
        for img, (x0, y0, x1, y1) in displays:
            s = models[lev](img)
            v, u = np.unravel_index(np.argmax(s), s.shape)
            hits += int(x0 <= u <= x1 and y0 <= v <= y1)
        print(
            f"| {lev} | {np.mean(corr):.4f}, {np.min(corr):.4f} | {np.mean(mad):.4f} "
            f"| {np.max(mxd):.3f} | {np.median(shift):.0f}, {np.max(shift):.0f} "
            f"| {hits}/{len(displays)} |"
        )


# ---------------------------------------------------------------------- section 3


def bench_node(seconds: float) -> None:
    print("\n## 3. python -m services.saliency through Zenoh (640x480, node on one CPU)\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config(endpoint))
    session = zenoh.open(client_config(endpoint))
    node_cpu = min(os.sched_getaffinity(0))
    proc = subprocess.Popen(
        [
            "taskset",
            "-c",
            str(node_cpu),
            sys.executable,
            "-m",
            "services.saliency",
            "--connect",
            endpoint,
            "--log-level",
            "WARNING",
        ],
        cwd=ROOT,
        start_new_session=True,
    )
    rgb, depth = clutter(640, 480, seed=11)
    arrivals: list[tuple[int, float]] = []
    lock = threading.Lock()
    sent: dict[int, float] = {}

    def on_map(sample):
        msg = SaliencyMap.decode(sample.payload.to_bytes())
        with lock:
            arrivals.append((msg.seq, time.perf_counter()))

    sub = session.declare_subscriber(K.saliency, on_map)
    pub = session.declare_publisher(K.camera_rgbd, congestion_control=zenoh.CongestionControl.BLOCK)
    seq = [0]

    def frame_bytes() -> bytes:
        seq[0] += 1
        return RgbdFrame(
            stamp=time.time(),
            seq=seq[0],
            width=640,
            height=480,
            K=(600.0, 600.0, 319.5, 239.5),
            rgb=rgb,
            depth=depth,
        ).encode()

    def offer(rate_hz: float, duration_s: float) -> tuple[float, list[float]]:
        with lock:
            arrivals.clear()
        first = seq[0] + 1
        period = 1.0 / rate_hz
        t_next = time.perf_counter()
        t_end = t_next + duration_s
        while time.perf_counter() < t_end:
            payload = frame_bytes()
            sent[seq[0]] = time.perf_counter()
            pub.put(payload)
            t_next += period
            delay = t_next - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.3)
        with lock:
            got = [(s, t) for s, t in arrivals if s >= first]
        lat = [(t - sent[s]) * 1e3 for s, t in got if s in sent]
        return len(got) / duration_s, lat

    try:
        wait_for(
            lambda: list(session.liveliness().get(K.alive("saliency"), timeout=1.0)),
            timeout_s=20.0,
            what="saliency node liveliness",
        )
        offer(10.0, 1.0)  # warm-up
        print("| offered | delivered maps/s | latency median ms | latency p95 ms |")
        print("|---:|---:|---:|---:|")
        for rate in (30.0, 100.0):
            fps, lat = offer(rate, seconds)
            med = np.median(lat) if lat else float("nan")
            p95 = np.percentile(lat, 95) if lat else float("nan")
            print(f"| {rate:.0f} Hz | {fps:.1f} | {med:.1f} | {p95:.1f} |")
    finally:
        stop_service(proc)
        sub.undeclare()
        pub.undeclare()
        session.close()
        router.close()


# ---------------------------------------------------------------------- section 4


def _echo_main(endpoint: str) -> None:
    """The transport-only stand-in for the node: every frame is answered with a
    ready-made 640x480 SaliencyMap payload in the node's wire form (8-bit; no decode,
    no model)."""
    reply = SaliencyMap(
        stamp=0.0, seq=0, source="echo", saliency=to_8bit(np.zeros((480, 640), np.float32))
    ).encode()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with zenoh.open(client_config(endpoint)) as session:
        pub = session.declare_publisher(
            K.saliency, congestion_control=zenoh.CongestionControl.BLOCK
        )
        sub = session.declare_subscriber(K.camera_rgbd, lambda sample: pub.put(reply))
        token = session.liveliness().declare_token(K.alive("saliency"))
        stop.wait()
        token.undeclare()
        sub.undeclare()


def _pysaliencymap(path: str | None):
    """pySaliencyMap's SMGetSM as the paper ran it, or None when it cannot be imported."""
    if path:
        sys.path.insert(0, path)
    try:
        import pySaliencyMap  # noqa: PLC0415  (optional, benchmark only)
    except ImportError:
        return None
    # It calls cv2.waitKey(10) on every frame (a GUI wait, no computation); headless
    # OpenCV raises there, so the benchmark makes it a no-op.
    cv2.waitKey = lambda *_a, **_k: -1
    return pySaliencyMap


def _stage_rows(reps: int) -> list[tuple[str, float]]:
    """In-process cost of each step between the wire and the core, 640x480."""
    rgb, depth = clutter(640, 480, seed=11)
    frame = RgbdFrame(
        stamp=1.0,
        seq=1,
        width=640,
        height=480,
        K=(600.0, 600.0, 319.5, 239.5),
        rgb=rgb,
        depth=depth,
    )
    payload = frame.encode()
    zb = zenoh.ZBytes(payload)
    pipe = SaliencyPipeline()
    s = pipe(rgb, depth)
    smap = SaliencyMap(stamp=1.0, seq=1, source="itti", saliency=s)
    qmap = SaliencyMap(stamp=1.0, seq=1, source="itti", saliency=to_8bit(s))
    out, qout = smap.encode(), qmap.encode()
    steps = [
        ("frame payload.to_bytes() (2.1 MB)", zb.to_bytes),
        ("RgbdFrame.decode", lambda: RgbdFrame.decode(payload)),
        ("node: depth NaN/inf check (cv2.sumElems)", lambda: math.isfinite(cv2.sumElems(depth)[0])),
        ("core: SaliencyPipeline (S_m + S_d + fusion)", lambda: pipe(rgb, depth)),
        ("node: map to 8 bits (cv2.convertScaleAbs)", lambda: cv2.convertScaleAbs(s, alpha=255.0)),
        ("SaliencyMap.encode, 8-bit (0.3 MB, what the node sends)", qmap.encode),
        ("SaliencyMap.decode, 8-bit -> float32 (receiver)", lambda: SaliencyMap.decode(qout)),
        ("(before: SaliencyMap.encode, float32, 1.2 MB)", smap.encode),
        ("(before: SaliencyMap.decode, float32, receiver)", lambda: SaliencyMap.decode(out)),
    ]
    return [(name, median_ms(fn, reps)[0]) for name, fn in steps]


def _round_trip(endpoint: str, session, frames: int, argv: list[str]) -> list[float]:
    """Median-able latencies (ms) of put -> decoded SaliencyMap, one frame in flight."""
    node_cpu = min(os.sched_getaffinity(0))
    proc = subprocess.Popen(
        ["taskset", "-c", str(node_cpu), sys.executable, *argv, "--connect", endpoint],
        cwd=ROOT,
        start_new_session=True,
    )
    rgb, depth = clutter(640, 480, seed=11)
    got: dict[int, float] = {}
    cond = threading.Condition()

    def on_map(sample):
        msg = SaliencyMap.decode(sample.payload.to_bytes())
        t = time.perf_counter()
        with cond:
            got[msg.seq if msg.source != "echo" else len(got) + 1] = t
            cond.notify()

    sub = session.declare_subscriber(K.saliency, on_map)
    pub = session.declare_publisher(K.camera_rgbd, congestion_control=zenoh.CongestionControl.BLOCK)
    lat = []
    try:
        wait_for(
            lambda: list(session.liveliness().get(K.alive("saliency"), timeout=1.0)),
            timeout_s=20.0,
            what="saliency liveliness",
        )
        for seq in range(1, frames + 6):
            payload = RgbdFrame(
                stamp=time.time(),
                seq=seq,
                width=640,
                height=480,
                K=(600.0, 600.0, 319.5, 239.5),
                rgb=rgb,
                depth=depth,
            ).encode()
            t0 = time.perf_counter()
            pub.put(payload)
            with cond:
                cond.wait_for(lambda s=seq: s in got, timeout=5.0)
            if seq in got and seq > 5:  # the first 5 warm up
                lat.append((got[seq] - t0) * 1e3)
            time.sleep(0.01)
        for reply in session.get(K.config("saliency") + "?format=json", timeout=2.0):
            if reply.ok:
                status = json.loads(reply.ok.payload.to_string())
                stages = {
                    k: status[k].get("median_ms") for k in ("compute", "publish") if k in status
                }
                if stages:
                    print(f"(node's own medians, ms: {stages})")
    finally:
        stop_service(proc)
        sub.undeclare()
        pub.undeclare()
    return lat


def bench_wire(frames: int, reps: int, psm_path: str | None) -> None:
    print("\n## 4. Frame put -> map received through Zenoh, 640x480, one frame in flight\n")
    keep_freed_memory()  # as the node does (also when run with --only-wire)
    rows = _stage_rows(reps)
    print("| step (in one process, one CPU) | median ms |")
    print("|---|---:|")
    for name, ms in rows:
        print(f"| {name} | {ms:.2f} |")
    rgb, depth = clutter(640, 480, seed=11)
    pipe = SaliencyPipeline()
    core_med, core_p90, core_cpu = median_ms(lambda: pipe(rgb, depth), reps)

    gap_med, gap_p90 = median_after_idle_ms(lambda: pipe(rgb, depth), reps)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config(endpoint))
    results = {}
    try:
        # "client": this session reaches the node through the router (two TCP hops each
        # way); "peer": this session is a peer too and the node connects to it directly,
        # as two peers of an `ame up` deployment do (same-host payloads then travel
        # through Zenoh's shared memory).
        for mode in ("client", "peer"):
            session = zenoh.open(client_config(endpoint, mode=mode))
            try:
                results[mode] = (
                    _round_trip(
                        endpoint,
                        session,
                        frames,
                        [str(Path(__file__).resolve()), "--echo", "--endpoint-unused"],
                    ),
                    _round_trip(
                        endpoint,
                        session,
                        frames,
                        ["-m", "services.saliency", "--log-level", "WARNING"],
                    ),
                )
            finally:
                session.close()
    finally:
        router.close()
    psm = _pysaliencymap(psm_path)
    psm_rows = []
    if psm is not None:
        bgr = np.ascontiguousarray(rgb[..., ::-1])
        stream = psm.pySaliencyMap(640, 480)
        psm_rows.append(
            (
                "pySaliencyMap, one instance on a stream (its motion channel on)",
                median_ms(lambda: stream.SMGetSM(bgr), max(3, reps // 5)),
            )
        )
        psm_rows.append(
            (
                "pySaliencyMap, fresh instance per frame (no motion)",
                median_ms(lambda: psm.pySaliencyMap(640, 480).SMGetSM(bgr), max(3, reps // 5)),
            )
        )
    ref = psm_rows[0][1][0] if psm_rows else float("nan")
    print("\n| what | median ms | p90 ms | pySaliencyMap (stream) / this |")
    print("|---|---:|---:|---:|")
    print(
        f"| core alone, back to back (this process, one CPU) | {core_med:.2f} | "
        f"{core_p90:.2f} | {ref / core_med:.1f}x |"
    )
    print(
        f"| core alone, after 10 ms idle like the round trip | {gap_med:.2f} | "
        f"{gap_p90:.2f} | {ref / gap_med:.1f}x |"
    )
    for mode, (echo, node) in results.items():
        for name, lat in (
            (f"transport only ({mode}): echo process, same payloads", echo),
            (f"through Zenoh ({mode}): python -m services.saliency", node),
        ):
            if lat:
                med, p90 = float(np.median(lat)), float(np.percentile(lat, 90))
                print(f"| {name} (n={len(lat)}) | {med:.2f} | {p90:.2f} | {ref / med:.1f}x |")
            else:
                print(f"| {name} | no maps received | | |")
    for name, (med, p90, _) in psm_rows:
        print(f"| {name} | {med:.2f} | {p90:.2f} | {ref / med:.1f}x |")
    if not psm_rows:
        print("| pySaliencyMap | not importable (--pysaliencymap DIR) | | |")
    for mode, (_, node) in results.items():
        if not node:
            continue
        med = float(np.median(node))
        over = med - core_med
        print(
            f"\n{mode}: through Zenoh {med:.2f} ms (target <= 9.5: "
            f"{'meets' if med <= 9.5 else 'MISSES'}); node overhead over the core "
            f"{over:.2f} ms back to back, {med - gap_med:.2f} ms over the core after "
            f"the same idle time (target <= 2: {'meets' if over <= 2 else 'MISSES'})"
            + (f"; {ref / med:.1f}x pySaliencyMap (target >= 9x)" if psm_rows else "")
        )


# ---------------------------------------------------------------------- section 5

STUDY_POSITIONS = [(3, 3), (1, 2), (5, 4), (2, 6), (6, 1)]


def _study(fn) -> dict[tuple, list[float]]:
    from tests.test_saliency_arrays import SIZES, displays, margin, search_array  # noqa: PLC0415

    out: dict[tuple, list[float]] = {}
    for size in SIZES:
        for name, spec in displays().items():
            spec = dict(spec)
            shapes = [spec.pop("shape")] if "shape" in spec else ["disc", "square", "bar"]
            for shape in shapes:
                for seed, at in enumerate(STUDY_POSITIONS):
                    img, box = search_array(*size, at, shape, seed=seed, **spec)
                    try:
                        m = margin(fn(img), box)
                    except Exception:  # pySaliencyMap fails on small frames
                        m = float("nan")
                    out.setdefault((size, name), []).append(m)
    return out


def bench_arrays(psm_path: str | None) -> None:
    print("\n## 5. Search arrays: interior singleton found (margin > 1) / displays\n")
    runs = {"this model": _study(IttiModel())}
    psm = _pysaliencymap(psm_path)
    if psm is not None:
        runs["pySaliencyMap"] = _study(
            lambda img: psm.pySaliencyMap(img.shape[1], img.shape[0]).SMGetSM(
                np.ascontiguousarray(img[..., ::-1])
            )
        )
    keys = list(runs["this model"])
    head = " | ".join(f"{r}: found, min / median margin" for r in runs)
    print(f"| frame | display | {head} |")
    print("|---|---|" + "---|" * len(runs))
    for key in keys:
        cells = []
        for run in runs.values():
            m = np.array(run[key])
            ok = np.isfinite(m)
            if not ok.any():
                cells.append(f"0/{len(m)} (all crashed)")
                continue
            crashed = f", {np.sum(~ok)} crashed" if (~ok).any() else ""
            cells.append(
                f"{int(np.sum(m[ok] > 1))}/{len(m)}{crashed}, "
                f"{np.min(m[ok]):.2f} / {np.median(m[ok]):.2f}"
            )
        print(f"| {key[0][0]}x{key[0][1]} | {key[1]} | " + " | ".join(cells) + " |")
    for name, run in runs.items():
        allm = np.concatenate([np.array(v) for v in run.values()])
        print(
            f"\n{name}: {int(np.sum(allm > 1))}/{len(allm)} found "
            f"({int(np.sum(~np.isfinite(allm)))} failed to run)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--skip-node", action="store_true", help="skip the Zenoh node section")
    ap.add_argument("--only-wire", action="store_true", help="run section 4 only")
    ap.add_argument("--only-arrays", action="store_true", help="run section 5 only")
    ap.add_argument(
        "--pysaliencymap",
        metavar="DIR",
        help="directory holding pySaliencyMap.py (benchmark comparison only)",
    )
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint-unused", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        _echo_main(args.connect)
        return
    reps, ref_reps, seconds = (30, 3, 3.0) if args.quick else (100, 10, 8.0)
    cpu = pin_to_one_cpu()
    print(
        f"# bench_saliency: core pinned to CPU {cpu}, cv2 threads {cv2.getNumThreads()}, "
        f"OpenCV {cv2.__version__}, numpy {np.__version__}"
    )
    load = os.getloadavg()[0]
    if args.only_wire:
        print(f"(1-min load average at the start: {load:.2f} on {os.cpu_count()} CPUs)")
        bench_wire(60 if args.quick else 200, reps, args.pysaliencymap)
        return
    if args.only_arrays:
        bench_arrays(args.pysaliencymap)
        return
    from bench.report import Report

    rep = Report("bench_saliency", args)
    rows = bench_core(reps, ref_reps)
    print_core(rows, load, rep)
    bench_downscale()
    if not args.skip_node:
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
        bench_node(seconds)
        pin_to_one_cpu()
        bench_wire(60 if args.quick else 200, reps, args.pysaliencymap)
    bench_arrays(args.pysaliencymap)
    rep.save()


if __name__ == "__main__":
    main()
