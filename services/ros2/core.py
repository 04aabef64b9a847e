"""ROS 2 <-> AME conversions and the bridge's decisions (numpy only; no Zenoh, no CDR).

Frames. AME's world frame is the odometry's fixed frame (``header.frame_id`` of
nav_msgs/Odometry, usually ``odom``); the robot base is ROS's ``child_frame_id``
(x forward, y left, z up, REP-103). The camera frame of an RgbdFrame is ROS's optical frame
(x right, y down, z forward, REP-103 ``_optical``), so depth images and CameraInfo carry over
without a rotation. Grids: AME's ``data[r, c]`` covers world x in ``origin_x + c*res`` and y in
``origin_y + r*res``: exactly nav_msgs/OccupancyGrid's row-major layout from ``info.origin``.

Every function that takes outside input raises :class:`InputError` with a reason for input
that cannot be carried over (non-finite, empty, inconsistent sizes); the node counts and drops.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.geometry import quat_rotate


class InputError(ValueError):
    """A ROS message that decoded but cannot become an AME message."""


# --------------------------------------------------------------------------- odometry


@dataclass(frozen=True)
class OdomState:
    """AME Odometry fields: world-frame pose and world-frame velocities."""

    position: tuple
    orientation: tuple  # w, x, y, z
    linear_velocity: tuple  # world frame
    angular_velocity: tuple  # world frame


def odometry_to_ame(
    position_xyz, orientation_xyzw, linear_child, angular_child, quat_tolerance: float = 1e-3
) -> OdomState:
    """nav_msgs/Odometry -> AME odometry.

    ROS gives the pose in ``header.frame_id`` and the twist in ``child_frame_id`` (the base);
    AME wants both velocities in the world frame, so the twist is rotated by the pose's
    orientation. A quaternion whose norm is off by more than ``quat_tolerance`` is refused
    (an all-zero quaternion is a common 'not initialised' value), as are non-finite numbers.
    """
    values = np.array(
        [*position_xyz, *orientation_xyzw, *linear_child, *angular_child], dtype=np.float64
    )
    if values.shape != (13,):
        raise InputError(f"odometry: expected 13 numbers, got {values.shape[0]}")
    if not np.isfinite(values).all():
        raise InputError("odometry: contains NaN or inf")
    qx, qy, qz, qw = orientation_xyzw
    q = (float(qw), float(qx), float(qy), float(qz))
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > quat_tolerance:
        raise InputError(f"odometry: orientation quaternion norm {norm:.4f} is not 1")
    w, x, y, z = (c / norm for c in q)
    q = (w, x, y, z)
    lin = quat_rotate(q, linear_child)
    ang = quat_rotate(q, angular_child)
    return OdomState(
        tuple(float(v) for v in position_xyz),
        q,
        tuple(float(v) for v in lin),
        tuple(float(v) for v in ang),
    )


# --------------------------------------------------------------------------- images

# encoding -> (channels, dtype) of sensor_msgs/Image that the bridge accepts
COLOR_ENCODINGS = {
    "rgb8": (3, "u1"),
    "bgr8": (3, "u1"),
    "rgba8": (4, "u1"),
    "bgra8": (4, "u1"),
    "mono8": (1, "u1"),
}
DEPTH_ENCODINGS = {"16UC1": (1, "u2"), "mono16": (1, "u2"), "32FC1": (1, "f4")}
MAX_SIDE_PX = 8192


def _pixels(
    height: int,
    width: int,
    encoding: str,
    is_bigendian: int,
    step: int,
    data,
    table: dict,
    what: str,
) -> np.ndarray:
    if encoding not in table:
        raise InputError(f"{what}: encoding {encoding!r} not one of {sorted(table)}")
    if not (0 < height <= MAX_SIDE_PX and 0 < width <= MAX_SIDE_PX):
        raise InputError(f"{what}: image of {width}x{height} pixels")
    channels, kind = table[encoding]
    dtype = np.dtype(kind).newbyteorder(">" if is_bigendian else "<")
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise InputError(f"{what}: step {step} shorter than a row of {row_bytes} bytes")
    buf = np.asarray(data, dtype=np.uint8).reshape(-1)
    if buf.size != step * height:
        raise InputError(
            f"{what}: {buf.size} data bytes, {width}x{height} {encoding} with "
            f"step {step} needs {step * height}"
        )
    rows = buf.reshape(height, step)[:, :row_bytes]
    img = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    return img.astype(dtype.newbyteorder("="), copy=True)


def color_to_rgb(height, width, encoding, is_bigendian, step, data) -> np.ndarray:
    """sensor_msgs/Image (colour) -> H x W x 3 uint8, R G B."""
    img = _pixels(height, width, encoding, is_bigendian, step, data, COLOR_ENCODINGS, "colour")
    if encoding == "mono8":
        return np.repeat(img, 3, axis=2)
    if encoding.startswith("bgr"):
        img = img[:, :, 2::-1]
    return np.ascontiguousarray(img[:, :, :3])


def depth_to_metres(
    height, width, encoding, is_bigendian, step, data, min_m: float = 0.0, max_m: float = math.inf
) -> np.ndarray:
    """sensor_msgs/Image (depth) -> H x W float32 metres, 0 = no return.

    ``16UC1``/``mono16`` are millimetres (REP-118), ``32FC1`` metres; NaN, inf and depth
    outside ``[min_m, max_m]`` become 0.
    """
    img = _pixels(height, width, encoding, is_bigendian, step, data, DEPTH_ENCODINGS, "depth")
    depth = img[:, :, 0].astype(np.float32)
    if encoding != "32FC1":
        depth *= np.float32(0.001)
    bad = ~np.isfinite(depth) | (depth < min_m) | (depth > max_m)
    depth[bad] = 0.0
    return depth


def intrinsics(height, width, k) -> tuple[tuple, int, int]:
    """sensor_msgs/CameraInfo -> ``((fx, fy, cx, cy), width, height)``."""
    k = np.asarray(k, dtype=np.float64).reshape(-1)
    if k.size != 9 or not np.isfinite(k).all():
        raise InputError("camera_info: K must be 9 finite numbers")
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if fx <= 0 or fy <= 0:
        raise InputError(f"camera_info: focal lengths must be positive (fx={fx}, fy={fy})")
    if not (0 < height <= MAX_SIDE_PX and 0 < width <= MAX_SIDE_PX):
        raise InputError(f"camera_info: image of {width}x{height} pixels")
    return (fx, fy, cx, cy), int(width), int(height)


class RgbdPairer:
    """Pairs colour and depth images by stamp; emits at most one pair per ``min_period_s``.

    Each side keeps its ``keep`` newest images. A new image pairs with the other side's
    image nearest in stamp if it is within ``tolerance_s``; the pair and everything older on
    both sides are then dropped. Pairs closer than ``min_period_s`` (stamp time) to the last
    emitted one are skipped. Counters: ``unpaired`` (images that aged out without a partner),
    ``rate_skipped``.
    """

    def __init__(self, tolerance_s: float, min_period_s: float = 0.0, keep: int = 4):
        self.tolerance_s, self.min_period_s, self.keep = tolerance_s, min_period_s, keep
        self._side: dict[str, deque] = {"color": deque(), "depth": deque()}
        self._last_emitted: float | None = None
        self.unpaired = 0
        self.rate_skipped = 0

    def add(self, side: str, stamp_s: float, item):
        """Returns ``(stamp_s, color_item, depth_item)`` or None."""
        other = "depth" if side == "color" else "color"
        best = None
        for k, (t, it) in enumerate(self._side[other]):
            dt = abs(t - stamp_s)
            if dt <= self.tolerance_s and (best is None or dt < best[0]):
                best = (dt, k, t, it)
        if best is None:
            q = self._side[side]
            q.append((stamp_s, item))
            while len(q) > self.keep:
                q.popleft()
                self.unpaired += 1
            return None
        _, k, _, partner = best
        q = self._side[other]
        for _ in range(k):
            q.popleft()
            self.unpaired += 1
        q.popleft()
        mine = self._side[side]
        while mine and mine[0][0] <= stamp_s:
            mine.popleft()
            self.unpaired += 1
        if (
            self._last_emitted is not None
            and self.min_period_s > 0
            and 0 <= stamp_s - self._last_emitted < self.min_period_s - 1e-6
        ):
            self.rate_skipped += 1
            return None
        self._last_emitted = stamp_s
        color, depth = (item, partner) if side == "color" else (partner, item)
        return stamp_s, color, depth


# --------------------------------------------------------------------------- grids


@dataclass(frozen=True)
class RosGrid:
    """nav_msgs/OccupancyGrid content: ``data`` is int8, row-major from the origin."""

    resolution_m: float
    width: int  # cells along x (columns)
    height: int  # cells along y (rows)
    origin_xy: tuple
    data: np.ndarray  # int8, length width * height


def occupancy_to_ros(data: np.ndarray, resolution_m: float, origin_xy) -> RosGrid:
    """AME OccupancyGrid (int8 -1/0..100, rows along y) -> nav_msgs/OccupancyGrid content."""
    a = np.asarray(data)
    if a.ndim != 2:
        raise InputError(f"occupancy: expected a 2-D grid, got shape {a.shape}")
    a = np.clip(a.astype(np.int16), -1, 100).astype(np.int8)
    return RosGrid(
        float(resolution_m),
        a.shape[1],
        a.shape[0],
        (float(origin_xy[0]), float(origin_xy[1])),
        a.reshape(-1).copy(),
    )


def attentiveness_to_ros(data: np.ndarray, resolution_m: float, origin_xy) -> RosGrid:
    """AME AttentivenessMap (float m in [0, 1]) -> OccupancyGrid values ``round(100 m)``.

    Attentiveness has no 'unknown': a cell never attended is 0, as in AME.
    """
    a = np.asarray(data, dtype=np.float64)
    if a.ndim != 2:
        raise InputError(f"attentiveness: expected a 2-D grid, got shape {a.shape}")
    if a.size and not np.isfinite(a).all():
        raise InputError("attentiveness: contains NaN or inf")
    v = np.rint(np.clip(a, 0.0, 1.0) * 100.0).astype(np.int8)
    return RosGrid(
        float(resolution_m),
        a.shape[1],
        a.shape[0],
        (float(origin_xy[0]), float(origin_xy[1])),
        v.reshape(-1).copy(),
    )


# --------------------------------------------------------------------------- commands


class CommandGate:
    """The bridge's cmd_vel safety: never republish a stale command.

    ``command(v, w, now)`` -> the (v, w) to send now. ``tick(now)`` -> ``(0, 0)`` once when
    the last command is older than ``stale_after_s``, then None until a new command comes.
    ``shutdown()`` -> ``(0, 0)``: the last word on the robot's command topic is a stop.
    """

    def __init__(self, stale_after_s: float):
        self.stale_after_s = stale_after_s
        self._last: float | None = None
        self._zeroed = True  # nothing sent yet: nothing to stop
        self.zeros_sent = 0

    def command(self, v: float, w: float, now_s: float) -> tuple[float, float]:
        if not (math.isfinite(v) and math.isfinite(w)):
            raise InputError(f"cmd_vel: non-finite command ({v}, {w})")
        self._last, self._zeroed = now_s, False
        return float(v), float(w)

    def tick(self, now_s: float) -> tuple[float, float] | None:
        if self._zeroed or self._last is None or now_s - self._last < self.stale_after_s:
            return None
        self._zeroed = True
        self.zeros_sent += 1
        return 0.0, 0.0

    def shutdown(self) -> tuple[float, float]:
        self._zeroed = True
        self.zeros_sent += 1
        return 0.0, 0.0


class ClockOffset:
    """How far a remote clock is ahead of ours, from the stamps of its messages.

    Each message gives ``stamp - received`` = offset - delay (its transport and queueing
    delay, >= 0), so the largest value over the last ``window_s`` (of our clock) is the
    offset less the smallest delay seen: ``now + offset()`` is then the remote clock's now,
    early by that delay. The window follows a drifting offset and forgets a stopped stream:
    ``offset()`` is None when no message arrived within it.
    """

    def __init__(self, window_s: float = 2.0):
        self.window_s = float(window_s)
        self._best: deque = deque()  # (received_s, stamp - received), values decreasing

    def add(self, stamp_s: float, received_s: float) -> None:
        d = float(stamp_s) - float(received_s)
        if not math.isfinite(d):
            return
        while self._best and self._best[-1][1] <= d:
            self._best.pop()  # never the max again: older and no larger
        self._best.append((float(received_s), d))
        self._forget(received_s)

    def offset(self, now_s: float) -> float | None:
        self._forget(now_s)
        return self._best[0][1] if self._best else None

    def _forget(self, now_s: float) -> None:
        while self._best and now_s - self._best[0][0] > self.window_s:
            self._best.popleft()


class Throttle:
    """True at most once per ``period_s`` (stamps in seconds, any monotonic clock)."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self._last: float | None = None
        self.skipped = 0

    def ready(self, now_s: float) -> bool:
        if self._last is not None and 0 <= now_s - self._last < self.period_s:
            self.skipped += 1
            return False
        self._last = now_s
        return True


NS_PER_S = 1_000_000_000


def split_stamp(stamp_s: float) -> tuple[int, int]:
    """Seconds -> builtin_interfaces/Time (sec, nanosec): the nanosecond nearest the float.

    The whole seconds are taken off first (exact in float64), so the float's own value is
    kept to the nanosecond: 1700000001.75 -> (1700000001, 750000000). A float64 near 1.7e9 s
    is only good to 238 ns, though, so a ROS stamp that went through a float comes back
    exactly only through :class:`RosStamps`.
    """
    if not math.isfinite(stamp_s):
        raise InputError(f"stamp {stamp_s} is not finite")
    sec = math.floor(stamp_s)
    ns = round((stamp_s - sec) * NS_PER_S)
    if ns >= NS_PER_S:
        sec, ns = sec + 1, ns - NS_PER_S
    return int(sec), int(ns)


def join_stamp(sec: int, nanosec: int) -> float:
    """builtin_interfaces/Time -> the float64 nearest it (integer division rounds once)."""
    return (int(sec) * NS_PER_S + int(nanosec)) / NS_PER_S


class RosStamps:
    """The exact ROS stamps behind the float seconds AME carries.

    AME's ``stamp`` is a float64, good to 238 ns near today's Unix time, so a ROS stamp
    that enters AME (``add``) and comes back in a message AME derives from it (a map
    stamped with its frame's stamp) cannot be rebuilt from the float alone. ``add`` keeps
    ``float -> (sec, nanosec)`` for the ``keep`` newest stamps; ``to_ros(stamp_s)`` gives
    the stamp back exactly when ``stamp_s`` is one of them, else :func:`split_stamp`'s
    nearest nanosecond (a stamp AME made itself). Two ROS stamps that round to one float
    (less than ~240 ns apart) share an entry: the newer wins. Thread-safe.
    """

    def __init__(self, keep: int = 16384):
        self.keep = int(keep)
        self._exact: dict[float, tuple[int, int]] = {}
        self._lock = threading.Lock()
        self.hits = 0  # to_ros answered exactly
        self.misses = 0  # to_ros fell back to the nearest nanosecond

    def add(self, sec: int, nanosec: int) -> float:
        """Note one ROS stamp; returns the float seconds AME carries for it."""
        sec, nanosec = int(sec), int(nanosec)
        if not 0 <= nanosec < NS_PER_S:
            raise InputError(f"stamp nanosec {nanosec} outside 0..999999999")
        stamp_s = join_stamp(sec, nanosec)
        with self._lock:
            self._exact.pop(stamp_s, None)  # re-inserted as the newest
            self._exact[stamp_s] = (sec, nanosec)
            while len(self._exact) > self.keep:
                del self._exact[next(iter(self._exact))]
        return stamp_s

    def to_ros(self, stamp_s: float) -> tuple[int, int]:
        with self._lock:
            exact = self._exact.get(stamp_s)
            if exact is not None:
                self.hits += 1
                return exact
            self.misses += 1
        return split_stamp(stamp_s)
