"""Sparse, unbounded 2-D grid made of square tiles that appear on first write.

Shared by the mapper (occupancy log-odds) and the memory (attentiveness and
last-update time). Pure numpy: no middleware, no I/O. The map-query protocol that
serves these grids over Zenoh is in ``common/mapquery.py``.

Layout
    A global cell ``(i, j)`` (``i`` along world x, ``j`` along world y, any sign)
    lives in tile ``(i >> shift, j >> shift)`` at local row ``j & (T-1)`` and
    column ``i & (T-1)``, ``T = 1 << shift``. Tiles are rows of per-field
    pools of shape ``(capacity, T, T)``, so a tile is one contiguous block and a
    cell is one flat index ``tile_id * T*T + row * T + col``.

    A small dense *directory* (int32, ``-1`` = no tile) covers the bounding box
    of the tiles seen so far, in tile units. It is a few kilobytes for a
    building (10 000 m^2 at 2 cm with T = 32 is 157 x 157 entries) and lets a
    batch of cells find its tiles with one fancy-indexing lookup, so the cost of
    a batch depends on the batch, not on how much has been explored.

Growth is amortised: pools double their capacity, the directory grows by at
least half its size in the direction it has to.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class TileGrid:
    """Sparse tiled storage for one or more per-cell fields.

    ``fields`` maps a field name to ``(dtype, fill)``; ``fill`` is the value of
    a cell that was never written (also what new tiles start with).
    """

    def __init__(
        self,
        fields: dict[str, tuple[np.dtype, float]],
        tile_shift: int = 5,
        max_dir_side: int = 65536,
    ):
        if not 2 <= int(tile_shift) <= 10:
            raise ValueError(f"tile_shift must be in [2, 10] (got {tile_shift})")
        if not fields:
            raise ValueError("TileGrid needs at least one field")
        self.shift = int(tile_shift)
        self.max_dir_side = int(max_dir_side)
        self.tile = 1 << self.shift
        self.fields = {k: (np.dtype(dt), fill) for k, (dt, fill) in fields.items()}
        self._n = 0
        cap = 16
        self._pools = {
            k: np.full((cap, self.tile, self.tile), fill, dtype=dt)
            for k, (dt, fill) in self.fields.items()
        }
        self._keys = np.zeros((cap, 2), dtype=np.int64)  # (ti, tj) of each tile id
        self._dir = np.full((0, 0), -1, dtype=np.int32)  # [tj - tj0, ti - ti0]
        self._ti0 = 0
        self._tj0 = 0

    # ------------------------------------------------------------------ sizes

    @property
    def n_tiles(self) -> int:
        return self._n

    @property
    def n_cells(self) -> int:
        """Cells held in allocated tiles (written or not)."""
        return self._n * self.tile * self.tile

    def pool(self, name: str) -> np.ndarray:
        """The live ``(n_tiles, T, T)`` array of a field (a view; valid until growth)."""
        return self._pools[name][: self._n]

    def flat(self, name: str) -> np.ndarray:
        """Flat view of a field's pool, indexed by :meth:`lookup` results."""
        return self._pools[name].reshape(-1)

    def tile_keys(self) -> np.ndarray:
        """``(n_tiles, 2)`` int64 tile coordinates ``(ti, tj)`` in tile-id order."""
        return self._keys[: self._n].copy()

    def bounds(self) -> tuple[int, int, int, int] | None:
        """Cell bounds ``(i0, j0, i1, j1)`` (exclusive ends) of all tiles, or None."""
        if self._n == 0:
            return None
        k = self._keys[: self._n]
        t = self.tile
        return (
            int(k[:, 0].min()) * t,
            int(k[:, 1].min()) * t,
            (int(k[:, 0].max()) + 1) * t,
            (int(k[:, 1].max()) + 1) * t,
        )

    # ------------------------------------------------------------------ lookup

    def lookup(self, i: np.ndarray, j: np.ndarray, create: bool) -> np.ndarray:
        """Flat indices (int64) of cells ``(i[k], j[k])`` (int32 or int64 arrays).

        With ``create`` missing tiles are allocated; without it the index of a
        cell in a missing tile is ``-1``.
        """
        i, j = _as_int(i), _as_int(j)
        if i.size == 0:
            return np.zeros(0, dtype=np.int64)
        s = self.shift
        ti = i >> s
        tj = j >> s
        if create:
            self._cover(int(ti.min()), int(tj.min()), int(ti.max()), int(tj.max()))
            tid = self._tile_ids(ti, tj)
            missing = tid < 0
            if missing.any():
                self._allocate(ti[missing].astype(np.int64), tj[missing].astype(np.int64))
                tid = self._tile_ids(ti, tj)
        else:
            nj, ni = self._dir.shape
            ri = ti - self._ti0
            rj = tj - self._tj0
            inside = (ri >= 0) & (ri < ni) & (rj >= 0) & (rj < nj)
            tid = np.full(i.shape, -1, dtype=np.int32)
            if inside.any():
                tid[inside] = self._tile_ids(ti[inside], tj[inside])
        mask = self.tile - 1
        local = j & mask
        local <<= s
        local |= i & mask
        flat = tid.astype(np.int64)
        flat <<= 2 * s
        flat += local
        if not create:
            flat[tid < 0] = -1
        return flat

    def _tile_ids(self, ti: np.ndarray, tj: np.ndarray) -> np.ndarray:
        """Directory entries of tiles inside the directory (1-D gather)."""
        nj, ni = self._dir.shape
        big = ni * nj >= 2**31
        rj = (tj - self._tj0).astype(np.int64) if big else tj - self._tj0
        rj *= ni
        rj += ti - self._ti0
        return self._dir.reshape(-1)[rj]

    def window_tiles(self, i0: int, j0: int, i1: int, j1: int):
        """Tile ids covering cells ``[i0, i1) x [j0, j1)`` (``i1 > i0``, ``j1 > j0``).

        Returns ``(tids, ti_lo, tj_lo)``: ``tids`` is an int32 array
        ``[tj - tj_lo, ti - ti_lo]`` with ``-1`` for absent tiles.
        """
        s = self.shift
        ti_lo, tj_lo = i0 >> s, j0 >> s
        ti_hi, tj_hi = (i1 - 1) >> s, (j1 - 1) >> s
        out = np.full((tj_hi - tj_lo + 1, ti_hi - ti_lo + 1), -1, dtype=np.int32)
        nj, ni = self._dir.shape
        a_i, b_i = max(ti_lo, self._ti0), min(ti_hi + 1, self._ti0 + ni)
        a_j, b_j = max(tj_lo, self._tj0), min(tj_hi + 1, self._tj0 + nj)
        if a_i < b_i and a_j < b_j:
            out[a_j - tj_lo : b_j - tj_lo, a_i - ti_lo : b_i - ti_lo] = self._dir[
                a_j - self._tj0 : b_j - self._tj0, a_i - self._ti0 : b_i - self._ti0
            ]
        return out, ti_lo, tj_lo

    def dense(self, i0: int, j0: int, i1: int, j1: int, fill, dtype, values) -> np.ndarray:
        """Dense ``(j1-j0, i1-i0)`` array (rows along y) of a window.

        ``values(tids)`` returns a ``(len(tids), T, T)`` array for the listed
        tile ids (this is where a caller applies e.g. lazy decay); cells of
        absent tiles get ``fill``.
        """
        if i1 <= i0 or j1 <= j0:
            raise ValueError(f"empty window [{i0},{i1}) x [{j0},{j1})")
        tids, ti_lo, tj_lo = self.window_tiles(i0, j0, i1, j1)
        t = self.tile
        ntj, nti = tids.shape
        blocks = np.full((ntj, nti, t, t), fill, dtype=dtype)
        present = tids >= 0
        if present.any():
            blocks[present] = values(tids[present])
        full = blocks.transpose(0, 2, 1, 3).reshape(ntj * t, nti * t)
        r0 = j0 - tj_lo * t
        c0 = i0 - ti_lo * t
        return np.ascontiguousarray(full[r0 : r0 + (j1 - j0), c0 : c0 + (i1 - i0)])

    # ------------------------------------------------------------------ state

    def export(self) -> dict[str, np.ndarray]:
        """Copies of tile keys and pools (for snapshots)."""
        out = {"tile_keys": self.tile_keys()}
        for k in self.fields:
            out["field_" + k] = self.pool(k).copy()
        return out

    def load(self, keys: np.ndarray, pools: dict[str, np.ndarray]) -> None:
        """Replace the content with tiles ``keys`` and their ``pools`` (validated)."""
        keys = np.asarray(keys)
        if keys.ndim != 2 or keys.shape[1] != 2 or not np.issubdtype(keys.dtype, np.integer):
            raise ValueError(f"tile keys must be an integer (n, 2) array (got {keys.shape})")
        n = keys.shape[0]
        if set(pools) != set(self.fields):
            raise ValueError(f"fields {sorted(pools)} do not match {sorted(self.fields)}")
        for k, p in pools.items():
            if p.shape != (n, self.tile, self.tile):
                raise ValueError(f"field {k}: shape {p.shape} != {(n, self.tile, self.tile)}")
        if n and len({(int(a), int(b)) for a, b in keys}) != n:
            raise ValueError("duplicate tile keys")
        fresh = TileGrid(dict(self.fields), self.shift, self.max_dir_side)
        if n:
            fresh._cover(
                int(keys[:, 0].min()),
                int(keys[:, 1].min()),
                int(keys[:, 0].max()),
                int(keys[:, 1].max()),
            )
            fresh._allocate(
                keys[:, 0].astype(np.int64), keys[:, 1].astype(np.int64), keep_order=True
            )
            for k, p in pools.items():
                fresh._pools[k][:n] = p
        self.__dict__.update(fresh.__dict__)

    # ------------------------------------------------------------------ growth

    def _cover(self, ti_min: int, tj_min: int, ti_max: int, tj_max: int) -> None:
        nj, ni = self._dir.shape
        if (
            ni
            and nj
            and ti_min >= self._ti0
            and tj_min >= self._tj0
            and ti_max < self._ti0 + ni
            and tj_max < self._tj0 + nj
        ):
            return
        if ni == 0 or nj == 0:
            lo_i, lo_j, hi_i, hi_j = ti_min - 2, tj_min - 2, ti_max + 3, tj_max + 3
        else:
            grow_i, grow_j = max(ni // 2, 2), max(nj // 2, 2)
            lo_i = self._ti0 if ti_min >= self._ti0 else min(ti_min, self._ti0 - grow_i)
            lo_j = self._tj0 if tj_min >= self._tj0 else min(tj_min, self._tj0 - grow_j)
            hi_i = self._ti0 + ni
            hi_i = hi_i if ti_max < hi_i else max(ti_max + 1, hi_i + grow_i)
            hi_j = self._tj0 + nj
            hi_j = hi_j if tj_max < hi_j else max(tj_max + 1, hi_j + grow_j)
        if hi_i - lo_i > self.max_dir_side or hi_j - lo_j > self.max_dir_side:
            # fall back to the tight box before giving up
            if ni and nj:
                lo_i, lo_j = min(ti_min, self._ti0), min(tj_min, self._tj0)
                hi_i = max(ti_max + 1, self._ti0 + ni)
                hi_j = max(tj_max + 1, self._tj0 + nj)
            else:
                lo_i, lo_j, hi_i, hi_j = ti_min, tj_min, ti_max + 1, tj_max + 1
            if hi_i - lo_i > self.max_dir_side or hi_j - lo_j > self.max_dir_side:
                side = max(hi_i - lo_i, hi_j - lo_j) * self.tile
                raise ValueError(
                    f"cells would span {side} cells, more than the limit of "
                    f"{self.max_dir_side * self.tile} cells per side"
                )
        new = np.full((hi_j - lo_j, hi_i - lo_i), -1, dtype=np.int32)
        if ni and nj:
            new[
                self._tj0 - lo_j : self._tj0 - lo_j + nj, self._ti0 - lo_i : self._ti0 - lo_i + ni
            ] = self._dir
        self._dir, self._ti0, self._tj0 = new, lo_i, lo_j

    def _allocate(self, ti: np.ndarray, tj: np.ndarray, keep_order: bool = False) -> None:
        pairs = np.stack([ti, tj], axis=1)
        if not keep_order:
            pairs = np.unique(pairs, axis=0)
        need = self._n + len(pairs)
        cap = self._keys.shape[0]
        if need > cap:
            while cap < need:
                cap *= 2
            for k, (dt, fill) in self.fields.items():
                grown = np.full((cap, self.tile, self.tile), fill, dtype=dt)
                grown[: self._n] = self._pools[k][: self._n]
                self._pools[k] = grown
            keys = np.zeros((cap, 2), dtype=np.int64)
            keys[: self._n] = self._keys[: self._n]
            self._keys = keys
        ids = np.arange(self._n, need, dtype=np.int32)
        self._keys[self._n : need] = pairs
        self._dir[pairs[:, 1] - self._tj0, pairs[:, 0] - self._ti0] = ids
        self._n = need


def _as_int(a) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype == np.int32 or a.dtype == np.int64:
        return a
    return a.astype(np.int64)


# ---------------------------------------------------------------------- windows


def window_to_cells(x0, y0, x1, y1, resolution_m: float) -> tuple[int, int, int, int]:
    """Cells ``[i0,i1) x [j0,j1)`` overlapping a metric window (at least one cell)."""
    vals = [float(v) for v in (x0, y0, x1, y1)]
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"window bounds must be finite (got {vals})")
    x0, y0, x1, y1 = vals
    if x1 < x0 or y1 < y0:
        raise ValueError(f"window needs x0 <= x1 and y0 <= y1 (got {vals})")
    r = resolution_m
    i0, j0 = math.floor(x0 / r), math.floor(y0 / r)
    i1 = max(math.ceil(x1 / r), i0 + 1)
    j1 = max(math.ceil(y1 / r), j0 + 1)
    return i0, j0, i1, j1


class MapWindow(NamedTuple):
    """A window of a 2-D grid map, as the memory publishes it and haptics reads it:
    ``data[j, i]`` is the cell whose lower-left corner is ``origin_xy + (i, j) *
    resolution_m`` (world frame, metres). Immutable; unpacks as ``data, origin, res``."""

    data: np.ndarray
    origin_xy: tuple[float, float]
    resolution_m: float
