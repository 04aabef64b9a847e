"""A straightforward reference of the attentiveness memory: eager decay of a dense grid.

Every update decays every cell of a bounded grid, the way the paper states the model
(Sec. III-C), instead of the lazy per-cell decay of :mod:`services.memory.core`. Its
cost grows with the grid, not with the visible set; the tests use it as an oracle for
the fast memory and ``bench/bench_memory.py`` as the baseline it is timed against.
"""

from __future__ import annotations

import numpy as np

from .core import MemoryParams, StaleUpdateError, attention_rate, check_update, decay, encode


class EagerMemory:
    """Reference: the paper's update applied to every cell of a bounded dense grid.

    Cells ``(i, j)`` with ``0 <= i < nx, 0 <= j < ny`` only. Same rules as
    :class:`AttentivenessMemory` (capped encoding interval, r = 0 when the
    saliency sums to 0); cost grows with the grid, not with the visible set.
    """

    def __init__(self, nx: int, ny: int, params: MemoryParams | None = None):
        self.p = params or MemoryParams()
        self.m = np.zeros((ny, nx), dtype=np.float64)  # rows along y
        self.t_map: float | None = None

    def update(self, t: float, cells, saliency) -> None:
        cells, s = check_update(cells, saliency, self.p)
        dt = self.p.step_s if self.t_map is None else t - self.t_map
        if dt < 0:
            raise StaleUpdateError(f"stamp {t} is before map time {self.t_map}")
        steps = dt / self.p.step_s
        visible = np.zeros(self.m.shape, dtype=bool)
        visible[cells[:, 1], cells[:, 0]] = True
        old = self.m[cells[:, 1], cells[:, 0]].copy()
        self.m = decay(self.m, self.p.decay_rate, steps) if steps > 0 else self.m
        enc_steps = min(dt, self.p.max_encode_dt_s) / self.p.step_s
        new = (
            encode(old, attention_rate(s), self.p.encoding_scale, enc_steps)
            if enc_steps > 0
            else old
        )
        self.m[cells[:, 1], cells[:, 0]] = new
        self.t_map = t
