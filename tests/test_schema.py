"""Round trips of every message type, and malformed payloads raising SchemaError only."""

from __future__ import annotations

import dataclasses
import random

import msgpack
import numpy as np
import pytest

from common import schema as S


def samples() -> list[S.Message]:
    rng = np.random.default_rng(0)
    h, w = 6, 8
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 0.9)
    return [
        S.RgbdFrame(
            1.5,
            7,
            w,
            h,
            (500.0, 500.0, 3.5, 2.5),
            rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
            rng.random((h, w), dtype=np.float32),
            T,
        ),
        S.RgbdFrame(
            1.5,
            8,
            w,
            h,
            (500.0, 500.0, 3.5, 2.5),
            np.zeros((h, w, 3), np.uint8),
            np.zeros((h, w), np.float32),
        ),
        S.Odometry(2.0, 1, (1.0, 2.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.3)),
        S.SaliencyMap(1.5, 7, "itti", rng.random((h, w), dtype=np.float32)),
        S.VisibleCells(
            1.5,
            7,
            0.02,
            np.array([[1, 2], [-3, 4]], np.int32),
            np.array([0.1, 0.9], np.float32),
            (0.5, 0.25),
        ),
        S.VisibleCells(1.5, 9, 0.02, np.zeros((0, 2), np.int32), np.zeros(0, np.float32)),
        S.OccupancyGrid(3.0, 2, 0.02, (-1.0, -2.0), np.array([[-1, 0], [100, 50]], np.int8)),
        S.AttentivenessMap(3.0, 2, 0.02, (-1.0, -2.0), np.array([[0.0, 1.0]], np.float32)),
        S.HapticForce(4.0, 3, "amgpf", (1.0, -2.0), "ok", True, 12, (2.0, -3.0)),
        S.HapticForce(4.0, 4, "lh", (0.0, 0.0)),
        S.HapticModeCommand(4.0, 0, "gpf"),
        S.GazePoint(4.5, 6, 0.25, 0.75, 0.95),
        S.DeviceState(5.0, 1, "sim-falcon", (0.01, 0.0, 0.0), 3, (0.0, 1.0, 0.0)),
        S.VelocityCommand(5.0, 2, 0.3, -0.5),
        S.SimEvent(6.0, 1, "collision", {"obstacle": "desk_1", "speed_mps": 0.4}),
        S.SimCommand(6.0, 2, "load", "e2", 4),
    ]


def assert_same(a: S.Message, b: S.Message):
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y)
        elif isinstance(x, tuple):
            assert tuple(map(float, x)) == tuple(map(float, y))
        else:
            assert x == y, f.name


@pytest.mark.parametrize("msg", samples(), ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    back = type(msg).decode(msg.encode())
    assert_same(msg, back)
    assert_same(msg, S.decode_any(msg.encode()))


def test_every_type_has_a_sample():
    assert {type(m).__name__ for m in samples()} == set(S.MESSAGE_TYPES)


def test_decoded_arrays_are_writable_copies():
    msg = samples()[0]
    back = S.RgbdFrame.decode(msg.encode())
    back.depth[0, 0] = 42.0
    assert msg.depth[0, 0] != 42.0


def test_arrays_are_little_endian_maps():
    wire = msgpack.unpackb(samples()[3].encode(), raw=False)
    assert wire["v"] == S.SCHEMA_VERSION and wire["type"] == "SaliencyMap"
    assert wire["saliency"]["dtype"] == "<f4" and wire["saliency"]["shape"] == [6, 8]
    assert isinstance(wire["saliency"]["data"], bytes)
    big = S.array_to_wire(np.arange(3, dtype=">f4"))
    assert big["dtype"] == "<f4"
    np.testing.assert_array_equal(S.array_from_wire(big, "x"), [0, 1, 2])


def mutate(d: dict, path: list, value):
    d = msgpack.unpackb(msgpack.packb(d, use_bin_type=True), raw=False)
    node = d
    for p in path[:-1]:
        node = node[p]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return msgpack.packb(d, use_bin_type=True)


def base(msg):
    return msgpack.unpackb(msg.encode(), raw=False)


FRAME = samples()[0]
BAD_CASES = [
    ("wrong version", S.RgbdFrame, ["v"], 2),
    ("missing version", S.RgbdFrame, ["v"], KeyError),
    ("wrong type tag", S.RgbdFrame, ["type"], "Odometry"),
    ("missing field", S.RgbdFrame, ["depth"], KeyError),
    ("missing K", S.RgbdFrame, ["K"], KeyError),
    ("K wrong length", S.RgbdFrame, ["K"], [1.0, 2.0]),
    ("K nan", S.RgbdFrame, ["K"], [float("nan"), 1.0, 1.0, 1.0]),
    ("K zero focal", S.RgbdFrame, ["K"], [0.0, 1.0, 1.0, 1.0]),
    ("width string", S.RgbdFrame, ["width"], "8"),
    ("width disagrees", S.RgbdFrame, ["width"], 9),
    ("depth dtype", S.RgbdFrame, ["depth", "dtype"], "<f8"),
    ("depth shape/data", S.RgbdFrame, ["depth", "shape"], [6, 9]),
    ("depth 3d", S.RgbdFrame, ["depth", "shape"], [6, 8, 1]),
    ("depth data type", S.RgbdFrame, ["depth", "data"], "abc"),
    ("odd dtype", S.RgbdFrame, ["rgb", "dtype"], "<c16"),
    ("negative shape", S.RgbdFrame, ["rgb", "shape"], [-6, 8, 3]),
    ("huge array", S.RgbdFrame, ["depth", "shape"], [100000, 100000]),
    ("pose nan", S.RgbdFrame, ["T_world_camera", "data"], np.full((4, 4), np.nan).tobytes()),
    ("seq negative", S.RgbdFrame, ["seq"], -1),
    ("seq bool", S.RgbdFrame, ["seq"], True),
    ("stamp inf", S.RgbdFrame, ["stamp"], float("inf")),
]


@pytest.mark.parametrize("name,cls,path,value", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_malformed_frame(name, cls, path, value):
    with pytest.raises(S.SchemaError):
        cls.decode(mutate(base(FRAME), path, value))


def test_malformed_other_types():
    odo, vis, hf, sal = samples()[2], samples()[4], samples()[8], samples()[3]
    cases = [
        (S.Odometry, mutate(base(odo), ["orientation"], [2.0, 0.0, 0.0, 0.0])),
        (S.Odometry, mutate(base(odo), ["position"], [0.0, float("nan"), 0.0])),
        (S.VisibleCells, mutate(base(vis), ["saliency"], S.array_to_wire(np.zeros(3, np.float32)))),
        (
            S.VisibleCells,
            mutate(base(vis), ["saliency"], S.array_to_wire(np.array([-0.1, 0.5], np.float32))),
        ),
        (S.VisibleCells, mutate(base(vis), ["resolution_m"], 0.0)),
        (S.VisibleCells, mutate(base(vis), ["cells"], S.array_to_wire(np.zeros((2, 3), np.int32)))),
        (S.HapticForce, mutate(base(hf), ["mode"], "turbo")),
        (
            S.SaliencyMap,
            mutate(base(sal), ["saliency"], S.array_to_wire(np.full((2, 2), np.inf, np.float32))),
        ),
        (
            S.SaliencyMap,
            mutate(base(sal), ["saliency"], S.array_to_wire(np.full((2, 2), 1.5, np.float32))),
        ),
        (S.SimEvent, mutate(base(samples()[13]), ["data"], [1, 2])),
        (S.VelocityCommand, mutate(base(samples()[12]), ["linear"], 1e9)),
    ]
    for cls, payload in cases:
        with pytest.raises(S.SchemaError):
            cls.decode(payload)


def test_garbage_raises_only_schema_error():
    """Random bytes, truncations and random msgpack values: SchemaError and nothing else."""
    rng = random.Random(1)
    encoded = [m.encode() for m in samples()]
    junk_values = [
        None,
        1,
        -1,
        1.5,
        "x",
        b"x",
        [],
        {},
        [1, 2],
        {"a": 1},
        True,
        {"dtype": "<f4", "shape": [2], "data": b"\0" * 8},
    ]
    tried = 0
    for cls in S.MESSAGE_TYPES.values():
        for _ in range(60):
            kind = rng.randrange(4)
            if kind == 0:
                payload = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 64)))
            elif kind == 1:
                src = rng.choice(encoded)
                payload = src[: rng.randrange(0, len(src))]
            elif kind == 2:
                d = base(rng.choice(samples()))
                d["type"] = cls.__name__
                key = rng.choice(list(d))
                d[key] = rng.choice(junk_values)
                payload = msgpack.packb(d, use_bin_type=True)
            else:
                src = bytearray(rng.choice(encoded))
                for _ in range(3):
                    src[rng.randrange(len(src))] = rng.randrange(256)
                payload = bytes(src)
            tried += 1
            try:
                cls.decode(payload)
            except S.SchemaError:
                pass
    assert tried == 60 * len(S.MESSAGE_TYPES)


def test_decode_rejects_non_bytes_and_oversized():
    with pytest.raises(S.SchemaError):
        S.Odometry.decode("not bytes")
    with pytest.raises(S.SchemaError):
        S.Odometry.decode(b"\0" * (S.MAX_PAYLOAD_BYTES + 1))
