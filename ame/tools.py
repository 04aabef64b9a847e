"""``ame status`` and ``ame get``: look at a running AME system from any host."""

from __future__ import annotations

import argparse
import json
import sys
import time

import msgpack
import numpy as np
import zenoh

from common.args import FINITE, SECONDS, checked_arg
from common.keys import Keys, check_service_name
from common.runtime import add_runtime_args, open_client
from common.schema import AttentivenessMap, OccupancyGrid, SchemaError


def live_services(session: zenoh.Session, keys: Keys, timeout_s: float = 2.0) -> list[str]:
    names = set()
    for reply in session.liveliness().get(keys.alive_all, timeout=timeout_s):
        if reply.ok is not None:
            names.add(keys.service_of(str(reply.ok.key_expr)))
    return sorted(names)


def get_one(session: zenoh.Session, selector: str, timeout_s: float = 3.0) -> bytes:
    """The payload of the first ok reply; raises RuntimeError with the error text."""
    errors = []
    for reply in session.get(selector, timeout=timeout_s):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        if reply.err is not None:
            errors.append(reply.err.payload.to_string())
    if errors:
        raise RuntimeError(f"{selector}: {errors[0]}")
    raise RuntimeError(f"{selector}: no reply within {timeout_s} s (is the service running?)")


def service_status(session, keys, name, timeout_s=2.0) -> dict:
    return msgpack.unpackb(get_one(session, keys.config(name), timeout_s), raw=False)


def _fmt_counters(st: dict) -> str:
    c = st.get("counters", {})
    rx = sum(e.get("received", 0) for e in c.get("inputs", {}).values())
    bad = sum(
        e.get("decode_errors", 0) + e.get("handler_errors", 0) for e in c.get("inputs", {}).values()
    )
    drop = sum(e.get("dropped_stale", 0) for e in c.get("inputs", {}).values())
    tx = sum(c.get("outputs", {}).values())
    ages = [e["age_s"] for e in c.get("inputs", {}).values() if e.get("age_s") is not None]
    age = f"{min(ages):.2f}" if ages else "-"
    return f"{rx:>9} {tx:>9} {drop:>8} {bad:>7} {age:>8} {st.get('uptime_s', 0):>9.1f}"


def launcher_status(session, keys, timeout_s=1.0) -> dict | None:
    """What ``ame up`` says about its services (restarts, what is down); None without one."""
    try:
        return msgpack.unpackb(get_one(session, keys.config("launcher"), timeout_s), raw=False)
    except (RuntimeError, ValueError, msgpack.UnpackException):
        return None


def _fmt_launcher(entry: dict | None) -> str:
    """The restarts column, and for a service that is not running, why."""
    if not entry:
        return f"{'-':>8}"
    text = f"{entry.get('restarts', 0):>8}"
    state = entry.get("state")
    if state == "restarting":
        text += f"  restarting in {entry.get('restart_in_s', 0):.1f} s"
    elif state in ("gave_up", "exited"):
        since = entry.get("down_since")
        when = time.strftime("%H:%M:%S", time.localtime(since)) if since else "?"
        why = (
            f"gave up after {entry.get('streak')} restarts in a row"
            if state == "gave_up"
            else "exited"
        )
        text += f"  DOWN since {when}: {why} (last exit code {entry.get('last_exit')})"
    return text


def cmd_status(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame status", description="List live AME services with their counters."
    )
    add_runtime_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--timeout", type=SECONDS, default=2.0, help="seconds to wait (default 2)")
    args = p.parse_args(argv)
    session, keys = open_client(args)
    try:
        names = live_services(session, keys, args.timeout)
        statuses = {}
        for n in names:
            try:
                statuses[n] = service_status(session, keys, n, args.timeout)
            except RuntimeError as exc:
                statuses[n] = {"error": str(exc)}
        up = launcher_status(session, keys, min(args.timeout, 1.0))
    finally:
        session.close()
    launched = (up or {}).get("services", {})
    if args.json:
        print(json.dumps({**statuses, **({"launcher": up} if up else {})}, indent=2, default=str))
        return 0
    if not names and not launched:
        print(f"no live services for robot {keys.robot!r}")
        return 1
    print(
        f"{'service':<12} {'in':>9} {'out':>9} {'dropped':>8} {'errors':>7} {'age_s':>8} "
        f"{'uptime_s':>9} {'restarts':>8}"
    )
    blank = " " * 55
    for n in sorted(set(names) | set(launched)):
        st = statuses.get(n)
        if st is None:
            line = f"{'not live':>9}{blank[9:]}"
        else:
            line = st["error"] if "error" in st else _fmt_counters(st)
        print(f"{n:<12} {line} {_fmt_launcher(launched.get(n))}")
    down = (up or {}).get("down") or []
    if down:
        print(f"down: {', '.join(down)}")
    return 0


def _map_summary(msg) -> dict:
    d = msg.data
    out = {
        "type": type(msg).__name__,
        "stamp": msg.stamp,
        "seq": msg.seq,
        "resolution_m": msg.resolution_m,
        "origin": list(msg.origin),
        "shape": list(d.shape),
    }
    if d.size:
        if isinstance(msg, OccupancyGrid):
            out.update(
                unknown=int((d < 0).sum()), free=int((d == 0).sum()), occupied=int((d >= 50).sum())
            )
        else:
            out.update(
                min=float(d.min()),
                max=float(d.max()),
                mean=float(d.mean()),
                nonzero=int((d > 0).sum()),
            )
    return out


def cmd_get(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame get", description="Print map state or a service's config and counters."
    )
    add_runtime_args(p)
    p.add_argument("what", choices=("attentiveness", "occupancy", "config"))
    p.add_argument(
        "service",
        nargs="?",
        type=checked_arg(check_service_name, "service name"),
        help="with config: the service name",
    )
    p.add_argument(
        "--window",
        nargs=4,
        type=FINITE,
        metavar=("X0", "Y0", "X1", "Y1"),
        help="a window in world metres",
    )
    p.add_argument(
        "--at",
        nargs=2,
        type=FINITE,
        metavar=("X", "Y"),
        help="attentiveness: the value at one point",
    )
    p.add_argument("--json", action="store_true", help="print the whole reply as JSON")
    p.add_argument("--save", metavar="FILE.npy", help="save the map data as .npy")
    p.add_argument("--timeout", type=SECONDS, default=3.0, help="seconds to wait (default 3)")
    args = p.parse_args(argv)
    if args.what == "config" and not args.service:
        p.error("config needs a SERVICE name")
    session, keys = open_client(args)
    try:
        if args.what == "config":
            print(
                json.dumps(
                    service_status(session, keys, args.service, args.timeout), indent=2, default=str
                )
            )
            return 0
        key = keys.map_attentiveness if args.what == "attentiveness" else keys.map_occupancy
        params = []
        if args.window:
            x0, y0, x1, y1 = args.window
            params.append(f"x0={x0};y0={y0};x1={x1};y1={y1}")
        if args.at:
            params.append(f"x={args.at[0]};y={args.at[1]}")
        if args.json or args.at:
            params.append("format=json")
        selector = key + ("?" + ";".join(params) if params else "")
        payload = get_one(session, selector, args.timeout)
    except RuntimeError as exc:
        print(f"ame get: {exc}", file=sys.stderr)
        return 1
    finally:
        session.close()
    if args.json or args.at:
        print(payload.decode())
        return 0
    cls = AttentivenessMap if args.what == "attentiveness" else OccupancyGrid
    try:
        msg = cls.decode(payload)
    except SchemaError as exc:
        print(f"ame get: the reply is not a valid {cls.__name__}: {exc}", file=sys.stderr)
        return 1
    if args.save:
        np.save(args.save, msg.data)
    print(json.dumps(_map_summary(msg), indent=2))
    return 0
