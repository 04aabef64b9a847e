"""How well the attentiveness map knows what the simulated operator knows.

The simulated operator (``services.study.operator``) has an explicit awareness of
its own: it knows an obstacle once an outline point has been inside its field of
view and range, and forgets it ``memory_s`` after it last saw it
(:meth:`SimulatedOperator.awareness`). That awareness is a model of a person,
computed from the robot's pose and the simulator's obstacle description, and
shares nothing with AME's saliency, attention rate or memory. It is the ground
truth here.

At every AME step (10 Hz in the study), for every obstacle within the haptics
radius of the robot that the haptics can push from (its cells that the occupancy
map marks occupied, within the radius), the obstacle's attentiveness is the mean m
over those cells. Over a trial:

- ``awareness_auc``: ROC AUC of that m for "the operator remembers the obstacle"
  (1: the map ranks every known obstacle above every unknown one; 0.5: no better
  than chance; NaN when the trial has only known or only unknown samples);
- ``unsafe_softening``: share of the obstacle-time with m > 0.5 while the operator
  does not know the obstacle (AMGPF softens a push the operator needs);
- ``missed_softening``: share of the obstacle-time with m < 0.2 while the operator
  knows the obstacle and the robot is within 1 m of it (AMGPF keeps full force
  against an obstacle the operator is working next to: the contention AMGPF is
  meant to remove);
- a calibration table: m in bins of 0.1 against the share known.

Both shares are of all the obstacle-time within the radius (so they add across
obstacles and do not depend on how often the operator knows things); the shares
of the unknown (resp. known-and-near) time are given too.

Pure numpy; the lockstep trial feeds :class:`AwarenessRecorder`.
"""

from __future__ import annotations

import math

import numpy as np

SOFT_ABOVE = 0.5  # m above this: AMGPF softens the push markedly
FULL_BELOW = 0.2  # m below this: AMGPF keeps (nearly) the full push
NEAR_M = 1.0  # "working next to it": robot centre within this of the footprint
N_BINS = 10


# --------------------------------------------------------------------------- metrics


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """ROC AUC of ``score`` for the boolean ``label`` (ties count one half), NaN when a
    class is empty. The Mann-Whitney U over the positives, normalised."""
    score = np.asarray(score, dtype=np.float64)
    label = np.asarray(label, dtype=bool)
    n_pos = int(label.sum())
    n_neg = len(label) - n_pos
    if n_pos == 0 or n_neg == 0:
        return math.nan
    _, inverse, counts = np.unique(score, return_inverse=True, return_counts=True)
    # average rank (1-based) of each distinct value, ties sharing their mean rank
    ends = np.cumsum(counts)
    avg_rank = ends - (counts - 1) / 2.0
    ranks = avg_rank[inverse]
    u = float(ranks[label].sum()) - n_pos * (n_pos + 1) / 2.0
    return u / (n_pos * n_neg)


def calibration(m: np.ndarray, known: np.ndarray, n_bins: int = N_BINS) -> list[dict]:
    """Per bin of m ([0, 0.1), ..., [0.9, 1.0]): samples and how many were known."""
    m = np.clip(np.asarray(m, dtype=np.float64), 0.0, 1.0)
    known = np.asarray(known, dtype=bool)
    b = np.minimum((m * n_bins).astype(int), n_bins - 1)
    n = np.bincount(b, minlength=n_bins)
    k = np.bincount(b, weights=known.astype(float), minlength=n_bins)
    return [
        {"lo": i / n_bins, "hi": (i + 1) / n_bins, "n": int(n[i]), "known": int(k[i])}
        for i in range(n_bins)
    ]


def awareness_metrics(
    m,
    known,
    distance_m,
    near_m: float = NEAR_M,
    soft_above: float = SOFT_ABOVE,
    full_below: float = FULL_BELOW,
) -> dict:
    """The trial's metrics from its obstacle samples (one per obstacle and AME step)."""
    m = np.asarray(m, dtype=np.float64)
    known = np.asarray(known, dtype=bool)
    near = np.asarray(distance_m, dtype=np.float64) <= near_m
    n = len(m)
    if not (len(known) == n and len(near) == n):
        raise ValueError(
            f"m, known and distance_m must have one length (got {len(m)}, "
            f"{len(known)}, {len(near)})"
        )
    unsafe = (m > soft_above) & ~known
    missed = (m < full_below) & known & near

    def share(x, of):
        return float(x.sum() / of) if of else math.nan

    return {
        "awareness_auc": roc_auc(m, known),
        "unsafe_softening": share(unsafe, n),
        "missed_softening": share(missed, n),
        "unsafe_softening_of_unknown": share(unsafe, int((~known).sum())),
        "missed_softening_of_known_near": share(missed, int((known & near).sum())),
        "awareness_samples": n,
        "awareness_known": int(known.sum()),
        "awareness_calibration": calibration(m, known),
    }


# --------------------------------------------------------------------------- geometry


def footprint_cells(boxes, discs, resolution_m: float, margin_m: float | None = None):
    """Cells (i, j) whose centres lie within ``margin_m`` (default one cell) of an
    obstacle's footprint: where the mapper puts the obstacle's surface."""
    r = float(resolution_m)
    margin = r if margin_m is None else float(margin_m)
    out = []
    for cx, cy, hx, hy, yaw in boxes:
        ext = math.hypot(hx, hy) + margin
        i, j = _grid(cx - ext, cy - ext, cx + ext, cy + ext, r)
        x, y = (i + 0.5) * r - cx, (j + 0.5) * r - cy
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = np.abs(c * x + s * y) - hx, np.abs(-s * x + c * y) - hy
        d = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
        keep = d <= margin
        out.append(np.stack([i[keep], j[keep]], axis=1))
    for cx, cy, rad in discs:
        ext = rad + margin
        i, j = _grid(cx - ext, cy - ext, cx + ext, cy + ext, r)
        d = np.hypot((i + 0.5) * r - cx, (j + 0.5) * r - cy) - rad
        keep = d <= margin
        out.append(np.stack([i[keep], j[keep]], axis=1))
    if not out:
        return np.zeros((0, 2), np.int64)
    return np.unique(np.concatenate(out).astype(np.int64), axis=0)


def _grid(x0, y0, x1, y1, r):
    ii = np.arange(math.floor(x0 / r), math.floor(x1 / r) + 1)
    jj = np.arange(math.floor(y0 / r), math.floor(y1 / r) + 1)
    i, j = np.meshgrid(ii, jj, indexing="xy")
    return i.ravel(), j.ravel()


def _lookup(data, origin_xy, resolution_m, xs, ys, fill):
    h, w = data.shape
    cols = np.floor((xs - float(origin_xy[0])) / resolution_m + 1e-9).astype(np.int64)
    rows = np.floor((ys - float(origin_xy[1])) / resolution_m + 1e-9).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    out = np.full(xs.shape, fill, dtype=np.float64)
    out[inside] = data[rows[inside], cols[inside]]
    return out


# --------------------------------------------------------------------------- recorder


class AwarenessRecorder:
    """Samples, at each AME step, each obstacle's attentiveness against the operator's
    awareness, and keeps when the operator knew each obstacle (intervals)."""

    def __init__(
        self, obstacles, resolution_m: float, radius_m: float, occupied_threshold: float = 50
    ):
        """``obstacles``: shapes with ``name``, ``boxes``, ``discs`` (the simulator's
        description, as :class:`services.study.operator.ObstacleShape`)."""
        self.names = [o.name for o in obstacles]
        self.radius_m, self.res = float(radius_m), float(resolution_m)
        self.threshold = occupied_threshold
        self._xy: list[np.ndarray] = []
        lo: list[np.ndarray] = []
        hi: list[np.ndarray] = []
        for o in obstacles:
            cells = footprint_cells(o.boxes, o.discs, resolution_m)
            xy = (cells + 0.5) * resolution_m
            xy = xy[np.argsort(xy[:, 0], kind="stable")]  # sorted by x: a slice per step
            self._xy.append(xy)
            lo.append(xy.min(axis=0) if len(xy) else np.full(2, np.inf))
            hi.append(xy.max(axis=0) if len(xy) else np.full(2, -np.inf))
        self._lo, self._hi = np.array(lo).reshape(-1, 2), np.array(hi).reshape(-1, 2)
        # one entry per obstacle sample: time, obstacle, m, known, distance, known since
        self.t: list[float] = []
        self.k: list[int] = []
        self.m: list[float] = []
        self.known: list[bool] = []
        self.dist: list[float] = []
        self.since: list[float] = []
        self._open: dict[int, float] = {}
        self._is_open = np.zeros(len(self.names), bool)
        self.intervals: dict[str, list[list[float]]] = {n: [] for n in self.names}
        self._last_t: float | None = None

    def step(self, t_s: float, robot_xy, known, since, occupancy, attentiveness) -> int:
        """One AME step. ``known``/``since``: the operator's awareness of every obstacle
        (:meth:`SimulatedOperator.awareness`); ``occupancy`` and ``attentiveness``:
        ``(data, origin_xy, resolution_m)`` as the haptics hold them. Returns how many
        obstacle samples it took."""
        known = np.asarray(known, dtype=bool)
        self._track(t_s, known, since)
        rx, ry = float(robot_xy[0]), float(robot_xy[1])
        rad = self.radius_m
        near_box = (
            (self._lo[:, 0] <= rx + rad)
            & (self._hi[:, 0] >= rx - rad)
            & (self._lo[:, 1] <= ry + rad)
            & (self._hi[:, 1] >= ry - rad)
        )
        occ_data, occ_origin, occ_res = occupancy
        att_data, att_origin, att_res = attentiveness
        taken = 0
        for k in np.flatnonzero(near_box):
            xy = self._xy[k]
            a, b = np.searchsorted(xy[:, 0], (rx - rad, rx + rad))
            xy = xy[a:b]
            d = np.hypot(xy[:, 0] - rx, xy[:, 1] - ry)
            inr = d <= rad
            if not inr.any():
                continue
            xs, ys = xy[inr, 0], xy[inr, 1]
            occ = _lookup(occ_data, occ_origin, occ_res, xs, ys, -1.0) >= self.threshold
            if not occ.any():
                continue  # nothing of it on the haptics' map: no push to modulate
            m = _lookup(att_data, att_origin, att_res, xs[occ], ys[occ], 0.0)
            m[~np.isfinite(m)] = 0.0
            self.t.append(t_s)
            self.k.append(int(k))
            self.m.append(float(np.clip(m, 0.0, 1.0).mean()))
            self.known.append(bool(known[k]))
            self.dist.append(float(d.min()))
            self.since.append(float(since[k]) if known[k] else math.nan)
            taken += 1
        return taken

    def _track(self, t_s: float, known: np.ndarray, since) -> None:
        if len(self._is_open) != len(known):
            raise ValueError(
                f"awareness of {len(known)} obstacles, recorder has {len(self._is_open)}"
            )
        for k in np.flatnonzero(known & ~self._is_open):
            self._open[int(k)] = float(since[k])
        for k in np.flatnonzero(~known & self._is_open):
            self.intervals[self.names[k]].append(
                [round(self._open.pop(int(k)), 3), round(float(t_s), 3)]
            )
        self._is_open = known.copy()
        self._last_t = t_s

    def finish(self) -> dict:
        """Close the open intervals; the trial's metrics and awareness record."""
        end = 0.0 if self._last_t is None else self._last_t  # None: no step, nothing open
        for k, t0 in sorted(self._open.items()):
            self.intervals[self.names[k]].append([round(t0, 3), round(end, 3)])
        self._open.clear()
        self._is_open[:] = False
        met = awareness_metrics(self.m, self.known, self.dist)
        record = {
            "obstacles": self.names,
            "intervals": {n: v for n, v in self.intervals.items() if v},
            "radius_m": self.radius_m,
        }
        return {"metrics": met, "record": record}
