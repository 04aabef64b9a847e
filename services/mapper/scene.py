"""Synthetic depth scenes for the mapper's and memory's tests and benchmarks.

A scene is a floor plane (z = 0) and axis-aligned boxes, each with a saliency.
:func:`render` ray-casts a pinhole camera (x right, y down, z forward) and
returns the depth image (metres along the optical axis, 0 = no return) and a
saliency image (the saliency of whatever each pixel hits). Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    saliency: float = 0.5


def look_at(camera_xyz, yaw_rad: float, pitch_down_rad: float = 0.0) -> np.ndarray:
    """T_world_camera for a camera at ``camera_xyz`` looking along ``yaw`` (about
    world z), tilted down by ``pitch_down_rad``."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_down_rad), np.sin(pitch_down_rad)
    fwd = np.array([cy * cp, sy * cp, -sp])
    left = np.array([-sy, cy, 0.0])
    up = np.cross(fwd, left)
    T = np.eye(4)
    T[:3, 0] = -left  # camera x: right
    T[:3, 1] = -up  # camera y: down
    T[:3, 2] = fwd  # camera z: forward
    T[:3, 3] = camera_xyz
    return T


def intrinsics(width: int, height: int, hfov_deg: float = 70.0):
    fx = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
    return (float(fx), float(fx), (width - 1) / 2, (height - 1) / 2)


def render(
    boxes,
    T_world_camera,
    K,
    width: int,
    height: int,
    floor_saliency: float = 0.1,
    max_range_m: float = 20.0,
):
    """Depth (float32 HxW) and saliency (float32 HxW) of the scene."""
    fx, fy, cx, cy = K
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u, float)], -1)
    R, o = T_world_camera[:3, :3], T_world_camera[:3, 3]
    d = d_cam @ R.T  # world direction with camera-z = 1
    best = np.full((height, width), np.inf)
    sal = np.zeros((height, width), np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = -o[2] / d[..., 2]  # floor z = 0
        hit = (tf > 0) & np.isfinite(tf)
        best[hit] = tf[hit]
        sal[hit] = floor_saliency
        for b in boxes:
            lo, hi = np.asarray(b.lo, float), np.asarray(b.hi, float)
            t1 = (lo - o) / d
            t2 = (hi - o) / d
            tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
            h = (tmax >= np.maximum(tmin, 0)) & (tmin > 0) & (tmin < best)
            best[h] = tmin[h]
            sal[h] = b.saliency
    depth = np.where(best <= max_range_m, best, 0.0).astype(np.float32)
    sal[depth == 0] = 0.0
    return depth, sal


def room(size_m: float = 8.0, wall_h: float = 2.0, thickness: float = 0.1):
    """Four walls around ``[0, size]^2``."""
    s, t = size_m, thickness
    return [
        Box((-t, -t, 0), (s + t, 0, wall_h), 0.3),
        Box((-t, s, 0), (s + t, s + t, wall_h), 0.3),
        Box((-t, 0, 0), (0, s, wall_h), 0.3),
        Box((s, 0, 0), (s + t, s, wall_h), 0.3),
    ]
