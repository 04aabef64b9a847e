"""Straightforward reference of the mapping module, for tests and as the benchmark baseline.

Written for clarity, not speed: eq. (2) as one matrix product per pixel batch,
the minimum per cell by sorting, and rays traced one at a time in Python.
"""

from __future__ import annotations

import math

import numpy as np

from services.mapper.core import MapperParams


def reproject(depth, K, T_world_camera) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2) for every pixel: ``(points (N, 3), pixel flat index (N,))`` of valid depth."""
    fx, fy, cx, cy = K
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    z = depth.astype(np.float64).ravel()
    ok = np.isfinite(z) & (z > 0)
    uu, vv, zz = u.ravel()[ok], v.ravel()[ok], z[ok]
    cam = np.stack([(uu - cx) * zz / fx, (vv - cy) * zz / fy, zz])  # diag(z/f) [u-c]
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    pts = (R @ cam).T + t
    return pts, np.flatnonzero(ok)


def visible_cells(depth, K, T_world_camera, saliency, p: MapperParams) -> dict:
    """``{(i, j): min saliency}`` of the obstacle points (same height band as the core).

    ``saliency`` must already have the depth's shape.
    """
    pts, idx = reproject(depth, K, T_world_camera)
    z = depth.ravel()[idx]
    keep = (z >= p.min_range_m) & (z <= p.max_ray_m)
    keep &= (pts[:, 2] > p.min_height_m + p.floor_tolerance_m) & (pts[:, 2] <= p.max_height_m)
    pts, idx = pts[keep], idx[keep]
    cells = np.floor(pts[:, :2] / p.resolution_m).astype(np.int64)
    sal = saliency.ravel()[idx]
    order = np.lexsort((sal, cells[:, 1], cells[:, 0]))  # by cell, then saliency
    cells, sal = cells[order], sal[order]
    first = np.ones(len(cells), bool)
    first[1:] = np.any(cells[1:] != cells[:-1], axis=1)
    return {(int(i), int(j)): float(s) for (i, j), s in zip(cells[first], sal[first], strict=True)}


def floor_cells(depth, K, T_world_camera, p: MapperParams) -> set:
    pts, idx = reproject(depth, K, T_world_camera)
    z = depth.ravel()[idx]
    keep = (z >= p.min_range_m) & (z <= p.max_ray_m)
    keep &= np.abs(pts[:, 2] - p.min_height_m) <= p.floor_tolerance_m
    cells = np.floor(pts[keep, :2] / p.resolution_m).astype(np.int64)
    return {(int(i), int(j)) for i, j in cells}


def trace_ray(c0: tuple[float, float], end_cell: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells from the camera (in cell units) toward the centre of ``end_cell``, one
    sample per cell step along the major axis, the end excluded."""
    ex, ey = end_cell[0] + 0.5, end_cell[1] + 0.5
    dx, dy = ex - c0[0], ey - c0[1]
    n = int(max(abs(dx), abs(dy)))
    return [(math.floor(c0[0] + dx * k / n), math.floor(c0[1] + dy * k / n)) for k in range(n)]


class NaiveMapper:
    """The whole per-frame job (visible set + occupancy) done plainly; benchmark baseline."""

    def __init__(self, p: MapperParams):
        self.p = p
        self.log_odds: dict[tuple[int, int], float] = {}

    def process(self, depth, K, T, saliency) -> dict:
        p = self.p
        vis = visible_cells(depth, K, T, saliency, p)
        free = floor_cells(depth, K, T, p)
        cam = (T[0, 3] / p.resolution_m, T[1, 3] / p.resolution_m)
        ends = sorted(vis)
        if len(ends) > p.max_rays > 0:
            ends = [ends[k] for k in np.linspace(0, len(ends) - 1, p.max_rays).astype(int)]
        for e in ends[: p.max_rays]:
            for c in trace_ray(cam, e):
                if c in vis:
                    break
                free.add(c)
        for c in free - vis.keys():
            self._add(c, p.log_odds_miss)
        for c in vis:
            self._add(c, p.log_odds_hit)
        return vis

    def _add(self, c, d):
        p = self.p
        self.log_odds[c] = min(p.log_odds_max, max(p.log_odds_min, self.log_odds.get(c, 0.0) + d))
