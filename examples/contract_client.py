#!/usr/bin/env python3
"""An AME client written from docs/contract.md alone: it needs only ``zenoh`` and
``msgpack`` (no numpy, nothing from this repository).

    python examples/contract_client.py --connect tcp/127.0.0.1:7447          # print traffic
    python examples/contract_client.py --send-cmd-vel 0.2 0.0                  # drive

It shows how another language would speak AME: decode the msgpack map, check
``v`` and ``type``, turn array maps into typed buffers, publish a map back.
"""

import argparse
import json
import struct
import sys
import time

import msgpack
import zenoh

VERSION = 1
# dtype string -> (struct/array format letter, item size)
DTYPES = {"|u1": ("B", 1), "|i1": ("b", 1), "<i4": ("i", 4), "<f4": ("f", 4), "<f8": ("d", 8)}


def decode_array(a):
    """An array map -> (dtype, shape, flat tuple of values)."""
    fmt, size = DTYPES[a["dtype"]]
    count = 1
    for s in a["shape"]:
        count *= s
    if len(a["data"]) != count * size:
        raise ValueError(f"array data length {len(a['data'])} does not match shape {a['shape']}")
    return a["dtype"], list(a["shape"]), struct.unpack(f"<{count}{fmt}", a["data"])


def decode(payload: bytes, expected_type: str | None = None) -> dict:
    """A payload -> a plain dict with arrays as (dtype, shape, values)."""
    d = msgpack.unpackb(payload, raw=False)
    if not isinstance(d, dict) or d.get("v") != VERSION:
        raise ValueError("not an AME v1 payload")
    if expected_type and d.get("type", expected_type) != expected_type:
        raise ValueError(f"expected {expected_type}, got {d.get('type')}")
    out = {}
    for k, val in d.items():
        if isinstance(val, dict) and {"dtype", "shape", "data"} <= val.keys():
            out[k] = decode_array(val)
        else:
            out[k] = val
    return out


def velocity_command(seq: int, linear: float, angular: float) -> bytes:
    return msgpack.packb(
        {
            "v": VERSION,
            "type": "VelocityCommand",
            "stamp": time.time(),
            "seq": seq,
            "linear": float(linear),
            "angular": float(angular),
        },
        use_bin_type=True,
    )


def summary(d: dict) -> str:
    parts = []
    for k, val in d.items():
        if k in ("v",):
            continue
        if isinstance(val, tuple) and len(val) == 3 and isinstance(val[1], list):
            parts.append(f"{k}={val[0]}{val[1]}")
        else:
            parts.append(f"{k}={json.dumps(val, default=str)[:40]}")
    return " ".join(parts)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", default="tcp/127.0.0.1:7447")
    p.add_argument("--robot", default="satyrr")
    p.add_argument("--send-cmd-vel", nargs=2, type=float, metavar=("LINEAR", "ANGULAR"))
    p.add_argument("--seconds", type=float, default=5.0)
    args = p.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        if args.send_cmd_vel:
            key = f"ame/{args.robot}/cmd_vel"
            end = time.time() + args.seconds
            seq = 0
            while time.time() < end:
                session.put(
                    key,
                    velocity_command(seq, *args.send_cmd_vel),
                    encoding=zenoh.Encoding("application/msgpack"),
                )
                seq += 1
                time.sleep(0.02)
            return 0

        def on_sample(sample):
            try:
                d = decode(sample.payload.to_bytes())
                print(f"{sample.key_expr}: {summary(d)}")
            except Exception as exc:
                print(f"{sample.key_expr}: undecodable ({exc})", file=sys.stderr)

        session.declare_subscriber(f"ame/{args.robot}/**", on_sample)
        time.sleep(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
