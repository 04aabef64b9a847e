"""Malformed payloads for every AME input key (fuzzing, tests and bench).

:func:`payloads` yields ``n`` payloads for one key, cycling through six kinds, each
of which the contract (docs/contract.md) says a receiver must drop:

- ``random``: random bytes (0-512 of them)
- ``truncated``: a valid message's msgpack cut short
- ``envelope``: not a map, another schema version, another type name, a required
  field missing
- ``wrong_type``: a required field of the wrong msgpack type
- ``huge``: arrays whose shape is absurd (a side above 8192, billions of cells) or
  disagrees with their data, or of the wrong dtype
- ``nan``: NaN or +-inf where a finite number is required

Only required fields are mutated, and only into values the contract rejects, so
no payload here is a valid message (a fuzzed ``cmd_vel`` never moves the robot).
"""

from __future__ import annotations

import math
import random
import time

import msgpack
import numpy as np

KINDS = ("random", "truncated", "envelope", "wrong_type", "huge", "nan")


def _arr(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {
        "dtype": a.dtype.str if a.dtype.itemsize > 1 else "|" + a.dtype.str[1:],
        "shape": list(a.shape),
        "data": a.tobytes(),
    }


def _head(type_name: str) -> dict:
    return {"v": 1, "type": type_name, "stamp": time.time(), "seq": 1}


def valid(key: str) -> dict:
    """A small valid message for ``key`` (robot-relative key, e.g. ``"odom"``)."""
    h, w = 6, 8
    if key == "camera/rgbd":
        return {
            **_head("RgbdFrame"),
            "width": w,
            "height": h,
            "K": [8.0, 8.0, 4.0, 3.0],
            "rgb": _arr(np.zeros((h, w, 3), np.uint8)),
            "depth": _arr(np.ones((h, w), np.float32)),
        }
    if key == "odom":
        return {
            **_head("Odometry"),
            "position": [0.0, 0.0, 0.0],
            "orientation": [1.0, 0.0, 0.0, 0.0],
            "linear_velocity": [0.0, 0.0, 0.0],
            "angular_velocity": [0.0, 0.0, 0.0],
        }
    if key == "saliency":
        return {
            **_head("SaliencyMap"),
            "source": "itti",
            "saliency": _arr(np.zeros((h, w), np.float32)),
        }
    if key == "map/visible":
        return {
            **_head("VisibleCells"),
            "resolution_m": 0.02,
            "cells": _arr(np.zeros((2, 2), np.int32)),
            "saliency": _arr(np.zeros(2, np.float32)),
        }
    if key == "map/occupancy":
        return {
            **_head("OccupancyGrid"),
            "resolution_m": 0.02,
            "origin": [0.0, 0.0],
            "data": _arr(np.zeros((4, 4), np.int8)),
        }
    if key == "map/attentiveness":
        return {
            **_head("AttentivenessMap"),
            "resolution_m": 0.02,
            "origin": [0.0, 0.0],
            "data": _arr(np.zeros((4, 4), np.float32)),
        }
    if key == "haptics/mode":
        return {**_head("HapticModeCommand"), "mode": "gpf"}
    if key == "haptics/force":
        return {**_head("HapticForce"), "mode": "gpf", "force": [0.0, 0.0]}
    if key == "device/state":
        return {
            **_head("DeviceState"),
            "backend": "sim-falcon",
            "position": [0.0, 0.0, 0.0],
            "buttons": 0,
            "force": [0.0, 0.0, 0.0],
        }
    if key == "cmd_vel":
        return {**_head("VelocityCommand"), "linear": 0.0, "angular": 0.0}
    if key == "sim/control":
        return {**_head("SimCommand"), "command": "stop"}
    raise KeyError(key)


INPUT_KEYS = (
    "camera/rgbd",
    "odom",
    "saliency",
    "map/visible",
    "map/occupancy",
    "map/attentiveness",
    "haptics/mode",
    "haptics/force",
    "cmd_vel",
    "sim/control",
)

_ENVELOPE = ("v", "type", "stamp", "seq")


def _required(msg: dict) -> list[str]:
    return [k for k in msg if k not in ("v", "type")]


def _wrong_value(rng: random.Random, value):
    """A value of another msgpack type than ``value``'s, one the schema must reject."""
    if isinstance(value, str):
        choices = [12, [1, 2], {"a": 1}, None, b"\x00\x01", 1.5]
    elif isinstance(value, float):
        choices = ["1.0", [1.0], {"x": 1.0}, None, b"\x00"]
    elif isinstance(value, int):
        choices = ["1", 1.5, [1], None, -1 if value >= 0 else "x"]
    elif isinstance(value, list):
        choices = ["[0, 0]", 3.0, {"0": 0}, None, [0.0] * (len(value) + 1), ["a"] * len(value)]
    elif isinstance(value, dict):
        choices = ["array", 7, [1, 2, 3], None, {"dtype": "<f4"}, {**value, "dtype": 5}]
    else:
        choices = ["x", 1]
    return rng.choice(choices)


def _huge(rng: random.Random, msg: dict) -> dict:
    arrays = [k for k, v in msg.items() if isinstance(v, dict) and "shape" in v]
    if not arrays:  # no array field: an absurdly long vector / string instead
        k = rng.choice([k for k in _required(msg) if k not in _ENVELOPE] or ["stamp"])
        msg[k] = [0.0] * 100_000 if rng.random() < 0.5 else "x" * 70_000
        return msg
    k = rng.choice(arrays)
    a = dict(msg[k])
    how = rng.randrange(4)
    if how == 0:  # a side above 8192 with data that does not match
        a["shape"] = [rng.choice([8193, 100_000, 2**31 - 1])] + a["shape"][1:]
    elif how == 1:  # billions of cells
        a["shape"] = [65_536] * len(a["shape"])
    elif how == 2:  # data shorter or longer than the shape says
        a["data"] = a["data"][:-1] if rng.random() < 0.5 else a["data"] + b"\x00" * 7
    else:  # wrong dtype for the field
        a["dtype"] = rng.choice(["<c16", "|b1", "object", "<f2", ">f8", ""])
    msg[k] = a
    return msg


def _nan(rng: random.Random, msg: dict) -> dict:
    bad = rng.choice([math.nan, math.inf, -math.inf])
    fields = []
    for k, v in msg.items():
        if k in ("v", "type", "seq"):
            continue
        if isinstance(v, float):
            fields.append((k, None))
        elif isinstance(v, list) and v and isinstance(v[0], float):
            fields.append((k, rng.randrange(len(v))))
        elif isinstance(v, dict) and v.get("dtype") in ("<f4", "<f8") and k != "depth":
            fields.append((k, "array"))
    k, where = rng.choice(fields)
    if where is None:
        msg[k] = bad
    elif where == "array":
        a = np.frombuffer(msg[k]["data"], dtype=msg[k]["dtype"]).copy()
        a[rng.randrange(a.size)] = bad
        msg[k] = {**msg[k], "data": a.tobytes()}
    else:
        vec = list(msg[k])
        vec[where] = bad
        msg[k] = vec
    return msg


def one(rng: random.Random, key: str, kind: str) -> bytes:
    if kind == "random":
        return rng.randbytes(rng.randrange(0, 513))
    msg = valid(key)
    if kind == "truncated":
        packed = msgpack.packb(msg, use_bin_type=True)
        return packed[: rng.randrange(0, len(packed))]
    if kind == "envelope":
        how = rng.randrange(4)
        if how == 0:
            return msgpack.packb(rng.choice([[1, 2, 3], 42, "odom", None, b"\x81", 1.5]))
        if how == 1:
            msg["v"] = rng.choice([0, 2, 99, -1, "1"])
        elif how == 2:
            msg["type"] = rng.choice(["Odometry" if key != "odom" else "RgbdFrame", "", "x" * 99])
        else:
            del msg[rng.choice(_required(msg))]
    elif kind == "wrong_type":
        k = rng.choice(_required(msg))
        msg[k] = _wrong_value(rng, msg[k])
    elif kind == "huge":
        msg = _huge(rng, msg)
    elif kind == "nan":
        msg = _nan(rng, msg)
    return msgpack.packb(msg, use_bin_type=True)


def payloads(key: str, n: int, seed: int = 0):
    """``(kind, payload)`` pairs: ``n`` malformed payloads for ``key``, kinds in turn."""
    rng = random.Random(f"{seed}:{key}")
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        yield kind, one(rng, key, kind)
