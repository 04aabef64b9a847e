"""The AME wire contract: one frozen dataclass per message, msgpack on the wire.

Every payload is a msgpack map with ``v`` (schema version), ``type`` (the class
name), ``stamp`` (float seconds on the source's clock), ``seq`` (int) and the
message's own fields. A numpy array travels as ``{"dtype": "<f4", "shape": [...],
"data": <bytes>}`` with a little-endian dtype string. ``docs/contract.md`` is the
human-readable version of this module.

Decoding validates everything (type tag, version, required fields, dtype and
shape agreement, sizes, finite values) and raises :class:`SchemaError` and only
that, so a node can catch one exception, count it and carry on.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
import numpy as np

from common.params import HAPTIC_MODES
from common.perception import from_8bit

SCHEMA_VERSION = 1
ENCODING = "application/msgpack"

# Sanity limits: larger payloads are rejected before any allocation.
MAX_ARRAY_BYTES = 64 * 1024 * 1024
MAX_IMAGE_SIDE = 8192
MAX_CELLS = 4_000_000
MAX_PAYLOAD_BYTES = 96 * 1024 * 1024
MAX_STRING = 256


class SchemaError(ValueError):
    """A payload that does not follow the contract."""


def now_s() -> float:
    """Wall-clock seconds, the stamp of sources that have no clock of their own."""
    return time.time()


# --------------------------------------------------------------------------- arrays

_ALLOWED_DTYPES = {"|u1", "<i1", "|i1", "<u2", "<i2", "<i4", "<u4", "<i8", "<f4", "<f8"}


def array_to_wire(a: np.ndarray) -> dict:
    """A numpy array as a language-neutral map; the dtype is made little-endian."""
    a = np.asarray(a)
    le = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    a = np.ascontiguousarray(a, dtype=le)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def array_from_wire(
    d: Any,
    name: str,
    dtype: str | None = None,
    ndim: int | None = None,
    max_bytes: int = MAX_ARRAY_BYTES,
) -> np.ndarray:
    """Decode and validate one wire array; the result owns its memory."""
    if not isinstance(d, dict):
        raise SchemaError(f"{name}: expected an array map, got {type(d).__name__}")
    missing = {"dtype", "shape", "data"} - d.keys()
    if missing:
        raise SchemaError(f"{name}: array map lacks {sorted(missing)}")
    dt, shape, data = d["dtype"], d["shape"], d["data"]
    if not isinstance(dt, str) or dt not in _ALLOWED_DTYPES:
        raise SchemaError(f"{name}: unsupported dtype {dt!r}")
    dt_norm = np.dtype(dt).str
    if dtype is not None and dt_norm != np.dtype(dtype).str:
        raise SchemaError(f"{name}: dtype must be {dtype}, got {dt}")
    if not isinstance(shape, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) and 0 <= s for s in shape
    ):
        raise SchemaError(f"{name}: shape must be a list of non-negative ints, got {shape!r}")
    if ndim is not None and len(shape) != ndim:
        raise SchemaError(f"{name}: expected {ndim} dimensions, got shape {shape}")
    if not isinstance(data, (bytes, bytearray)):
        raise SchemaError(f"{name}: data must be bytes, got {type(data).__name__}")
    itemsize = np.dtype(dt).itemsize
    count = math.prod(shape) if shape else 1
    if count * itemsize > max_bytes:
        raise SchemaError(f"{name}: array of {count * itemsize} bytes exceeds {max_bytes}")
    if len(data) != count * itemsize:
        raise SchemaError(
            f"{name}: shape {shape} of {dt} needs {count * itemsize} bytes, got {len(data)}"
        )
    return np.frombuffer(bytes(data), dtype=dt).reshape(shape).copy()


# --------------------------------------------------------------------------- field kinds
# Each field of a message carries a ``kind`` in its metadata that says how it is
# checked on decode and converted on encode.


@dataclass(frozen=True)
class _Kind:
    def to_wire(self, value):
        return value

    def from_wire(self, value, name: str):
        raise NotImplementedError


@dataclass(frozen=True)
class Num(_Kind):
    lo: float = -math.inf
    hi: float = math.inf

    def to_wire(self, value):
        return float(value)

    def from_wire(self, value, name):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SchemaError(f"{name}: expected a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise SchemaError(f"{name}: must be finite, got {value}")
        if not self.lo <= value <= self.hi:
            raise SchemaError(f"{name}: {value} outside [{self.lo}, {self.hi}]")
        return value


@dataclass(frozen=True)
class Int(_Kind):
    lo: int = -(2**63)
    hi: int = 2**63 - 1

    def to_wire(self, value):
        return int(value)

    def from_wire(self, value, name):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SchemaError(f"{name}: expected an int, got {type(value).__name__}")
        if not self.lo <= value <= self.hi:
            raise SchemaError(f"{name}: {value} outside [{self.lo}, {self.hi}]")
        return value


@dataclass(frozen=True)
class Bool(_Kind):
    def from_wire(self, value, name):
        if not isinstance(value, bool):
            raise SchemaError(f"{name}: expected a bool, got {type(value).__name__}")
        return value


@dataclass(frozen=True)
class Str(_Kind):
    choices: tuple[str, ...] | None = None

    def from_wire(self, value, name):
        if not isinstance(value, str):
            raise SchemaError(f"{name}: expected a string, got {type(value).__name__}")
        if len(value) > MAX_STRING:
            raise SchemaError(f"{name}: string longer than {MAX_STRING}")
        if self.choices is not None and value not in self.choices:
            raise SchemaError(f"{name}: {value!r} not one of {list(self.choices)}")
        return value


@dataclass(frozen=True)
class Vec(_Kind):
    """A fixed-length list of finite floats, held as a tuple."""

    n: int

    def to_wire(self, value):
        return [float(x) for x in value]

    def from_wire(self, value, name):
        if not isinstance(value, (list, tuple)) or len(value) != self.n:
            raise SchemaError(f"{name}: expected a list of {self.n} numbers, got {value!r:.80}")
        return tuple(Num().from_wire(x, f"{name}[{k}]") for k, x in enumerate(value))


@dataclass(frozen=True)
class Arr(_Kind):
    """A numpy array of fixed dtype; ``shape`` entries of None are free."""

    dtype: str
    shape: tuple[int | None, ...]
    finite: bool = False
    lo: float | None = None
    hi: float | None = None
    max_side: int = MAX_IMAGE_SIDE

    def to_wire(self, value):
        return array_to_wire(np.asarray(value, dtype=self.dtype))

    def from_wire(self, value, name):
        a = array_from_wire(value, name, dtype=self.dtype, ndim=len(self.shape))
        for k, (want, got) in enumerate(zip(self.shape, a.shape, strict=True)):
            if want is not None and want != got:
                raise SchemaError(f"{name}: dimension {k} must be {want}, got {got}")
            if want is None and got > self.max_side:
                raise SchemaError(f"{name}: dimension {k} of {got} exceeds {self.max_side}")
        if self.finite and a.dtype.kind == "f" and a.size and not np.isfinite(a).all():
            raise SchemaError(f"{name}: contains NaN or inf")
        if a.size and self.lo is not None and a.min() < self.lo:
            raise SchemaError(f"{name}: values below {self.lo}")
        if a.size and self.hi is not None and a.max() > self.hi:
            raise SchemaError(f"{name}: values above {self.hi}")
        return a


@dataclass(frozen=True)
class UnitArr(Arr):
    """An :class:`Arr` of values in [0, 1] that may also travel quantised to 8 bits.

    On the wire it is either the float array itself or ``|u1`` holding
    q = round(255 x); the publisher chooses by passing a float or a uint8 array
    (:func:`common.perception.to_8bit`). Decoded it is always float32 in [0, 1]
    (q / 255 for ``|u1``, so the error is at most 1/510)."""

    def to_wire(self, value):
        if isinstance(value, np.ndarray) and value.dtype == np.uint8:
            return array_to_wire(value)
        return super().to_wire(value)

    def from_wire(self, value, name):
        if isinstance(value, dict) and value.get("dtype") == "|u1":
            q = Arr("|u1", self.shape, max_side=self.max_side).from_wire(value, name)
            return from_8bit(q)
        return super().from_wire(value, name)


@dataclass(frozen=True)
class Map(_Kind):
    """A map of msgpack-native values (str keys), for event payloads."""

    def from_wire(self, value, name):
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise SchemaError(f"{name}: expected a map with string keys")
        return value


def _f(kind: _Kind, default=dataclasses.MISSING, factory=dataclasses.MISSING):
    meta = {"kind": kind}
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata=meta)
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- base

_REGISTRY: dict[str, type["Message"]] = {}


@dataclass(frozen=True)
class Message:
    """Base of every payload. Subclasses add fields after ``stamp`` and ``seq``."""

    stamp: float = _f(Num())
    seq: int = _f(Int(lo=0))

    SCHEMA: ClassVar[str] = ""  # "ame.<Type>/v<version>", the Zenoh encoding's schema

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if not cls.__name__.startswith("_"):
            _REGISTRY[cls.__name__] = cls
            cls.SCHEMA = f"ame.{cls.__name__}/v{SCHEMA_VERSION}"

    # -- encoding
    def to_dict(self) -> dict:
        out = {"v": SCHEMA_VERSION, "type": type(self).__name__}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            out[f.name] = f.metadata["kind"].to_wire(value)
        return out

    def encode(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    # -- decoding
    @classmethod
    def from_dict(cls, d: Any):
        if not isinstance(d, dict):
            raise SchemaError(f"{cls.__name__}: payload is not a map")
        if d.get("v") != SCHEMA_VERSION:
            raise SchemaError(
                f"{cls.__name__}: schema version {d.get('v')!r}, this side speaks {SCHEMA_VERSION}"
            )
        tag = d.get("type", cls.__name__)
        if tag != cls.__name__:
            raise SchemaError(f"expected a {cls.__name__}, got a {tag!r}")
        values = {}
        for f in dataclasses.fields(cls):
            name = f"{cls.__name__}.{f.name}"
            if f.name not in d or d[f.name] is None:
                has_default = (
                    f.default is not dataclasses.MISSING
                    or f.default_factory is not dataclasses.MISSING
                )
                if has_default:
                    continue
                raise SchemaError(f"{name}: required field missing")
            values[f.name] = f.metadata["kind"].from_wire(d[f.name], name)
        msg = cls(**values)
        msg.check()
        return msg

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview):
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise SchemaError(f"{cls.__name__}: payload must be bytes")
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise SchemaError(f"{cls.__name__}: payload of {len(payload)} bytes is too large")
        try:
            d = msgpack.unpackb(
                bytes(payload), raw=False, strict_map_key=True, max_bin_len=MAX_PAYLOAD_BYTES
            )
        except Exception as exc:  # msgpack raises several unrelated types
            raise SchemaError(
                f"{cls.__name__}: not valid msgpack ({exc.__class__.__name__}: {exc})"
            ) from None
        return cls.from_dict(d)

    def check(self) -> None:
        """Cross-field checks; subclasses raise SchemaError."""


def decode_any(payload: bytes) -> Message:
    """Decode a payload whose type is named by its ``type`` tag."""
    try:
        d = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:
        raise SchemaError(f"not valid msgpack ({exc})") from None
    if not isinstance(d, dict) or d.get("type") not in _REGISTRY:
        raise SchemaError("payload has no known type tag")
    return _REGISTRY[d["type"]].from_dict(d)


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class RgbdFrame(Message):
    width: int = _f(Int(lo=1, hi=MAX_IMAGE_SIDE))
    height: int = _f(Int(lo=1, hi=MAX_IMAGE_SIDE))
    K: tuple = _f(Vec(4))
    rgb: np.ndarray = _f(Arr("|u1", (None, None, 3)))
    depth: np.ndarray = _f(Arr("<f4", (None, None)))
    T_world_camera: np.ndarray | None = _f(Arr("<f8", (4, 4), finite=True), None)

    def check(self):
        h, w = self.depth.shape
        if self.rgb.shape[:2] != (h, w) or (h, w) != (self.height, self.width):
            raise SchemaError(
                f"RgbdFrame: rgb {self.rgb.shape[:2]}, depth {(h, w)} and "
                f"width x height {self.width}x{self.height} disagree"
            )
        fx, fy, _, _ = self.K
        if fx <= 0 or fy <= 0:
            raise SchemaError(f"RgbdFrame.K: focal lengths must be positive, got {self.K}")


@dataclass(frozen=True)
class Odometry(Message):
    position: tuple = _f(Vec(3))
    orientation: tuple = _f(Vec(4))
    linear_velocity: tuple = _f(Vec(3))
    angular_velocity: tuple = _f(Vec(3))

    def check(self):
        norm = math.sqrt(sum(q * q for q in self.orientation))
        if abs(norm - 1.0) > 1e-3:
            raise SchemaError(f"Odometry.orientation: quaternion norm {norm:.4f} is not 1")


@dataclass(frozen=True)
class SaliencyMap(Message):
    source: str = _f(Str())
    saliency: np.ndarray = _f(UnitArr("<f4", (None, None), finite=True, lo=0.0, hi=1.0))


@dataclass(frozen=True)
class VisibleCells(Message):
    resolution_m: float = _f(Num(lo=1e-3, hi=10.0))
    cells: np.ndarray = _f(Arr("<i4", (None, 2), max_side=MAX_CELLS))
    saliency: np.ndarray = _f(Arr("<f4", (None,), finite=True, lo=0.0, hi=1.0, max_side=MAX_CELLS))
    camera_xy: tuple | None = _f(Vec(2), None)

    def check(self):
        if len(self.cells) != len(self.saliency):
            raise SchemaError(
                f"VisibleCells: {len(self.cells)} cells but {len(self.saliency)} saliency values"
            )


@dataclass(frozen=True)
class _Grid(Message):
    resolution_m: float = _f(Num(lo=1e-3, hi=10.0))
    origin: tuple = _f(Vec(2))


@dataclass(frozen=True)
class OccupancyGrid(_Grid):
    data: np.ndarray = _f(Arr("|i1", (None, None), lo=-1, hi=100))


@dataclass(frozen=True)
class AttentivenessMap(_Grid):
    data: np.ndarray = _f(Arr("<f4", (None, None), finite=True, lo=0.0, hi=1.0))


@dataclass(frozen=True)
class GazePoint(Message):
    """Where the operator looks on the screen (the camera image): the eye tracker's
    norm_pos, origin at the bottom-left; off the screen when ``on_surface`` is false."""

    x: float = _f(Num(lo=-10.0, hi=10.0))
    y: float = _f(Num(lo=-10.0, hi=10.0))
    confidence: float = _f(Num(lo=0.0, hi=1.0))
    on_surface: bool = _f(Bool(), True)


@dataclass(frozen=True)
class HapticForce(Message):
    mode: str = _f(Str(HAPTIC_MODES))
    force: tuple = _f(Vec(2))
    status: str = _f(Str(), "ok")
    attentiveness_ok: bool = _f(Bool(), False)
    n_obstacles: int = _f(Int(lo=0), 0)
    force_gpf: tuple | None = _f(Vec(2), None)


@dataclass(frozen=True)
class HapticModeCommand(Message):
    mode: str = _f(Str(HAPTIC_MODES))


@dataclass(frozen=True)
class DeviceState(Message):
    backend: str = _f(Str())
    position: tuple = _f(Vec(3))
    buttons: int = _f(Int(lo=0, hi=2**32 - 1))
    force: tuple = _f(Vec(3))
    ok: bool = _f(Bool(), True)


@dataclass(frozen=True)
class VelocityCommand(Message):
    linear: float = _f(Num(lo=-100.0, hi=100.0))
    angular: float = _f(Num(lo=-100.0, hi=100.0))


@dataclass(frozen=True)
class SimEvent(Message):
    kind: str = _f(Str())
    data: dict = _f(Map(), factory=dict)


@dataclass(frozen=True)
class SimCommand(Message):
    command: str = _f(Str(("reset", "start", "stop", "load")))
    env: str | None = _f(Str(), None)
    seed: int | None = _f(Int(lo=0), None)


MESSAGE_TYPES: dict[str, type[Message]] = dict(_REGISTRY)
