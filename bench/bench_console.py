"""Console HTTP under a crowd: concurrent camera long-polls and state requests, old vs new server.

Runs the console's real node (no Zenoh: frames are fed to it at ``--fps`` from this process)
behind two server configurations in the same run, on a free loopback port each:

* ``old``: what the console shipped with: the standard library's listen backlog (5), a
  thread per connection without a bound, no request timeout;
* ``new``: services/console/web.py's defaults (``BACKLOG``, a pool of at most
  ``MAX_CONNECTIONS`` threads, ``REQUEST_TIMEOUT_S``).

Clients (one asyncio loop in a process of its own, a new connection per request, as a
browser tab without keep-alive does): ``--pollers`` long-polls at once, each ``--rounds``
times ``GET /camera.jpg?after=SEQ`` (answers when the next frame is in), and ``--staters``
clients asking ``GET /api/state`` ``--rounds * 2`` times each. A request is unanswered
when no complete reply came within ``--timeout`` seconds. Latency is from the connect to
the last byte of the reply. The kernel's ``ListenOverflows`` (TcpExt, whole host) during
each run is printed beside it.

    python bench/bench_console.py                       # 200 long-polls, 50 state clients
    python bench/bench_console.py --pollers 100 --rounds 3
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.report import Column, Report  # noqa: E402
from common.schema import RgbdFrame  # noqa: E402
from services.console.config import ConsoleConfig  # noqa: E402
from services.console.node import ConsoleNode  # noqa: E402
from services.console.web import make_server  # noqa: E402

OLD = {"backlog": 5, "max_connections": None, "request_timeout_s": None}
NEW: dict = {}  # web.py's defaults


def listen_overflows() -> int | None:
    """TcpExt ListenOverflows of this host (Linux), None elsewhere."""
    try:
        lines = Path("/proc/net/netstat").read_text().splitlines()
    except OSError:
        return None
    for names, values in zip(lines[::2], lines[1::2], strict=False):
        if names.startswith("TcpExt:"):
            table = dict(zip(names.split()[1:], values.split()[1:], strict=False))
            return int(table.get("ListenOverflows", 0))
    return None


class Feeder:
    """Camera frames into the node at ``fps`` (what the Zenoh subscriber would do)."""

    def __init__(self, node: ConsoleNode, fps: float, w: int = 640, h: int = 480):
        self.node, self.period = node, 1.0 / fps
        self.stop = threading.Event()
        rng = np.random.default_rng(1)  # gradients and a little noise: ~27 kB as JPEG
        y, x = np.mgrid[0:h, 0:w]
        rgb = np.stack([x * 255 // w, y * 255 // h, np.full_like(x, 128)], axis=-1)
        self.rgb = np.clip(rgb + rng.integers(0, 16, rgb.shape), 0, 255).astype(np.uint8)
        self.depth = np.full((h, w), 2.0, np.float32)
        self.seq = 0
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while not self.stop.wait(self.period):
            self.seq += 1
            h, w = self.depth.shape
            f = RgbdFrame(
                stamp=self.seq * self.period,
                seq=self.seq,
                width=w,
                height=h,
                K=(400.0, 400.0, w / 2, h / 2),
                rgb=self.rgb,
                depth=self.depth,
            )
            self.node.on_camera(f, None)


async def fetch(port: int, path: str, timeout_s: float) -> tuple[float | None, int, dict]:
    """(seconds to the whole reply or None if unanswered, status, headers)."""
    t0 = time.perf_counter()

    async def go():
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            head = f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
            writer.write(head.encode())
            await writer.drain()
            raw = await reader.read()  # to EOF: the server closes after the reply
        finally:
            writer.close()
        return raw

    try:
        raw = await asyncio.wait_for(go(), timeout_s)
    except (asyncio.TimeoutError, OSError):
        return None, 0, {}
    head, _, _ = raw.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    if not lines or not lines[0].startswith("HTTP/"):
        return None, 0, {}
    headers = dict(ln.split(": ", 1) for ln in lines[1:] if ": " in ln)
    return time.perf_counter() - t0, int(lines[0].split()[1]), headers


async def crowd(port: int, args) -> dict:
    polls: list[float | None] = []
    states: list[float | None] = []

    async def poller(k: int):
        after = 0
        await asyncio.sleep(0.001 * (k % 10))
        for _ in range(args.rounds):
            dt, status, headers = await fetch(port, f"/camera.jpg?after={after}", args.timeout)
            polls.append(dt if status in (200, 204) else None)
            after = int(headers.get("X-Frame-Seq", after))

    async def stater():
        for _ in range(args.rounds * 2):
            dt, status, _ = await fetch(port, "/api/state", args.timeout)
            states.append(dt if status == 200 else None)
            await asyncio.sleep(0.1)

    t0 = time.perf_counter()
    await asyncio.gather(
        *(poller(k) for k in range(args.pollers)), *(stater() for _ in range(args.staters))
    )
    return {"polls": polls, "states": states, "wall_s": time.perf_counter() - t0}


def crowd_in_a_process(port: int, args) -> dict:
    """The clients in a process of their own (as browsers are), so that they do not share
    the server's interpreter lock; their results come back as JSON on stdout."""
    cmd = [sys.executable, __file__, "--client", str(port)]
    for name in ("pollers", "staters", "rounds", "timeout"):
        cmd += [f"--{name}", str(getattr(args, name))]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(config: dict, args) -> dict:
    node = ConsoleNode(ConsoleConfig(port=0))
    server = make_server(node, "127.0.0.1", 0, None, **config)
    stop = threading.Event()
    serving = threading.Thread(target=server.serve_until, args=(stop,), daemon=True)
    serving.start()
    feeder = Feeder(node, args.fps)
    time.sleep(0.3)  # a first frame in
    before = listen_overflows()
    try:
        out = crowd_in_a_process(server.server_address[1], args)
    finally:
        after = listen_overflows()
        feeder.stop.set()
        node.stop_event.set()  # waiting long-polls return
        stop.set()
        serving.join(2.0)
        server.server_close()
    out["overflows"] = None if before is None or after is None else after - before
    return out


def summary(samples: list[float | None]) -> tuple:
    done = np.array([s for s in samples if s is not None]) * 1000.0
    if not done.size:
        return (len(samples), None, None, None, len(samples))
    p50, p99 = np.percentile(done, [50, 99])
    return (len(samples), float(p50), float(p99), float(done.max()), len(samples) - done.size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pollers", type=int, default=200, help="concurrent camera long-polls")
    ap.add_argument("--staters", type=int, default=50, help="concurrent /api/state clients")
    ap.add_argument("--rounds", type=int, default=5, help="long-polls per poller")
    ap.add_argument("--fps", type=float, default=30.0, help="camera frames per second")
    ap.add_argument("--timeout", type=float, default=20.0, help="unanswered after this (s)")
    ap.add_argument("--client", type=int, help=argparse.SUPPRESS)  # the crowd, on this port
    args = ap.parse_args(argv)
    if args.client:
        print(json.dumps(asyncio.run(crowd(args.client, args))))
        return 0
    rep = Report("bench_console", args)
    results = {}
    for name, config in (("old", OLD), ("new", NEW)):
        print(f"running {name} ...", flush=True)
        results[name] = run(config, args)
    t = rep.table(
        f"{args.pollers} concurrent long-polls x {args.rounds} + {args.staters} state clients "
        f"x {args.rounds * 2}, camera at {args.fps:g} fps",
        [
            "server",
            "requests",
            Column("n", "", "d"),
            Column("p50", "ms", ".1f"),
            Column("p99", "ms", ".1f"),
            Column("max", "ms", ".1f"),
            Column("unanswered", "", "d"),
            Column("listen overflows", "", "d"),
            Column("wall", "s", ".1f"),
        ],
    )
    for name, r in results.items():
        for kind in ("polls", "states"):
            label = "camera long-poll" if kind == "polls" else "/api/state"
            t.row(name, label, *summary(r[kind]), r["overflows"], r["wall_s"])
    old_p99 = summary(results["old"]["polls"])[2]
    new_p99 = summary(results["new"]["polls"])[2]
    if old_p99 and new_p99:
        rep.note(f"long-poll p99: old {old_p99:.0f} ms, new {new_p99:.0f} ms")
    rep.save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
