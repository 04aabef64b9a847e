"""Mapping module (paper Sec. III-B): visible cells with saliency, and occupancy.

Pure numpy/OpenCV; no middleware. Pieces, each usable on its own:

* :class:`OdometryBuffer` - pose of the camera at a frame's stamp from odometry
  (linear position, slerp orientation) composed with the base->camera extrinsic;
  ``None`` when the odometry around the stamp has a gap above the limit.
* :class:`SeqJoiner` - pairs frames and saliency maps by ``seq`` in a small
  bounded buffer; entries older than the timeout are dropped, never guessed.
* :class:`Reprojector` - eq. (2) for every valid depth pixel, the height filter,
  the minimum saliency per cell of resolution beta, and the cells touched for
  the occupancy update (floor points and rays free, obstacle points occupied).
* :class:`OccupancyMap` - log-odds occupancy on sparse tiles, rendered as the
  -1 / 0 / 100 grid of ``OccupancyGrid``.

Height filter (documented in docs/mapping-memory.md). With ``g = min_height_m``
(the ground plane) and ``tol = floor_tolerance_m``:

    z_w <  g - tol            discarded (below the ground: holes, noise)
    g - tol <= z_w <= g + tol floor: not visible, marks its cell free
    g + tol <  z_w <= max_h   obstacle: visible with its saliency, cell occupied
    z_w >  max_h              discarded (above the robot)

The tolerance absorbs depth noise and pose error at the floor (a few cm for an
L515 at a few metres); obstacles lower than it are not seen.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

from common.geometry import check_transform, quat_to_matrix, slerp  # noqa: F401 (slerp: tests)
from common.params import NON_NEGATIVE, POSITIVE, Int, Num, OneOf, Params, finite_number, param
from common.tilegrid import TileGrid, window_to_cells


def _base_T_camera() -> list[float]:
    return [0.0, 0.0, 1.0, 0.08, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0]


@dataclass(frozen=True)
class MapperParams(Params):
    """The mapper's parameters; ``MapperConfig`` (services/mapper/config.py) is this plus
    the node's own."""

    SECTION: ClassVar[str] = "mapper"
    resolution_m: float = param(0.02, Num(0.002, 1.0))  # beta (paper: 2 cm)
    min_height_m: float = param(0.0, Num())  # ground plane height, world frame
    floor_tolerance_m: float = param(0.03, NON_NEGATIVE)  # +- band around it counted as floor
    max_height_m: float = param(1.2, Num())  # robot height: points above discarded
    min_range_m: float = param(0.05, POSITIVE)  # depth below this is no return
    max_ray_m: float = param(9.0, POSITIVE)  # depth beyond this is ignored
    max_rays: int = param(256, Int(0, 100_000))  # free-space rays traced per frame
    log_odds_hit: float = param(0.85, Num())
    log_odds_miss: float = param(-0.4, Num())
    log_odds_min: float = param(-2.0, Num())
    log_odds_max: float = param(3.5, Num())
    occupied_threshold: float = param(0.6, Num())  # log-odds >= this renders 100
    free_threshold: float = param(-0.4, Num())  # log-odds <= this renders 0; else -1
    base_T_camera: list[float] = param(factory=_base_T_camera)  # base->camera, row-major 4x4
    odom_gap_max_s: float = param(0.1, POSITIVE)  # larger odometry gap: no pose
    clock_jump_back_s: float = param(1.0, POSITIVE)  # a frame this far before the last
    # = clock reset (else out of order)
    occupancy_source: str = param("mapper", OneOf(("mapper", "external")))
    # external: a SLAM's map, none here
    occupancy_window_m: float = param(20.0, NON_NEGATIVE)  # published window side; 0 = whole
    max_query_cells: int = param(12_000_000, Int(1, 16_000_000))  # larger grids are refused
    max_extent_m: float = param(2000.0, POSITIVE)  # largest side of the mapped area

    def validate(self) -> None:
        self.require(
            self.max_height_m > self.min_height_m + self.floor_tolerance_m,
            "max_height_m",
            "must exceed min_height_m + floor_tolerance_m",
        )
        self.require(self.max_ray_m > self.min_range_m, "max_ray_m", "must exceed min_range_m")
        self.require(
            len(self.base_T_camera) == 16 and all(finite_number(v) for v in self.base_T_camera),
            "base_T_camera",
            "must be 16 finite numbers (row-major 4x4)",
        )
        self.require(
            self.log_odds_min < 0 < self.log_odds_max,
            "log_odds_min",
            "needs log_odds_min < 0 < log_odds_max",
        )
        self.require(
            self.log_odds_hit > 0 > self.log_odds_miss,
            "log_odds_hit",
            "needs log_odds_hit > 0 > log_odds_miss",
        )
        self.require(
            self.free_threshold < self.occupied_threshold,
            "free_threshold",
            "must be below occupied_threshold",
        )


# ---------------------------------------------------------------------- poses


def pose_matrix(position, quat_wxyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(quat_wxyz)
    T[:3, 3] = position
    return T


class OdometryBuffer:
    """Recent odometry; camera pose at any stamp that the samples bracket.

    A stamp is resolved when two samples ``a <= t <= b`` with ``b - a <=
    max_gap_s`` bracket it (position linear, orientation slerp), or when it lies
    within ``max_gap_s`` after the newest sample (extrapolated with that
    sample's world-frame linear velocity and yaw rate). Otherwise ``None``.
    """

    def __init__(self, base_T_camera, max_gap_s: float, capacity: int = 256):
        self.base_T_camera = check_transform(base_T_camera)
        self.max_gap_s = float(max_gap_s)
        self._buf: deque = deque(maxlen=capacity)

    def add(
        self, stamp, position, orientation, linear_velocity=(0, 0, 0), angular_velocity=(0, 0, 0)
    ) -> None:
        stamp = float(stamp)
        if self._buf and stamp <= self._buf[-1][0]:
            if stamp == self._buf[-1][0]:
                return
            # out of order: keep the buffer sorted (rare, small buffer)
            items = [s for s in self._buf if s[0] != stamp]
            items.append((stamp, position, orientation, linear_velocity, angular_velocity))
            items.sort(key=lambda s: s[0])
            self._buf = deque(items, maxlen=self._buf.maxlen)
            return
        self._buf.append(
            (
                stamp,
                np.asarray(position, float),
                np.asarray(orientation, float),
                np.asarray(linear_velocity, float),
                np.asarray(angular_velocity, float),
            )
        )

    def __len__(self) -> int:
        return len(self._buf)

    def base_pose_at(self, t: float) -> np.ndarray | None:
        buf = self._buf
        if not buf or t < buf[0][0]:
            return None
        last = buf[-1]
        if t >= last[0]:
            dt = t - last[0]
            if dt > self.max_gap_s:
                return None
            p = np.asarray(last[1], float) + np.asarray(last[3], float) * dt
            yaw = float(np.asarray(last[4], float)[2]) * dt
            dq = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))  # world-frame yaw
            q = _quat_mul(dq, last[2])
            return pose_matrix(p, q)
        stamps = [s[0] for s in buf]
        k = int(np.searchsorted(stamps, t, side="right"))  # stamps[k-1] <= t < stamps[k]
        a, b = buf[k - 1], buf[k]
        if b[0] - a[0] > self.max_gap_s:
            return None
        w = (t - a[0]) / (b[0] - a[0])
        p = (1 - w) * np.asarray(a[1], float) + w * np.asarray(b[1], float)
        return pose_matrix(p, slerp(a[2], b[2], w))

    def camera_pose_at(self, t: float) -> np.ndarray | None:
        T = self.base_pose_at(t)
        return None if T is None else T @ self.base_T_camera


def _quat_mul(a, b) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = np.asarray(b, float)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


# ---------------------------------------------------------------------- joining


class SeqJoiner:
    """Pair items from two streams by ``seq`` within ``timeout_s`` (caller's clock).

    At most ``capacity`` unmatched items are held per side; the oldest is evicted
    first. :meth:`expire` returns what timed out, so the caller can count it.
    """

    def __init__(self, capacity: int, timeout_s: float):
        if capacity < 1 or not timeout_s > 0:
            raise ValueError(
                f"SeqJoiner needs capacity >= 1 and timeout_s > 0 (got {capacity}, {timeout_s})"
            )
        self.capacity = int(capacity)
        self.timeout_s = float(timeout_s)
        self._side: tuple[OrderedDict, OrderedDict] = (OrderedDict(), OrderedDict())
        self.evicted = 0

    def add_frame(self, seq: int, item, now: float):
        """Returns ``(frame, saliency)`` if the matching saliency is waiting."""
        return self._add(0, seq, item, now)

    def add_saliency(self, seq: int, item, now: float):
        """Returns ``(frame, saliency)`` if the matching frame is waiting."""
        return self._add(1, seq, item, now)

    def _add(self, side: int, seq: int, item, now: float):
        other = self._side[1 - side]
        if seq in other:
            match, _ = other.pop(seq)
            return (item, match) if side == 0 else (match, item)
        mine = self._side[side]
        mine[seq] = (item, now)
        mine.move_to_end(seq)
        while len(mine) > self.capacity:
            mine.popitem(last=False)
            self.evicted += 1
        return None

    def expire(self, now: float) -> tuple[list[int], list[int]]:
        """Drop entries waiting longer than the timeout: ``(frame_seqs, saliency_seqs)``."""
        out: tuple[list[int], list[int]] = ([], [])
        for side in (0, 1):
            d = self._side[side]
            for seq in [s for s, (_, t) in d.items() if now - t > self.timeout_s]:
                del d[seq]
                out[side].append(seq)
        return out

    def pending(self) -> tuple[int, int]:
        return len(self._side[0]), len(self._side[1])


# ---------------------------------------------------------------------- reprojection


@dataclass
class Projection:
    """Result of one frame: the visible set and the occupancy evidence."""

    cells: np.ndarray  # int32 (N, 2) global (i, j) of visible (obstacle) cells
    saliency: np.ndarray  # float32 (N,) minimum saliency of each cell
    camera_xy: tuple[float, float]
    touched: np.ndarray  # int64 (M, 2) cells with occupancy evidence
    occupied: np.ndarray  # bool (M,) True: hit, False: free
    n_obstacle_points: int = 0
    n_floor_points: int = 0


def check_intrinsics(K) -> tuple[float, float, float, float]:
    if len(K) != 4:
        raise ValueError(f"K must be (fx, fy, cx, cy) (got {K!r})")
    fx, fy, cx, cy = (float(v) for v in K)
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise ValueError(f"K must be finite with fx, fy > 0 (got {K!r})")
    return fx, fy, cx, cy


class Reprojector:
    """Eq. (2), the height filter and the minimum-per-cell rule, vectorised.

    Keeps scratch buffers between frames (sized for the camera's reach), so
    a frame costs a fixed number of passes over its pixels.
    """

    def __init__(self, params: MapperParams):
        self.p = params
        self._cam_key: tuple[int, int, tuple[float, ...]] | None = None
        self._au: np.ndarray | None = None  # per-column (u - cx) / fx, set by _prepare
        self._bv: np.ndarray | None = None  # per-row (v - cy) / fy, set by _prepare
        self._buf: tuple[np.ndarray, ...] = ()
        self._reach = 0
        self._side = 0
        self._min = np.zeros(0, np.float32)
        self._state = np.zeros(0, np.int8)

    def _prepare(self, H: int, W: int, K) -> None:
        key = (H, W, K)
        if key == self._cam_key:
            return
        fx, fy, cx, cy = check_intrinsics(K)
        self._au = ((np.arange(W, dtype=np.float64) - cx) / fx).astype(np.float32)
        self._bv = ((np.arange(H, dtype=np.float64) - cy) / fy).astype(np.float32)
        self._buf = (np.empty((H, W), np.float32), np.empty((H, W), np.float32))
        ratio = math.sqrt(
            1 + float(np.abs(self._au).max()) ** 2 + float(np.abs(self._bv).max()) ** 2
        )
        self._reach = int(math.ceil(self.p.max_ray_m * ratio / self.p.resolution_m)) + 2
        self._side = 2 * self._reach + 1
        n = self._side * self._side
        self._min = np.full(n, np.inf, np.float32)
        self._state = np.zeros(n, np.int8)
        self._cam_key = key

    def project(self, depth: np.ndarray, K, T_world_camera, saliency: np.ndarray) -> Projection:
        """Reproject one frame. ``ValueError`` on malformed input."""
        depth = np.asarray(depth)
        if depth.ndim != 2 or depth.size == 0 or depth.dtype.kind != "f":
            raise ValueError(
                f"depth must be a non-empty float HxW image (got {depth.dtype} {depth.shape})"
            )
        H, W = depth.shape
        T = check_transform(T_world_camera)
        sal = self._saliency_on_depth(saliency, H, W)
        self._prepare(H, W, tuple(float(v) for v in K))
        p, res = self.p, self.p.resolution_m
        z = np.ascontiguousarray(depth, dtype=np.float32)
        R, t = T[:3, :3], T[:3, 3]
        inv = 1.0 / res
        ic, jc = math.floor(t[0] * inv), math.floor(t[1] * inv)
        off_i, off_j = ic - self._reach, jc - self._reach

        # eq. (2): world = R diag(z/fx, z/fy, z) [u-cx, v-cy, 1] + t, per axis k:
        # X_k = z * (R_k0 au[u] + R_k1 bv[v] + R_k2) + t_k  (separable in u and v)
        def axis(k, scale, shift, out):
            a = (R[k, 0] * scale) * self._au
            b = (R[k, 1] * scale) * self._bv + R[k, 2] * scale
            np.add(b[:, None], a[None, :], out=out)
            out *= z
            out += np.float32(shift)
            return out

        zw = axis(2, 1.0, t[2], self._buf[0])
        valid = (z >= p.min_range_m) & (z <= p.max_ray_m)  # NaN/inf/0 fail here
        g, tol = p.min_height_m, p.floor_tolerance_m
        obst = valid & (zw > g + tol) & (zw <= p.max_height_m)
        floor = valid & (zw >= g - tol) & (zw <= g + tol)
        del zw, valid
        oi = np.flatnonzero(obst)
        fi = np.flatnonzero(floor)
        del obst, floor
        sel = np.concatenate([oi, fi])
        # x and y in cell units, taken at the kept points only
        zs = z.ravel()[sel]
        li = self._at(R, 0, inv, t[0] * inv - off_i, sel, zs)
        lj = self._at(R, 1, inv, t[1] * inv - off_j, sel, zs)
        # compact local frame: bounding box of the points and the camera, so the
        # scratch buffers touched stay small (cache) whatever the camera's reach
        cam_i, cam_j = t[0] * inv - off_i, t[1] * inv - off_j
        lo_i, lo_j = self._reach, self._reach
        hi_i, hi_j = self._reach, self._reach
        if len(sel):
            lo_i = min(lo_i, max(int(li.min()), 0))
            lo_j = min(lo_j, max(int(lj.min()), 0))
            hi_i = max(hi_i, min(int(li.max()), self._side - 1))
            hi_j = max(hi_j, min(int(lj.max()), self._side - 1))
        w, h = hi_i - lo_i + 1, hi_j - lo_j + 1
        keys = self._keys(li, lj, lo_i, lo_j, w, h)
        ko, kf = keys[: len(oi)], keys[len(oi) :]

        # minimum saliency per cell (eq. text after (2)); one survivor per distinct key
        so = sal.ravel()[oi]
        np.minimum.at(self._min, ko, so)
        box = self._min[: w * h]
        vis_keys = np.flatnonzero(box < np.inf)  # the box is small: a scan is cheap
        vis_sal = box[vis_keys]
        box[vis_keys] = np.inf

        # occupancy evidence: free along rays and at floor points, occupied at hits
        state = self._state[: w * h]
        state[vis_keys] = 2
        rays = self._ray_keys(vis_keys, cam_i - lo_i, cam_j - lo_j, w, h, state)
        state[kf] = 1
        state[rays] = 1
        state[vis_keys] = 2
        touched = np.flatnonzero(state)
        occupied = state[touched] == 2
        state[touched] = 0

        cells = np.empty((len(vis_keys), 2), np.int32)
        qj, qi = np.divmod(vis_keys, w)
        cells[:, 0] = qi + (lo_i + off_i)
        cells[:, 1] = qj + (lo_j + off_j)
        tc = np.empty((len(touched), 2), np.int64)
        qj, qi = np.divmod(touched, w)
        tc[:, 0] = qi + (lo_i + off_i)
        tc[:, 1] = qj + (lo_j + off_j)
        return Projection(
            cells,
            vis_sal.astype(np.float32),
            (float(t[0]), float(t[1])),
            tc,
            occupied,
            len(oi),
            len(fi),
        )

    def _at(self, R, k: int, scale: float, shift: float, sel: np.ndarray, zs: np.ndarray):
        """Axis ``k`` of eq. (2), scaled, at the selected pixels only."""
        a = (R[k, 0] * scale) * self._au
        b = (R[k, 1] * scale) * self._bv + R[k, 2] * scale
        buf = self._buf[1]
        np.add(b[:, None], a[None, :], out=buf)
        out = buf.ravel()[sel]
        out *= zs
        out += np.float32(shift)
        return out

    @staticmethod
    def _keys(li: np.ndarray, lj: np.ndarray, lo_i: int, lo_j: int, w: int, h: int):
        """int32 keys ``row * w + col`` of float local coordinates in the w x h box
        at ``(lo_i, lo_j)``; the box contains them by construction."""
        keys = lj.astype(np.int32)
        keys -= lo_j
        keys *= w
        keys += li.astype(np.int32)
        keys -= lo_i
        return keys

    def _ray_keys(
        self, end_keys: np.ndarray, ci: float, cj: float, w: int, h: int, state: np.ndarray
    ) -> np.ndarray:
        """Local keys of the cells crossed by rays from the camera to up to
        ``max_rays`` endpoint cells, one sample per cell step. A ray stops at the
        first cell occupied in this frame (``state == 2``), so rays to points seen
        over a low obstacle do not clear the cells behind its face."""
        n = len(end_keys)
        if n == 0 or self.p.max_rays == 0:
            return np.zeros(0, np.int32)
        if n > self.p.max_rays:
            end_keys = end_keys[np.linspace(0, n - 1, self.p.max_rays).astype(np.int64)]
        ej, ei = np.divmod(end_keys, w)
        di = ei.astype(np.float32) + np.float32(0.5 - ci)
        dj = ej.astype(np.float32) + np.float32(0.5 - cj)
        steps = np.maximum(np.abs(di), np.abs(dj)).astype(np.int32)
        ok = steps > 0
        di, dj, steps = di[ok] / steps[ok], dj[ok] / steps[ok], steps[ok]
        total = int(steps.sum())
        if total == 0:
            return np.zeros(0, np.int32)
        first = np.cumsum(steps) - steps
        k = np.arange(total, dtype=np.float32)
        k -= np.repeat(first.astype(np.float32), steps)  # sample index along its ray
        ri = np.repeat(di, steps)
        ri *= k
        ri += np.float32(ci)
        rj = np.repeat(dj, steps)
        rj *= k
        rj += np.float32(cj)
        rk = self._keys(ri, rj, 0, 0, w, h)
        hit = state[rk] == 2
        seen = np.cumsum(hit, dtype=np.int32)
        before = seen[first] - hit[first]  # hits before each ray starts
        free = seen == np.repeat(before, steps)  # no hit yet along this ray
        return rk[free]

    @staticmethod
    def _saliency_on_depth(saliency, H: int, W: int) -> np.ndarray:
        s = np.asarray(saliency)
        if s.ndim != 2 or s.size == 0 or s.dtype.kind != "f":
            raise ValueError(
                f"saliency must be a non-empty float HxW map (got {s.dtype} {s.shape})"
            )
        lo, hi = float(s.min()), float(s.max())
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi > 1:
            raise ValueError(f"saliency must be finite and in [0, 1] (got [{lo}, {hi}])")
        s = s.astype(np.float32, copy=False)
        if s.shape != (H, W):
            s = cv2.resize(s, (W, H), interpolation=cv2.INTER_LINEAR)
        return s


# ---------------------------------------------------------------------- occupancy


class OccupancyMap:
    """Log-odds occupancy on sparse tiles; unbounded."""

    def __init__(self, params: MapperParams, tile_shift: int = 6, max_extent_m: float = 2000.0):
        self.p = params
        side = int(max_extent_m / (params.resolution_m * (1 << tile_shift))) + 1
        self.grid = TileGrid(
            {"l": (np.dtype(np.float32), 0.0)}, tile_shift=tile_shift, max_dir_side=side
        )

    def integrate(self, cells: np.ndarray, occupied: np.ndarray) -> None:
        """One observation per cell: ``+hit`` where occupied, ``+miss`` elsewhere."""
        if len(cells) == 0:
            return
        flat = self.grid.lookup(cells[:, 0], cells[:, 1], create=True)
        fl = self.grid.flat("l")
        delta = np.where(
            occupied, np.float32(self.p.log_odds_hit), np.float32(self.p.log_odds_miss)
        )
        fl[flat] = np.clip(fl[flat] + delta, self.p.log_odds_min, self.p.log_odds_max)

    def log_odds_window(self, i0, j0, i1, j1) -> np.ndarray:
        pool = self.grid.pool("l")
        return self.grid.dense(i0, j0, i1, j1, 0.0, np.float32, lambda tids: pool[tids])

    def render(self, i0, j0, i1, j1) -> np.ndarray:
        """int8 ``(j1-j0, i1-i0)``: 100 occupied, 0 free, -1 unknown."""
        lo = self.log_odds_window(i0, j0, i1, j1)
        out = np.full(lo.shape, -1, np.int8)
        out[lo >= self.p.occupied_threshold] = 100
        out[lo <= self.p.free_threshold] = 0
        return out

    def window(self, x0, y0, x1, y1):
        """``(origin_xy, int8 grid)`` of the cells overlapping a metric window."""
        i0, j0, i1, j1 = window_to_cells(x0, y0, x1, y1, self.p.resolution_m)
        r = self.p.resolution_m
        return (i0 * r, j0 * r), self.render(i0, j0, i1, j1)

    def bounds_cells(self):
        return self.grid.bounds()


# ---------------------------------------------------------------------- the step


@dataclass(frozen=True)
class FrameOutcome:
    """What one frame (with its saliency) did, for the caller to count, log and publish.

    ``result``: "mapped" (``projection`` holds the VisibleCells to publish),
    "out_of_order" (stamped before the last mapped frame, within
    ``clock_jump_back_s``: dropped, the memory would reject it as stale),
    "no_pose" (no ``T_world_camera`` and no odometry around the stamp: dropped) or
    "rejected" (bad input, ``error`` says why). ``clock_reset_s`` is how far the
    source clock jumped back when it did by more than ``clock_jump_back_s`` (the
    frame then goes on to be mapped: a restarted simulator).
    """

    result: str
    error: str = ""
    clock_reset_s: float | None = None
    projection: Projection | None = None


@dataclass(frozen=True)
class OccupancyWindow:
    """The occupancy grid to publish: cells ``bounds`` rendered, stamped ``stamp``."""

    stamp: float
    bounds: tuple[int, int, int, int]
    data: np.ndarray | None  # None when the window exceeds max_query_cells

    @property
    def too_big(self) -> bool:
        return self.data is None


class MapperStep:
    """The mapper service's behaviour, transport-free: the node and the lockstep study
    both give it frames with their saliency (joined by seq by the caller) and odometry.

    Decisions it makes: frame ordering (an older frame is dropped unless the clock
    jumped back by more than ``clock_jump_back_s``, a reset), the camera pose from
    odometry when a frame has none, whether occupancy is built here
    (``occupancy_source``) and which occupancy window is published. Not
    thread-safe: the caller serialises calls.
    """

    def __init__(self, params: MapperParams | None = None):
        self.p = params or MapperParams()
        self.reproj = Reprojector(self.p)
        self.occ = OccupancyMap(self.p, max_extent_m=self.p.max_extent_m)
        base_T_camera = np.asarray(self.p.base_T_camera, dtype=np.float64).reshape(4, 4)
        self.odom = OdometryBuffer(base_T_camera, self.p.odom_gap_max_s)
        self.builds_occupancy = self.p.occupancy_source == "mapper"
        self.camera_xy: tuple[float, float] | None = None
        self.last_stamp = 0.0
        self.mapped_any = False

    def odometry(
        self,
        stamp: float,
        position,
        orientation,
        linear_velocity=(0, 0, 0),
        angular_velocity=(0, 0, 0),
    ) -> None:
        self.odom.add(stamp, position, orientation, linear_velocity, angular_velocity)

    def frame(
        self, stamp: float, depth: np.ndarray, K, T_world_camera, saliency: np.ndarray
    ) -> FrameOutcome:
        """Map one frame; ``T_world_camera`` None: the pose comes from odometry."""
        reset = None
        if self.mapped_any and stamp < self.last_stamp:
            if stamp >= self.last_stamp - self.p.clock_jump_back_s:
                return FrameOutcome("out_of_order")
            reset = self.last_stamp - stamp
        T = T_world_camera
        if T is None:
            T = self.odom.camera_pose_at(stamp)
            if T is None:
                return FrameOutcome(
                    "no_pose",
                    f"no odometry within {self.p.odom_gap_max_s} s of stamp {stamp:.3f}",
                    reset,
                )
        try:
            proj = self.reproj.project(depth, K, T, saliency)
        except ValueError as exc:
            return FrameOutcome("rejected", str(exc), reset)
        if self.builds_occupancy:
            self.occ.integrate(proj.touched, proj.occupied)
        self.camera_xy = proj.camera_xy
        self.last_stamp = stamp
        self.mapped_any = True
        return FrameOutcome("mapped", clock_reset_s=reset, projection=proj)

    def bounds_for(self, kind: str, window=None, point=None) -> tuple[int, int, int, int]:
        """Cell bounds of the whole map, a metric window ``(x0, y0, x1, y1)`` or a point."""
        res = self.p.resolution_m
        if kind == "whole":
            b = self.occ.bounds_cells()
            return b if b is not None else (0, 0, 1, 1)
        if kind == "window":
            x0, y0, x1, y1 = window
            return window_to_cells(x0, y0, x1, y1, res)
        i0, j0, _, _ = window_to_cells(point[0], point[1], point[0], point[1], res)
        return i0, j0, i0 + 1, j0 + 1

    def occupancy_window(self) -> OccupancyWindow | None:
        """The grid to publish: ``occupancy_window_m`` around the camera (0: the whole
        map); None before the first frame."""
        if self.camera_xy is None:
            return None
        side = self.p.occupancy_window_m
        if side > 0:
            x, y = self.camera_xy
            b = self.bounds_for("window", (x - side / 2, y - side / 2, x + side / 2, y + side / 2))
        else:
            b = self.bounds_for("whole")
        if (b[2] - b[0]) * (b[3] - b[1]) > self.p.max_query_cells:
            return OccupancyWindow(self.last_stamp, b, None)
        return OccupancyWindow(self.last_stamp, b, self.occ.render(*b))
