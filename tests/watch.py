"""A test-side Zenoh observer of the safety-relevant keys (force, cmd_vel, odom, maps).

Records every message with its arrival time (``time.monotonic()``) so a test can ask
"since this instant, did a message satisfying P arrive?" and poll until a deadline.
Also usable as a script inside a network namespace: ``python -m tests.watch ROBOT
ENDPOINT`` prints one JSON line per message (``t`` is ``time.time()``).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque

import msgpack
import zenoh

from common import schema
from tests.kit import wait_for

KEYS = ("haptics/force", "cmd_vel", "odom", "map/attentiveness", "map/occupancy")
TYPES = {
    "haptics/force": schema.HapticForce,
    "cmd_vel": schema.VelocityCommand,
    "odom": schema.Odometry,
    "map/attentiveness": schema.AttentivenessMap,
    "map/occupancy": schema.OccupancyGrid,
}


class Watch:
    def __init__(self, session: zenoh.Session, robot: str, keys=KEYS, keep: int = 50_000):
        self.robot = robot
        self.lock = threading.Lock()
        self.msgs: dict[str, deque] = {k: deque(maxlen=keep) for k in keys}
        self.subs = [session.declare_subscriber(f"ame/{robot}/{k}", self._cb(k)) for k in keys]

    def _cb(self, key):
        cls = TYPES.get(key)

        def on(sample):
            raw = sample.payload.to_bytes()
            try:  # only valid messages count (a fuzzing test sends the others)
                if cls is not None:
                    cls.decode(raw)
                msg = msgpack.unpackb(raw, raw=False)
            except Exception:
                msg = None
            with self.lock:
                self.msgs[key].append((time.monotonic(), msg))

        return on

    def since(self, key: str, t0: float) -> list[dict]:
        with self.lock:
            return [m for t, m in self.msgs[key] if t >= t0 and isinstance(m, dict)]

    def last(self, key: str):
        with self.lock:
            return self.msgs[key][-1][1] if self.msgs[key] else None

    def last_time(self, key: str) -> float | None:
        with self.lock:
            return self.msgs[key][-1][0] if self.msgs[key] else None

    def wait(self, key: str, pred, timeout_s: float, t0: float | None = None, what: str = ""):
        """The arrival time of the first message on ``key`` after ``t0`` with ``pred(msg)``."""
        t0 = time.monotonic() if t0 is None else t0

        def first():
            with self.lock:
                for t, m in self.msgs[key]:
                    if t >= t0 and isinstance(m, dict) and pred(m):
                        return t
            return None

        return wait_for(first, timeout_s, period_s=0.02, what=what or f"{key} condition")


def is_zero_cmd(m: dict) -> bool:
    return m.get("linear") == 0.0 and m.get("angular") == 0.0


def is_moving_cmd(m: dict) -> bool:
    return abs(m.get("linear", 0.0)) > 1e-3 or abs(m.get("angular", 0.0)) > 1e-3


def main(argv=None) -> int:
    """``python -m tests.watch ROBOT (--connect|--listen) ENDPOINT [KEY...]``: JSON lines.

    ``--connect``: a client of the router at ENDPOINT; ``--listen``: a peer the
    services connect to directly. One line per message on KEY (default force and
    cmd_vel) with its arrival time ``t``. Runs until stdin closes.
    """
    argv = list(argv or sys.argv[1:])
    robot, how, endpoint = argv[:3]
    keys = argv[3:] or ["haptics/force", "cmd_vel"]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"' if how == "--listen" else '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5(
        "listen/endpoints" if how == "--listen" else "connect/endpoints", json.dumps([endpoint])
    )
    session = zenoh.open(conf)
    lock = threading.Lock()

    def cb(key):
        def on(sample):
            try:
                msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            except Exception:
                return
            keep = {
                k: msg.get(k)
                for k in (
                    "status",
                    "mode",
                    "force",
                    "linear",
                    "angular",
                    "attentiveness_ok",
                    "stamp",
                )
                if k in msg
            }
            with lock:
                print(json.dumps({"t": time.time(), "key": key, **keep}), flush=True)

        return on

    subs = [session.declare_subscriber(f"ame/{robot}/{k}", cb(k)) for k in keys]
    print(json.dumps({"t": time.time(), "key": "ready"}), flush=True)
    try:
        sys.stdin.read()  # until the test closes our stdin
    finally:
        del subs
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
