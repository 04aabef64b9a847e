"""Quaternions and headings, once for every service.

A quaternion here is always ``(w, x, y, z)`` (the order of ``Odometry.orientation`` in
the wire contract); the world is z-up, so a robot's heading is the rotation about z.
Pure math (numpy), no I/O: cores and nodes both import it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def yaw_from_quaternion(q: Sequence[float]) -> float:
    """Heading (rad, about world z) of the quaternion ``q = (w, x, y, z)``."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion ``(w, x, y, z)`` of a rotation by ``yaw`` rad about z."""
    return math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)


def _matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """The 3x3 rotation matrix of ``q = (w, x, y, z)``, normalised first.

    ``ValueError`` for a quaternion with no direction (zero or non-finite norm).
    """
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {tuple(q)!r} has no direction")
    return _matrix(w / n, x / n, y / n, z / n)


def quat_rotate(q: Sequence[float], v: Sequence[float]) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q = (w, x, y, z)`` (not normalised here)."""
    w, x, y, z = (float(c) for c in q)
    return _matrix(w, x, y, z) @ np.asarray(v, dtype=np.float64)


def slerp(q0: Sequence[float], q1: Sequence[float], a: float) -> np.ndarray:
    """Spherical interpolation from ``q0`` (a = 0) to ``q1`` (a = 1), shortest arc."""
    p0 = np.asarray(q0, dtype=np.float64)
    p1 = np.asarray(q1, dtype=np.float64)
    p0 = p0 / np.linalg.norm(p0)
    p1 = p1 / np.linalg.norm(p1)
    d = float(np.dot(p0, p1))
    if d < 0:
        p1, d = -p1, -d
    if d > 0.9995:  # nearly parallel: a normalised lerp is exact enough and stable
        q = p0 + a * (p1 - p0)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - a) * th) * p0 + math.sin(a * th) * p1) / math.sin(th)


def check_transform(T, name: str = "transform") -> np.ndarray:
    """A finite rigid 4x4 transform (float64), or ``ValueError`` naming ``name`` and what is
    wrong with it."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 matrix (got shape {T.shape})")
    if not np.isfinite(T).all():
        raise ValueError(f"{name} has a NaN or infinite entry")
    r = T[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-3 or abs(np.linalg.det(r) - 1.0) > 1e-3:
        raise ValueError(f"{name}: its rotation is not a rotation (orthonormal, det 1)")
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9:
        raise ValueError(f"{name}: its last row must be 0, 0, 0, 1")
    return T


def camera_mount(values) -> np.ndarray:
    """``base_T_camera`` (16 numbers, row-major, as the mapper's config holds it) as a rigid
    4x4, or ``ValueError`` saying what is wrong with it."""
    try:
        t = np.asarray(values, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise ValueError(f"base_T_camera must be 16 numbers (got {values!r:.80})") from None
    return check_transform(t, "base_T_camera")
