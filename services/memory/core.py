"""TBRS working-memory model of the operator's attentiveness (paper Sec. III-C).

Pure numpy; no middleware. The paper's update, per 0.1 s step ``step_s``:

    eq. (3)  r = s / sum_{S_v} s                       attention rate, visible cells
    eq. (4)  m' = m + r c (1 - m)                      encoding, visible cells
    eq. (5)  m' = (1 - D) m                            decay, every other cell

with c = 50 and D = 0.04. No memory refreshing (the paper's conservative choice).

Frame-rate independence (documented in docs/mapping-memory.md)
    Eq. (4) is ``1 - m' = (1 - m)(1 - r c)``; since ``r c`` can exceed 1 we use
    ``a = min(1, r c)`` so values stay in [0, 1]. For an update interval ``dt``
    the exactly equivalent exponential forms are

        encoding  1 - m' = (1 - m) (1 - a) ** (dt / step_s)
        decay         m' = m (1 - D) ** (dt / step_s)

    At ``dt = step_s`` they are the paper's equations; for any split of an
    interval into sub-steps (with the same visible set and saliency) they
    compose to the same result, so 10 Hz and 30 Hz updates of the same scene
    give the same map. ``a = 1`` means "fully attended at once" (m' = 1).

    If the visible saliency sums to zero, r is defined as 0: visible cells keep
    their value (eq. 4 with r = 0), the others decay.

    Encoding over one interval is capped at ``max_encode_dt_s`` so a single frame
    after a pause cannot encode the whole pause; decay always uses the full
    elapsed time (forgetting does not stop while frames are missing).

Lazy decay
    Each cell stores its value ``m_u`` and last-update time ``t_u``; its value at
    map time ``t`` is ``m_u (1 - D) ** ((t - t_u) / step_s)``. An update touches
    only the visible cells (first bringing each to the previous map time, then
    encoding), so its cost depends on the visible set, not on the explored area.
    Because the decay factors multiply, this equals eager decay of every cell at
    every update (``EagerMemory`` in ``reference.py``, the reference and the baseline).

Map time is the stamp of the last update (source clock). Values are always
reported at map time.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from common.params import NON_NEGATIVE, POSITIVE, UNIT, Int, Num, OneOf, Params, param
from common.tilegrid import MapWindow, TileGrid, window_to_cells

SNAPSHOT_FORMAT = "ame-attentiveness-snapshot"
SNAPSHOT_VERSION = 1
_NEVER = -1e30  # t_u of a never-written cell (m = 0): finite even as float32 elapsed time


class StaleUpdateError(ValueError):
    """An update stamped before the map's current time."""


class SnapshotError(ValueError):
    """A snapshot file that cannot be used (corrupt, incompatible)."""


@dataclass(frozen=True)
class MemoryParams(Params):
    """The memory's parameters; ``MemoryConfig`` (services/memory/config.py) is this plus
    the node's own."""

    SECTION: ClassVar[str] = "memory"
    encoding_scale: float = param(50.0, NON_NEGATIVE)  # c (paper: 50), per step_s
    decay_rate: float = param(0.04, UNIT)  # D (paper: 0.04), per step_s
    step_s: float = param(0.1, POSITIVE)  # the paper's step (10 Hz)
    max_encode_dt_s: float = param(0.5, POSITIVE)  # cap on one update's encoding interval
    resolution_m: float = param(0.02, Num(0.002, 1.0))  # beta; VisibleCells of another are rejected
    max_cells_per_update: int = param(4_000_000, Int(1, 2**31))
    max_extent_m: float = param(2000.0, POSITIVE)  # largest side of the explored area
    window_m: float = param(8.0, POSITIVE)  # side of the published window
    clock_jump_back_s: float = param(1.0, POSITIVE)  # a stamp this far before map time
    # = source clock reset (rebase)
    position_source: str = param("auto", OneOf(("auto", "visible", "odom")))
    # robot position: camera_xy, odom, auto

    @property
    def log_keep(self) -> float:
        """ln(1 - D) per second (``-inf`` when D = 1): eq. (5)'s decay over ``dt`` seconds
        is ``exp(log_keep * dt)``. The one place the fast core takes it from."""
        if self.decay_rate >= 1.0:
            return -math.inf
        return math.log1p(-self.decay_rate) / self.step_s


def check_update(cells, saliency, params: MemoryParams) -> tuple[np.ndarray, np.ndarray]:
    """Validate one visible set; returns ``(cells int32/int64 (N,2), saliency float64 (N,))``."""
    cells = np.asarray(cells)
    saliency = np.asarray(saliency)
    if cells.size == 0 and saliency.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.float64)
    if cells.ndim != 2 or cells.shape[1] != 2:
        raise ValueError(f"cells must have shape (N, 2) (got {cells.shape})")
    if not np.issubdtype(cells.dtype, np.integer):
        raise ValueError(f"cells must be integers (got {cells.dtype})")
    if saliency.ndim != 1 or len(saliency) != len(cells):
        raise ValueError(f"saliency must have shape ({len(cells)},) (got {saliency.shape})")
    if len(cells) > params.max_cells_per_update:
        raise ValueError(
            f"{len(cells)} cells exceed max_cells_per_update {params.max_cells_per_update}"
        )
    if len(cells) and not np.issubdtype(saliency.dtype, np.number):
        raise ValueError(f"saliency must be numeric (got {saliency.dtype})")
    s = saliency.astype(np.float64, copy=False)
    if len(s):
        lo, hi = float(s.min()), float(s.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("saliency contains NaN or inf")
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"saliency must be in [0, 1] (got range [{lo}, {hi}])")
    if cells.dtype != np.int32:
        cells = cells.astype(np.int64, copy=False)
    return cells, s


def attention_rate(saliency: np.ndarray) -> np.ndarray:
    """Eq. (3): saliency normalised over the visible set (all 0 if it sums to 0)."""
    s = np.asarray(saliency, dtype=np.float64)
    total = float(s.sum())
    if total <= 0.0:
        return np.zeros_like(s)
    return s / total


def encode(m: np.ndarray, rate: np.ndarray, c: float, steps: float) -> np.ndarray:
    """Eq. (4) over ``steps`` paper steps: ``1 - (1 - m)(1 - min(1, r c))**steps``."""
    a = np.minimum(1.0, rate * c)
    if steps == 1.0:
        keep = 1.0 - a
    else:
        with np.errstate(divide="ignore"):
            keep = np.exp(np.log1p(-a) * steps)
    return np.clip(1.0 - (1.0 - m) * keep, 0.0, 1.0)


def decay(m: np.ndarray, D: float, steps) -> np.ndarray:
    """Eq. (5) over ``steps`` paper steps: ``m (1 - D)**steps``."""
    if D >= 1.0:
        return np.where(np.asarray(steps) > 0, 0.0, m)
    return m * np.exp(math.log1p(-D) * np.asarray(steps, dtype=np.float64))


class AttentivenessMemory:
    """Unbounded attentiveness map with lazy decay over sparse tiles."""

    def __init__(self, params: MemoryParams | None = None, tile_shift: int = 5):
        self.p = params or MemoryParams()
        max_tiles = int(self.p.max_extent_m / (self.p.resolution_m * (1 << tile_shift))) + 1
        self.grid = TileGrid(
            {"m": (np.dtype(np.float32), 0.0), "t": (np.dtype(np.float64), _NEVER)},
            tile_shift=tile_shift,
            max_dir_side=max_tiles,
        )
        self.t_map: float | None = None
        self.n_updates = 0

    # ------------------------------------------------------------------ update

    def update(self, t: float, cells, saliency) -> int:
        """Apply one visible set stamped ``t``; returns the number of cells encoded.

        Raises ``ValueError`` (``StaleUpdateError`` for ``t`` before map time)
        before touching anything, so a bad update never alters the map.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"stamp must be finite (got {t})")
        if self.t_map is not None and t < self.t_map:
            raise StaleUpdateError(f"stamp {t:.6f} is before map time {self.t_map:.6f}")
        cells, s = check_update(cells, saliency, self.p)
        dt = self.p.step_s if self.t_map is None else t - self.t_map
        t_prev = t - dt
        if len(cells):
            flat = self.grid.lookup(cells[:, 0], cells[:, 1], create=True)
            fm, ft = self.grid.flat("m"), self.grid.flat("t")
            fm[flat] = self._visible_values(fm[flat], ft[flat], t_prev, dt, s)
            ft[flat] = t
        self.t_map = t
        self.n_updates += 1
        return len(cells)

    def _visible_values(self, m, tu, t_prev: float, dt: float, s) -> np.ndarray:
        """Eq. (5) from each cell's last update to ``t_prev``, then eq. (4) over ``dt``;
        the same arithmetic as :func:`decay` and :func:`encode`, fused for speed."""
        p = self.p
        if p.decay_rate >= 1.0:
            m = np.where(t_prev > tu, 0.0, m).astype(np.float32)
        elif p.decay_rate > 0.0:
            factor = (t_prev - tu) * p.log_keep  # float64
            m = m * np.exp(factor.astype(np.float32))
        steps = min(dt, p.max_encode_dt_s) / p.step_s
        total = float(s.sum())
        if steps <= 0.0 or total <= 0.0 or p.encoding_scale == 0.0:
            return m  # r = 0: unchanged (eq. 4)
        a = s * (p.encoding_scale / total)  # r c, eq. (3) folded in
        np.minimum(a, 1.0, out=a)
        with np.errstate(divide="ignore"):  # a = 1: log 0 = -inf -> keep 0
            keep = np.exp(np.log1p(-a) * steps)
        return 1.0 - (1.0 - m) * keep

    def rebase_time(self, t_new: float) -> None:
        """Shift every stored time so that map time becomes ``t_new`` (source clock
        reset). O(explored area); meant for rare events."""
        if self.t_map is None:
            return
        delta = float(t_new) - self.t_map
        ft = self.grid.pool("t")
        written = ft > _NEVER / 2
        ft[written] += delta
        self.t_map = float(t_new)

    # ------------------------------------------------------------------ queries

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        r = self.p.resolution_m
        return int(math.floor(x / r)), int(math.floor(y / r))

    def values_at_cells(self, i, j) -> np.ndarray:
        """Attentiveness (float64) of cells at map time; 0 for never-seen cells."""
        flat = self.grid.lookup(np.asarray(i), np.asarray(j), create=False)
        out = np.zeros(flat.shape, dtype=np.float64)
        ok = flat >= 0
        if ok.any() and self.t_map is not None:
            m = self.grid.flat("m")[flat[ok]].astype(np.float64)
            elapsed = self.t_map - self.grid.flat("t")[flat[ok]].astype(np.float64)
            if self.p.decay_rate >= 1.0:
                out[ok] = np.where(elapsed > 0, 0.0, m)
            else:
                out[ok] = m * np.exp(self.p.log_keep * elapsed)
        return out

    def value_at(self, x: float, y: float) -> float:
        i, j = self.cell_of(x, y)
        return float(self.values_at_cells([i], [j])[0])

    def window_cells(self, i0: int, j0: int, i1: int, j1: int) -> np.ndarray:
        """Dense float32 ``(j1-j0, i1-i0)`` map of cells ``[i0,i1) x [j0,j1)``."""
        pool_m, pool_t = self.grid.pool("m"), self.grid.pool("t")
        t_map = self.t_map if self.t_map is not None else 0.0
        log_keep = np.float32(self.p.log_keep)

        def values(tids):
            m = pool_m[tids]
            if self.p.decay_rate == 0.0:
                return m
            elapsed = (t_map - pool_t[tids]).astype(np.float32)  # >= 0; never-seen: inf
            if self.p.decay_rate >= 1.0:  # -inf * 0 would be NaN at map time
                return np.where(elapsed > 0, np.float32(0.0), m)
            elapsed *= log_keep
            np.exp(elapsed, out=elapsed)
            elapsed *= m
            return elapsed

        # m in [0, 1] times a factor in [0, 1]: no clipping needed
        return self.grid.dense(i0, j0, i1, j1, 0.0, np.float32, values)

    def window(self, x0: float, y0: float, x1: float, y1: float) -> MapWindow:
        """Map of the cells overlapping ``[x0,x1] x [y0,y1]`` at map time."""
        i0, j0, i1, j1 = window_to_cells(x0, y0, x1, y1, self.p.resolution_m)
        r = self.p.resolution_m
        return MapWindow(self.window_cells(i0, j0, i1, j1), (i0 * r, j0 * r), r)

    def bounds_cells(self):
        """Cell bounds ``(i0, j0, i1, j1)`` of the explored tiles, or None."""
        return self.grid.bounds()

    @property
    def n_tiles(self) -> int:
        return self.grid.n_tiles

    # ------------------------------------------------------------------ snapshot

    def export_state(self) -> dict[str, np.ndarray]:
        """Copies of everything a snapshot holds (cheap enough to take under a lock)."""
        state = self.grid.export()
        state["meta"] = np.array(
            [
                SNAPSHOT_VERSION,
                self.p.resolution_m,
                self.grid.shift,
                np.nan if self.t_map is None else self.t_map,
            ],
            dtype=np.float64,
        )
        state["format"] = np.array(SNAPSHOT_FORMAT)
        return state

    def save_snapshot(self, path: str) -> None:
        write_snapshot(path, self.export_state())

    def load_snapshot(self, path: str) -> None:
        """Replace the map by a snapshot; ``SnapshotError`` leaves the map untouched."""
        try:
            with np.load(path, allow_pickle=False) as z:
                fmt = str(z["format"])
                meta = z["meta"]
                keys = z["tile_keys"]
                m = z["field_m"]
                t = z["field_t"]
        except FileNotFoundError:
            raise
        except Exception as e:  # zip, header, missing-entry and dtype errors alike
            raise SnapshotError(f"{path}: unreadable snapshot ({type(e).__name__}: {e})") from e
        if fmt != SNAPSHOT_FORMAT or meta.shape != (4,):
            raise SnapshotError(f"{path}: not an attentiveness snapshot")
        if int(meta[0]) != SNAPSHOT_VERSION:
            raise SnapshotError(
                f"{path}: snapshot version {meta[0]:g}, expected {SNAPSHOT_VERSION}"
            )
        if abs(meta[1] - self.p.resolution_m) > 1e-12 or int(meta[2]) != self.grid.shift:
            raise SnapshotError(
                f"{path}: resolution {meta[1]:g} m / tile shift {meta[2]:g} "
                f"do not match {self.p.resolution_m:g} m / {self.grid.shift}"
            )
        if m.dtype != np.float32 or t.dtype != np.float64:
            raise SnapshotError(f"{path}: wrong field dtypes {m.dtype}, {t.dtype}")
        if m.size and (not np.isfinite(m).all() or m.min() < 0 or m.max() > 1):
            raise SnapshotError(f"{path}: attentiveness values outside [0, 1]")
        t_map = None if math.isnan(meta[3]) else float(meta[3])
        if t.size and (np.isnan(t).any() or (t_map is not None and t.max() > t_map)):
            raise SnapshotError(f"{path}: update times inconsistent with map time")
        try:
            self.grid.load(keys, {"m": m, "t": t})
        except ValueError as e:
            raise SnapshotError(f"{path}: {e}") from e
        self.t_map = t_map


def write_snapshot(path: str, state: dict[str, np.ndarray]) -> None:
    """Write an exported state atomically: temporary file in the same folder,
    fsync, then rename over ``path`` (a reader sees the old or the new file)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".snapshot-", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            # allow_pickle named (its default) so that mypy does not match **state to it
            np.savez(f, allow_pickle=True, **state)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


@dataclass(frozen=True)
class VisibleOutcome:
    """What one VisibleCells did to the memory, for the caller to count and log.

    ``result`` is "updated", "stale" (stamped before map time: dropped) or
    "rejected" (bad input: dropped, ``error`` says why). ``clock_reset`` is the
    map time the step rebased from when the stamp jumped back by more than
    ``clock_jump_back_s`` (then the update was applied after the rebase).
    """

    result: str
    error: str = ""
    clock_reset: float | None = None


class MemoryStep:
    """The memory service's behaviour, transport-free: the node and the lockstep study
    both feed it VisibleCells and odometry and ask it for the window to publish.

    Decisions it makes: reject VisibleCells of another resolution; rebase map time
    when the source clock jumps back (``clock_jump_back_s``); drop out-of-order
    updates as stale; which robot position centres the published window
    (``position_source``). Not thread-safe: the caller serialises calls.
    """

    def __init__(self, params: MemoryParams | None = None):
        self.p = params or MemoryParams()
        self.mem = AttentivenessMemory(self.p)
        self.robot_xy: tuple[float, float] | None = None
        self.odom_xy: tuple[float, float] | None = None

    def visible(
        self, stamp: float, cells, saliency, resolution_m: float, camera_xy=None
    ) -> VisibleOutcome:
        """One VisibleCells message (already decoded)."""
        p = self.p
        if abs(resolution_m - p.resolution_m) > 1e-9:
            return VisibleOutcome(
                "rejected", f"resolution {resolution_m} m, expected {p.resolution_m} m"
            )
        reset = None
        t_map = self.mem.t_map
        if t_map is not None and stamp < t_map - p.clock_jump_back_s:
            reset = t_map
            self.mem.rebase_time(stamp - p.step_s)
        try:
            self.mem.update(stamp, cells, saliency)
        except StaleUpdateError as exc:
            return VisibleOutcome("stale", str(exc), reset)
        except ValueError as exc:
            return VisibleOutcome("rejected", str(exc), reset)
        if camera_xy is not None and p.position_source in ("auto", "visible"):
            self.robot_xy = (float(camera_xy[0]), float(camera_xy[1]))
        elif p.position_source in ("auto", "odom") and self.odom_xy is not None:
            self.robot_xy = self.odom_xy
        return VisibleOutcome("updated", clock_reset=reset)

    def odometry(self, position_xy) -> None:
        """The robot's odometry position (used as ``position_source`` says)."""
        xy = (float(position_xy[0]), float(position_xy[1]))
        self.odom_xy = xy
        if self.p.position_source == "odom":
            self.robot_xy = xy

    def window(self) -> tuple[float, MapWindow] | None:
        """``(map time, window)`` to publish, or None (nothing yet)."""
        if self.mem.t_map is None or self.robot_xy is None:
            return None
        x, y = self.robot_xy
        half = self.p.window_m / 2
        return self.mem.t_map, self.mem.window(x - half, y - half, x + half, y + half)
