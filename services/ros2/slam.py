"""A ROS 2 SLAM system's map and pose as AME inputs (numpy only; no Zenoh, no CDR).

Two pieces, used by the bridge (services/ros2/node.py) when ``map_topic`` / ``pose_source:
tf`` are set:

* :func:`grid_from_ros` - nav_msgs/OccupancyGrid -> AME OccupancyGrid content. The ROS grid
  is placed by ``info.origin``, a full pose: cell (r, c) covers ``[c res, (c+1) res) x
  [r res, (r+1) res)`` in the frame of that pose. A yaw-only origin (any yaw) is resampled
  onto an axis-aligned grid; an origin tilted out of the ground plane (roll, pitch) is
  refused. With ``target_resolution_m > 0`` every grid is resampled onto AME's grid of that
  resolution, cells ``[i t, (i+1) t)`` (the mapper's and memory's layout): each AME cell
  takes the value of the ROS cell that contains its centre (nearest cell, no blending, so
  0..100 and -1 stay what the SLAM wrote); AME cells outside the ROS grid are -1.
* :class:`TfTree` - the newest transform of every edge seen on /tf and /tf_static, and
  the pose of one frame in another composed along the tree; a missing or stale link gives
  ``None`` and the reason, never a guessed pose.

Why resample onto AME's grid (2 cm) by default: one grid layout for the whole of AME (the
mapper's, memory's, the console's), a rotated origin handled by the same code, and for
geometry on the 5 cm lattice exactly the cells AME's own mapper would give. Haptics would
also work on the 5 cm cells directly (it places every occupied cell at its centre, at any
resolution; ``map_resolution_m: 0`` keeps the SLAM's cells): tests/test_ros2_slam.py
checks that the force for the same wall and pillar is within 5 % either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import yaw_from_quaternion
from services.ros2.core import InputError

TILT_TOLERANCE = 1e-3  # |roll|, |pitch| (rad) of a grid origin still counted as flat
_EDGE_EPS = 1e-6  # in cells: a centre on a cell border falls on the upper side


def _quat_ok(q_xyzw, what: str) -> tuple[float, float, float, float]:
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise InputError(f"{what}: quaternion must be 4 finite numbers")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-3:
        raise InputError(f"{what}: quaternion norm {n:.4f} is not 1")
    x, y, z, w = (float(v) / n for v in q)
    return w, x, y, z


def _yaw_of_flat(q_xyzw, what: str) -> float:
    """Yaw of a quaternion that only turns about z; InputError if it tilts."""
    w, x, y, z = _quat_ok(q_xyzw, what)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    if abs(roll) > TILT_TOLERANCE or abs(pitch) > TILT_TOLERANCE:
        raise InputError(
            f"{what}: grid origin is tilted (roll {math.degrees(roll):.2f} deg, "
            f"pitch {math.degrees(pitch):.2f} deg); only a rotation about z can "
            f"be laid on the ground plane"
        )
    return yaw_from_quaternion((w, x, y, z))


@dataclass(frozen=True)
class AmeGrid:
    """An AME OccupancyGrid's content: ``data[r, c]`` covers x from ``origin_xy[0] + c res``."""

    origin_xy: tuple
    resolution_m: float
    data: np.ndarray  # int8, -1 unknown, 0..100
    resampled: bool


def grid_from_ros(
    resolution_m: float,
    width: int,
    height: int,
    origin_xyz,
    origin_q_xyzw,
    data,
    target_resolution_m: float = 0.0,
    max_cells: int = 16_000_000,
    window=None,
) -> AmeGrid:
    """nav_msgs/OccupancyGrid (``info`` fields and ``data``) -> :class:`AmeGrid`.

    ``window`` ``(x0, y0, x1, y1)`` (world metres), when resampling: only the AME cells
    that overlap it are produced (a 100 m map is 25 M cells at 2 cm; the robot needs the
    part around it). A window that misses the grid gives one unknown cell.

    Refused with InputError: a non-positive or non-finite resolution, ``data`` of another
    length than ``width * height``, values outside -1..100, a tilted origin, a result of
    more than ``max_cells`` cells.
    """
    res = float(resolution_m)
    if not (math.isfinite(res) and res > 0):
        raise InputError(f"map: resolution {resolution_m!r} must be a positive number")
    # info.resolution is a float32: 0.05 arrives as 0.0500000007; take the shortest decimal
    # that float32 rounds to the same value, so 80 cells of it are 4 m, not 4.0000003 m
    res = float(np.format_float_positional(np.float32(res), unique=True))
    w, h = int(width), int(height)
    if w <= 0 or h <= 0:
        raise InputError(f"map: empty grid ({w} x {h} cells)")
    if w * h > max_cells:
        raise InputError(f"map: {w} x {h} cells, more than max_map_cells {max_cells}")
    a = np.asarray(data)
    if a.size != w * h:
        raise InputError(f"map: {a.size} values for {w} x {h} cells")
    a = a.astype(np.int8, copy=False).reshape(h, w)
    if a.size and (int(a.min()) < -1 or int(a.max()) > 100):
        n = int(np.count_nonzero((a < -1) | (a > 100)))
        raise InputError(f"map: {n} value(s) outside -1 (unknown) and 0..100")
    o = np.asarray(origin_xyz, dtype=np.float64)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise InputError("map: origin position must be 3 finite numbers")
    yaw = _yaw_of_flat(origin_q_xyzw, "map")
    ox, oy = float(o[0]), float(o[1])
    t = float(target_resolution_m)
    flat = abs(yaw) <= 1e-9
    if flat and (t <= 0 or abs(t - res) <= 1e-9 * res and _aligned(ox, oy, res)):
        return AmeGrid((ox, oy), res, a.copy(), False)
    return _resample(a, res, ox, oy, yaw, t if t > 0 else res, max_cells, window)


def _aligned(ox: float, oy: float, res: float) -> bool:
    return all(abs(v / res - round(v / res)) <= 1e-6 for v in (ox, oy))


def _resample(
    a: np.ndarray,
    res: float,
    ox: float,
    oy: float,
    yaw: float,
    t: float,
    max_cells: int,
    window=None,
) -> AmeGrid:
    h, w = a.shape
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[0, 0], [w * res, 0], [0, h * res], [w * res, h * res]])
    xs = ox + c * corners[:, 0] - s * corners[:, 1]
    ys = oy + s * corners[:, 0] + c * corners[:, 1]
    i0, i1 = math.floor(xs.min() / t + 1e-6), math.ceil(xs.max() / t - 1e-6)
    j0, j1 = math.floor(ys.min() / t + 1e-6), math.ceil(ys.max() / t - 1e-6)
    if window is not None:
        x0, y0, x1, y1 = (float(v) for v in window)
        i0, i1 = max(i0, math.floor(x0 / t)), min(i1, math.ceil(x1 / t))
        j0, j1 = max(j0, math.floor(y0 / t)), min(j1, math.ceil(y1 / t))
        if i1 <= i0 or j1 <= j0:
            return AmeGrid(
                (math.floor(x0 / t) * t, math.floor(y0 / t) * t),
                t,
                np.full((1, 1), -1, np.int8),
                True,
            )
    nw, nh = i1 - i0, j1 - j0
    if nw * nh > max_cells:
        raise InputError(
            f"map: resampled onto {t} m cells it would hold {nw} x {nh} cells, "
            f"more than max_map_cells {max_cells}"
        )
    cx = (np.arange(i0, i1, dtype=np.float64) + 0.5) * t - ox  # AME centres, from origin
    cy = (np.arange(j0, j1, dtype=np.float64) + 0.5) * t - oy
    if abs(yaw) <= 1e-9:  # separable: the column depends on x only, the row on y only
        return AmeGrid((i0 * t, j0 * t), t, _take_flat(a, cx / res, cy / res), True)
    # into the ROS grid's frame (rotate by -yaw), then to cell units
    gx = (c * cx[None, :] + s * cy[:, None]) / res + _EDGE_EPS
    gy = (-s * cx[None, :] + c * cy[:, None]) / res + _EDGE_EPS
    col = np.floor(gx).astype(np.int64)
    row = np.floor(gy).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.full((nh, nw), -1, np.int8)
    out[inside] = a[row[inside], col[inside]]
    return AmeGrid((i0 * t, j0 * t), t, out, True)


def _take_flat(a: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    h, w = a.shape
    col = np.floor(gx + _EDGE_EPS).astype(np.int64)
    row = np.floor(gy + _EDGE_EPS).astype(np.int64)
    cin, rin = (col >= 0) & (col < w), (row >= 0) & (row < h)
    out = np.full((gy.size, gx.size), -1, np.int8)
    ci, ri = np.flatnonzero(cin), np.flatnonzero(rin)
    if ci.size and ri.size:
        out[ri[0] : ri[-1] + 1, ci[0] : ci[-1] + 1] = a[np.ix_(row[rin], col[cin])]
    return out


# --------------------------------------------------------------------------- tf


@dataclass(frozen=True)
class Transform:
    """``parent_T_child``: the child frame's origin and axes in the parent frame."""

    translation: tuple  # x, y, z
    rotation: tuple  # w, x, y, z (unit)
    stamp_s: float
    static: bool


def transform_from_ros(
    translation_xyz, rotation_xyzw, stamp_s: float, static: bool, what: str = "tf"
) -> Transform:
    t = np.asarray(translation_xyz, dtype=np.float64)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise InputError(f"{what}: translation must be 3 finite numbers")
    if not math.isfinite(stamp_s):
        raise InputError(f"{what}: stamp is not finite")
    return Transform(
        tuple(float(v) for v in t), _quat_ok(rotation_xyzw, what), float(stamp_s), bool(static)
    )


def _qmul(a, b) -> tuple:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qrot(q, v) -> tuple:
    w, x, y, z = q
    p = _qmul(_qmul(q, (0.0, *v)), (w, -x, -y, -z))
    return p[1], p[2], p[3]


def compose(a: Transform, b: Transform) -> tuple[tuple, tuple]:
    """``a`` (p_T_m) then ``b`` (m_T_c) -> p_T_c as (translation, rotation wxyz)."""
    rt = _qrot(a.rotation, b.translation)
    t = tuple(a.translation[k] + rt[k] for k in range(3))
    q = _qmul(a.rotation, b.rotation)
    n = math.sqrt(sum(v * v for v in q))
    return t, tuple(v / n for v in q)


@dataclass(frozen=True)
class Pose:
    position: tuple  # x, y, z in the root frame
    orientation: tuple  # w, x, y, z
    stamp_s: float  # newest stamp of the dynamic links used (0 if all static)
    chain: tuple  # frames from the root to the target


class TfTree:
    """The newest transform per child frame (tf is a tree: one parent per child).

    ``lookup(root, frame)`` composes the links from ``root`` down to ``frame``. It returns
    ``(pose, None)`` or ``(None, reason)``: a frame never seen, a chain that does not reach
    ``root``, or a dynamic link older than ``max_age_s`` behind the newest dynamic link of
    the chain (a SLAM node that stopped publishing map->odom).
    """

    MAX_DEPTH = 64

    def __init__(self, max_age_s: float):
        self.max_age_s = float(max_age_s)
        self._parent: dict[str, tuple[str, Transform]] = {}

    def set(self, parent: str, child: str, tf: Transform) -> None:
        if not parent or not child:
            raise InputError(f"tf: empty frame name (parent {parent!r}, child {child!r})")
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if parent == child:
            raise InputError(f"tf: frame {child!r} is its own parent")
        old = self._parent.get(child)
        if old is not None and not tf.static and old[0] == parent and tf.stamp_s < old[1].stamp_s:
            return  # older than what we hold
        self._parent[child] = (parent, tf)

    def frames(self) -> list[str]:
        return sorted(set(self._parent) | {p for p, _ in self._parent.values()})

    def lookup(self, root: str, frame: str) -> tuple[Pose | None, str | None]:
        root, frame = root.lstrip("/"), frame.lstrip("/")
        links: list[tuple[str, Transform]] = []
        f = frame
        while f != root:
            if f not in self._parent:
                where = (
                    f"{f!r} has no parent"
                    if f != frame or f in self.frames()
                    else f"{f!r} was never seen"
                )
                return None, (
                    f"no transform {root} -> {frame}: {where} on /tf or /tf_static "
                    f"(chain so far: {' <- '.join([frame] + [p for p, _ in links])})"
                )
            parent, tf = self._parent[f]
            links.append((parent, tf))
            f = parent
            if len(links) > self.MAX_DEPTH:
                return None, f"no transform {root} -> {frame}: the tf tree has a loop"
        dyn = [tf.stamp_s for _, tf in links if not tf.static]
        newest = max(dyn) if dyn else 0.0
        for (parent, tf), child in zip(links, [frame] + [p for p, _ in links[:-1]], strict=True):
            if not tf.static and newest - tf.stamp_s > self.max_age_s:
                return None, (
                    f"no transform {root} -> {frame}: link {parent} -> {child} is "
                    f"{newest - tf.stamp_s:.2f} s older than the chain's newest "
                    f"(tf_max_age_s {self.max_age_s})"
                )
        t, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
        acc = Transform(t, q, 0.0, True)
        for _, tf in reversed(links):
            t, q = compose(acc, tf)
            acc = Transform(t, q, 0.0, True)
        chain = tuple([root] + [p for p, _ in reversed(links[:-1])] + [frame]) if links else (root,)
        return Pose(t, q, newest, chain), None
