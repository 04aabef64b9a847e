"""AMGPF / GPF / LH repulsive force: the paper's eqs. (6)-(11), vectorised over obstacle cells.

Pure numpy. No middleware, no clocks: every time is passed in by the caller.

Conventions
-----------
* World frame: x, y in metres (the occupancy map's frame). Robot frame: x forward, y left.
* Obstacles O are the occupied cells of the latest occupancy grid whose centre lies within
  ``obstacle_radius_m`` of the robot centre. They are extracted when a map arrives (and again when
  the robot has moved more than half the extraction margin), never on the haptic tick.
* Footprint model: the robot is a disc of radius ``footprint_radius_m`` around its odometry
  position; each cell is a point at its centre. d_i = max(min_distance_m, |p_i - p_robot| - r).
  A cell inside the disc is therefore at d_i = min_distance_m (maximum distance risk).
* v_i = v_robot . u_i, u_i the unit vector robot -> cell; v_robot the odometry linear velocity in
  the world frame. Rotation of the robot is not included (the paper uses the robot velocity).
* Eq. 6:  t_res = d_i / v_i for v_i > 0. The temporal risk is 0 otherwise.
* Eq. 7:  r = r_t + alpha r_d; r_t = max(0, 1/t_res - 1/t_safe); r_d = max(0, 1/d_i - 1/d_safe).
* Eq. 8:  R = min(1, G r).
* Eq. 9:  R_attn = R (1 - gamma m_i), m_i the attentiveness at the cell (0 when unknown).
* Eq. 10: f = sum_i w_i t_i R_attn,i, t_i = -u_i (cell -> robot).
* Eq. 11: w_i = R_attn,i^n / sum_j R_attn,j^n. For n = 0 every cell in O has weight 1/|O|,
  including cells with zero risk (this is the paper's uniform weight).
* |f| <= 1; the rendered force is force_scale_n * f in newtons.
* GPF is AMGPF with gamma = 0; LH renders no repulsion.

Note on "AMGPF <= GPF": per obstacle R_attn <= R always, and with a uniform m the total is exactly
(1 - gamma m) times the GPF total. With a non-uniform m the normalised weights of eq. 11 can make
the AMGPF magnitude exceed the GPF one (attending to one of two opposing obstacles unbalances the
cancellation; the paper's Fig. 4 describes this). ``cap_amgpf_to_gpf`` optionally bounds it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from common.geometry import yaw_from_quaternion
from common.params import HAPTIC_MODES, NON_NEGATIVE, POSITIVE, UNIT, Int, OneOf, Params, param
from common.tilegrid import MapWindow

MODES = HAPTIC_MODES


@dataclass(frozen=True)
class GpfParams(Params):
    """Parameters of eqs. (6)-(11). Defaults: see docs/haptics.md (calibration)."""

    SECTION: ClassVar[str] = "haptics"
    t_safe_s: float = param(2.0, POSITIVE)
    d_safe_m: float = param(1.0, POSITIVE)
    alpha: float = param(0.3, NON_NEGATIVE)  # calibrated: GPF ~10 N at a working area
    gain: float = param(1.5, POSITIVE)  # G (see docs/haptics.md, calibration)
    n: float = param(1.0, NON_NEGATIVE)  # risk emphasis of the weights (paper: 1)
    gamma: float = param(0.65, UNIT)  # attention reduction (paper: 0.65)
    force_scale_n: float = param(19.67, POSITIVE)  # ame calibrate (study/calibration.json)
    footprint_radius_m: float = param(0.25, NON_NEGATIVE)  # robot = disc (wheels at +-0.24 m)
    min_distance_m: float = param(0.01, POSITIVE)  # d_i lower bound (inside the footprint)
    obstacle_radius_m: float = param(1.5, POSITIVE)  # O: occupied cells within this
    occupied_threshold: int = param(50, Int(1, 100))  # occupancy value counted as an obstacle
    cap_amgpf_to_gpf: bool = False  # bound |AMGPF| by |GPF| (not in the paper)


class Workspace:
    """Preallocated per-cell buffers, so a tick allocates no large arrays.

    (Arrays over ~128 KiB, e.g. 20 000 float64, come from mmap and page-fault on every
    allocation; in-place ops on these buffers avoid that.) Not thread-safe: one per loop.
    """

    ROWS = 7

    def __init__(self, capacity: int = 0):
        self._buf = np.empty((self.ROWS, max(int(capacity), 1)))
        self._mask = np.empty(max(int(capacity), 1), dtype=bool)

    def views(self, n: int):
        if n > self._buf.shape[1]:
            self._buf = np.empty((self.ROWS, n))
            self._mask = np.empty(n, dtype=bool)
        return tuple(self._buf[:, :n]) + (self._mask[:n],)


@dataclass(frozen=True)
class Repulsion:
    """Per-cell terms for one robot state (eqs. 6-8); views into a Workspace."""

    risk: np.ndarray  # R_i in [0, 1]; 0 for cells outside O
    ux: np.ndarray  # unit vector robot -> cell, world x (t_i = -u_i)
    uy: np.ndarray
    in_range: np.ndarray  # bool: the cell belongs to O
    count: int  # |O|
    spare: np.ndarray  # a free buffer of the same length (used by combine)


def repulsion(
    cells_x: np.ndarray,
    cells_y: np.ndarray,
    robot_xy,
    vel_xy,
    p: GpfParams,
    ws: Workspace | None = None,
) -> Repulsion:
    """Eqs. 6-8 for every cell; cells beyond obstacle_radius_m get R = 0 and are not in O."""
    n = cells_x.size
    dx, dy, dist, ux, uy, t, risk, mask = (ws or Workspace(n)).views(n)
    np.subtract(cells_x, robot_xy[0], out=dx)
    np.subtract(cells_y, robot_xy[1], out=dy)
    np.multiply(dx, dx, out=dist)  # (np.hypot is ~30x slower than this)
    np.multiply(dy, dy, out=t)
    np.add(dist, t, out=dist)
    np.sqrt(dist, out=dist)
    np.less_equal(dist, p.obstacle_radius_m, out=mask)
    count = int(np.count_nonzero(mask))
    np.maximum(dist, 1e-9, out=t)
    np.divide(dx, t, out=ux)
    np.divide(dy, t, out=uy)
    inv_d = dist  # reuse: 1 / max(dist - r_footprint, d_min)
    np.subtract(dist, p.footprint_radius_m, out=inv_d)
    np.maximum(inv_d, p.min_distance_m, out=inv_d)
    np.reciprocal(inv_d, out=inv_d)
    np.subtract(inv_d, 1.0 / p.d_safe_m, out=risk)  # r_d
    np.maximum(risk, 0.0, out=risk)
    np.multiply(risk, p.alpha, out=risk)
    vx, vy = float(vel_xy[0]), float(vel_xy[1])
    if vx * vx + vy * vy > 0.0:  # r_t = max(0, v_i / d_i - 1 / t_safe); v_i <= 0 gives 0
        np.multiply(ux, vx, out=t)
        np.multiply(uy, vy, out=dx)
        np.add(t, dx, out=t)  # v_i, speed toward the cell
        np.multiply(t, inv_d, out=t)
        np.subtract(t, 1.0 / p.t_safe_s, out=t)
        np.maximum(t, 0.0, out=t)
        np.add(risk, t, out=risk)
    np.multiply(risk, p.gain, out=risk)
    np.minimum(risk, 1.0, out=risk)
    if count != n:
        np.multiply(risk, mask, out=risk)
    return Repulsion(risk=risk, ux=ux, uy=uy, in_range=mask, count=count, spare=dx)


def combine(
    risk_attn: np.ndarray,
    ux: np.ndarray,
    uy: np.ndarray,
    n: float,
    in_range: np.ndarray | None = None,
    spare: np.ndarray | None = None,
) -> np.ndarray:
    """Eqs. 10-11: unitless total repulsion (2,), magnitude <= 1; t_i = -u_i.

    For n = 0 every cell of O (``in_range``; all cells when None) has the same weight.
    """
    if risk_attn.size == 0:
        return np.zeros(2)
    wr = spare if spare is not None else np.empty_like(risk_attn)
    if n == 1.0:
        total = float(risk_attn.sum())
        np.multiply(risk_attn, risk_attn, out=wr)
    elif n == 0.0:
        total = float(risk_attn.size if in_range is None else np.count_nonzero(in_range))
        wr[...] = risk_attn
    else:
        np.power(risk_attn, n, out=wr)
        if in_range is not None:
            np.multiply(wr, in_range, out=wr)
        total = float(wr.sum())
        np.multiply(wr, risk_attn, out=wr)
    if total <= 0.0:
        return np.zeros(2)
    return np.array([-float(wr @ ux), -float(wr @ uy)]) / total


@dataclass(frozen=True)
class ForcePair:
    """AMGPF (with the given gamma) and GPF forces in newtons, world frame."""

    amgpf: np.ndarray
    gpf: np.ndarray
    n_obstacles: int
    max_risk: float


def attention_factor(attn: np.ndarray, gamma: float) -> np.ndarray:
    """(1 - gamma m_i) per cell (eq. 9), computed once per attentiveness map."""
    return 1.0 - gamma * np.asarray(attn, dtype=np.float64)


def forces(
    cells_x: np.ndarray,
    cells_y: np.ndarray,
    attn: np.ndarray | None,
    robot_xy,
    vel_xy,
    p: GpfParams,
    gamma: float | None = None,
    ws: Workspace | None = None,
    factor: np.ndarray | None = None,
) -> ForcePair:
    """AMGPF and GPF force (N, world frame) from one set of per-cell terms.

    ``attn`` is the attentiveness m_i per cell or None (m = 0); ``factor`` may instead give
    the precomputed (1 - gamma m_i) (then ``attn`` and ``gamma`` are ignored).
    """
    g = p.gamma if gamma is None else gamma
    rep = repulsion(cells_x, cells_y, robot_xy, vel_xy, p, ws)
    gpf = combine(rep.risk, rep.ux, rep.uy, p.n, rep.in_range, rep.spare) * p.force_scale_n
    max_risk = float(rep.risk.max()) if rep.risk.size else 0.0
    if factor is None and attn is not None and g != 0.0:
        factor = attention_factor(attn, g)
    if factor is None:
        amgpf = gpf.copy()
    else:
        np.multiply(rep.risk, factor, out=rep.risk)  # R_attn (R itself is no longer needed)
        amgpf = combine(rep.risk, rep.ux, rep.uy, p.n, rep.in_range, rep.spare) * p.force_scale_n
        if p.cap_amgpf_to_gpf:
            amgpf = _cap(amgpf, gpf)
    return ForcePair(amgpf=amgpf, gpf=gpf, n_obstacles=rep.count, max_risk=max_risk)


def _cap(f: np.ndarray, ref: np.ndarray) -> np.ndarray:
    mag, lim = float(np.hypot(*f)), float(np.hypot(*ref))
    return f * (lim / mag) if mag > lim > 0.0 or (mag > 0.0 and lim == 0.0) else f


# ---------------------------------------------------------------- maps


def extract_obstacles(
    data: np.ndarray,
    origin_xy,
    resolution_m: float,
    center_xy,
    radius_m: float,
    occupied_threshold: int = 50,
):
    """Centres (x, y arrays) of the cells with value >= threshold within radius_m of center_xy.

    ``data`` rows along y, columns along x; cell [r, c] covers
    [ox + c res, ox + (c+1) res) x [oy + r res, oy + (r+1) res).
    Only the window around the centre is scanned.
    """
    ox, oy = float(origin_xy[0]), float(origin_xy[1])
    cx, cy = float(center_xy[0]), float(center_xy[1])
    h, w = data.shape
    c0 = max(0, math.floor((cx - radius_m - ox) / resolution_m))
    c1 = min(w, math.floor((cx + radius_m - ox) / resolution_m) + 1)
    r0 = max(0, math.floor((cy - radius_m - oy) / resolution_m))
    r1 = min(h, math.floor((cy + radius_m - oy) / resolution_m) + 1)
    if c0 >= c1 or r0 >= r1:
        return np.zeros(0), np.zeros(0)
    rows, cols = np.nonzero(data[r0:r1, c0:c1] >= occupied_threshold)
    xs = ox + (cols + c0 + 0.5) * resolution_m
    ys = oy + (rows + r0 + 0.5) * resolution_m
    keep = (xs - cx) ** 2 + (ys - cy) ** 2 <= radius_m * radius_m
    return np.ascontiguousarray(xs[keep]), np.ascontiguousarray(ys[keep])


def lookup_attentiveness(
    data: np.ndarray, origin_xy, resolution_m: float, xs: np.ndarray, ys: np.ndarray
) -> np.ndarray:
    """Attentiveness at each point; 0 outside the map or where the value is not finite."""
    h, w = data.shape
    cols = np.floor((xs - float(origin_xy[0])) / resolution_m).astype(np.int64)
    rows = np.floor((ys - float(origin_xy[1])) / resolution_m).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    m = np.zeros(xs.shape, dtype=np.float64)
    m[inside] = data[rows[inside], cols[inside]]
    m[~np.isfinite(m)] = 0.0
    return np.clip(m, 0.0, 1.0)


def world_to_robot(f_world: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * f_world[0] + s * f_world[1], -s * f_world[0] + c * f_world[1]])


# ---------------------------------------------------------------- engine with fail-safe


class SourceLag:
    """How late a sample is, judged by its source stamp, whatever the clocks' offset.

    Arrival time alone cannot tell a queued sample from a fresh one: after a short
    network cut a router delivers the backlog of odometry at once, seconds old but
    just arrived. The lag ``arrival - stamp`` holds the clocks' offset plus the
    transport delay; its running floor is the offset. A sample's age is its lag
    above that floor. The floor may creep up at ``rise_per_s`` (a source clock a
    little slower than ours); a stamp that goes back (a simulator reset) starts a
    new floor; and lateness that persists for ``rebase_after_s`` while stamps
    advance at about the arrival rate is a clock change, not a backlog, so it
    becomes the new floor.
    """

    def __init__(self, tolerance_s: float, rise_per_s: float = 0.05, rebase_after_s: float = 0.2):
        self.tolerance_s, self.rise, self.rebase_after_s = tolerance_s, rise_per_s, rebase_after_s
        self.floor: float | None = None
        self._last_rx: float | None = None
        self._last_stamp: float | None = None
        self._late_since: tuple[float, float] | None = None

    def age(self, stamp_s: float, rx_s: float) -> float:
        if self._last_stamp is not None and stamp_s < self._last_stamp - 1e-6:
            self.floor = None  # the source clock went back
        lag = rx_s - stamp_s
        if self.floor is None or lag <= self.floor:
            self.floor, self._late_since = lag, None
        else:
            # a floor comes with a previous sample, so _last_rx is set here
            since_last = 0.0 if self._last_rx is None else rx_s - self._last_rx
            self.floor = min(lag, self.floor + self.rise * max(0.0, since_last))
            if lag - self.floor > self.tolerance_s:
                if self._late_since is None:
                    self._late_since = (rx_s, stamp_s)
                else:
                    rx0, st0 = self._late_since
                    steady = (stamp_s - st0) <= 2.0 * (rx_s - rx0)
                    if rx_s - rx0 >= self.rebase_after_s and steady:
                        self.floor, self._late_since = lag, None
            else:
                self._late_since = None
        self._last_rx, self._last_stamp = rx_s, stamp_s
        return max(0.0, lag - self.floor)


@dataclass(frozen=True)
class StaleLimits(Params):
    """How old each input may be (the fail-safe rules of :class:`HapticsEngine`)."""

    SECTION: ClassVar[str] = "haptics"
    odom_stale_s: float = param(0.1, POSITIVE)  # older: zero force, "stale_odom"
    attentiveness_stale_s: float = param(0.5, POSITIVE)  # older: m = 0 (plain GPF)
    occupancy_stale_s: float = param(2.0, POSITIVE)  # older: kept, status "stale_map"
    extraction_margin_m: float = param(0.5, POSITIVE)  # extra radius extracted per map


@dataclass(frozen=True)
class HapticsParams(StaleLimits, GpfParams):
    """Everything the haptics step needs: the force law, the limits, the start mode."""

    mode: str = param("amgpf", OneOf(MODES))  # switch at run time: haptics/mode


@dataclass(frozen=True)
class HapticOutput:
    mode: str
    force: tuple  # (fx, fy) N, robot frame: the force for this mode
    force_gpf: tuple  # (fx, fy) N, robot frame: plain GPF at the same instant
    status: str  # ok | no_odom | stale_odom | no_map | stale_map
    attentiveness_ok: bool
    n_obstacles: int


@dataclass(frozen=True)
class _Odom:
    xy: tuple
    yaw: float
    vel: tuple
    rx_s: float


@dataclass(frozen=True)
class _Grid:
    data: np.ndarray
    origin: tuple
    resolution_m: float
    rx_s: float


@dataclass(frozen=True)
class _Obstacles:
    xs: np.ndarray
    ys: np.ndarray
    center: tuple
    attn: np.ndarray | None = None  # m per cell, or None when no attentiveness map was used
    factor: np.ndarray | None = None  # 1 - gamma m per cell (eq. 9)
    attn_rx_s: float = -math.inf
    map_rx_s: float = -math.inf


def _finite(name: str, values) -> tuple:
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: non-finite value in {out}")
    return out


@dataclass
class HapticsEngine:
    """Caches the latest inputs and computes the force for a tick; fail-safe rules built in.

    Thread model: update_* may run on subscriber threads while compute() runs on the haptic
    loop; each update replaces one immutable snapshot, and compute() reads each snapshot once.
    compute() uses one preallocated Workspace: call it from a single thread.
    Times are the caller's monotonic receive times (not source stamps, which may be on
    another host's clock).
    """

    params: GpfParams = field(default_factory=GpfParams)
    limits: StaleLimits = field(default_factory=StaleLimits)
    mode: str = "amgpf"
    _odom: _Odom | None = None
    _grid: _Grid | None = None
    _attn: _Grid | None = None
    _obs: _Obstacles | None = None
    _ws: Workspace = field(default_factory=Workspace)
    _extract_lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.set_mode(self.mode)

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES} (got {mode!r})")
        self.mode = mode

    # -- inputs (reject non-finite; raise ValueError with the reason)

    def update_odometry(self, position_xy, yaw: float, velocity_xy, now_s: float) -> None:
        xy = _finite("odometry.position", position_xy[:2])
        (yaw,) = _finite("odometry.yaw", (yaw,))
        vel = _finite("odometry.linear_velocity", velocity_xy[:2])
        self._odom = _Odom(xy=xy, yaw=yaw, vel=vel, rx_s=now_s)
        obs = self._obs
        half = 0.5 * self.limits.extraction_margin_m
        if self._grid is not None and (obs is None or math.dist(obs.center, xy) > half):
            self._extract()

    def update_occupancy(
        self, data: np.ndarray, origin_xy, resolution_m: float, now_s: float
    ) -> None:
        grid = self._checked_grid("occupancy", data, origin_xy, resolution_m, now_s)
        self._grid = grid
        if self._odom is not None:
            self._extract()

    def update_attentiveness(
        self, data: np.ndarray, origin_xy, resolution_m: float, now_s: float
    ) -> None:
        grid = self._checked_grid("attentiveness", data, origin_xy, resolution_m, now_s)
        if not np.all(np.isfinite(grid.data)):
            raise ValueError("attentiveness.data: non-finite values")
        with self._extract_lock:
            self._attn = grid
            obs = self._obs
            if obs is not None:
                self._obs = self._with_attn(obs, grid)

    @staticmethod
    def _checked_grid(name, data, origin_xy, resolution_m, now_s) -> _Grid:
        data = np.asarray(data)
        if data.ndim != 2:
            raise ValueError(f"{name}.data: must be 2-D (got shape {data.shape})")
        origin = _finite(f"{name}.origin", origin_xy[:2])
        (res,) = _finite(f"{name}.resolution_m", (resolution_m,))
        if res <= 0:
            raise ValueError(f"{name}.resolution_m: must be > 0 (got {res})")
        return _Grid(data=data, origin=origin, resolution_m=res, rx_s=now_s)

    def _extract(self) -> None:
        # serialised: an odometry-triggered re-extraction must not overwrite a newer map's
        with self._extract_lock:
            grid, odom = self._grid, self._odom
            if grid is None or odom is None:  # callers extract only once both arrived
                return
            radius = self.params.obstacle_radius_m + self.limits.extraction_margin_m
            xs, ys = extract_obstacles(
                grid.data,
                grid.origin,
                grid.resolution_m,
                odom.xy,
                radius,
                self.params.occupied_threshold,
            )
            obs = _Obstacles(xs=xs, ys=ys, center=odom.xy, map_rx_s=grid.rx_s)
            attn = self._attn
            self._obs = self._with_attn(obs, attn) if attn is not None else obs

    def _with_attn(self, obs: _Obstacles, attn: _Grid) -> _Obstacles:
        m = lookup_attentiveness(attn.data, attn.origin, attn.resolution_m, obs.xs, obs.ys)
        return _Obstacles(
            xs=obs.xs,
            ys=obs.ys,
            center=obs.center,
            attn=m,
            factor=attention_factor(m, self.params.gamma),
            attn_rx_s=attn.rx_s,
            map_rx_s=obs.map_rx_s,
        )

    # -- the tick

    def compute(self, now_s: float) -> HapticOutput:
        mode, odom, obs, grid = self.mode, self._odom, self._obs, self._grid
        if odom is None:
            return self._zero(mode, "no_odom")
        if now_s - odom.rx_s > self.limits.odom_stale_s:
            return self._zero(mode, "stale_odom")
        if obs is None or grid is None:
            return self._zero(mode, "no_map")
        status = "stale_map" if now_s - grid.rx_s > self.limits.occupancy_stale_s else "ok"
        attn_ok = (
            obs.attn is not None and now_s - obs.attn_rx_s <= self.limits.attentiveness_stale_s
        )
        factor = obs.factor if (mode == "amgpf" and attn_ok) else None
        pair = forces(
            obs.xs, obs.ys, None, odom.xy, odom.vel, self.params, ws=self._ws, factor=factor
        )
        gpf = world_to_robot(pair.gpf, odom.yaw)
        if mode == "lh":
            force = np.zeros(2)
        elif mode == "gpf":
            force = gpf
        else:
            force = world_to_robot(pair.amgpf, odom.yaw)
        return HapticOutput(
            mode=mode,
            force=(float(force[0]), float(force[1])),
            force_gpf=(float(gpf[0]), float(gpf[1])),
            status=status,
            attentiveness_ok=attn_ok,
            n_obstacles=pair.n_obstacles,
        )

    @staticmethod
    def _zero(mode: str, status: str) -> HapticOutput:
        return HapticOutput(
            mode=mode,
            force=(0.0, 0.0),
            force_gpf=(0.0, 0.0),
            status=status,
            attentiveness_ok=False,
            n_obstacles=0,
        )


# ---------------------------------------------------------------- the step


@dataclass(frozen=True)
class OdometryOutcome:
    age_s: float
    late: bool  # older than odom_stale_s (a backlog delivered after a cut)
    error: str = ""  # non-empty: refused (non-finite values), the previous one is kept


class HapticsStep:
    """The haptics service's behaviour, transport-free: the node (on its 1 kHz loop) and
    the lockstep study (at sim time) both feed it decoded inputs and call :meth:`tick`.

    Decisions it makes, beside the engine's fail-safe rules: how old an odometry
    sample is, judged by its source stamp (:class:`SourceLag`: a backlog that
    arrives late counts as old), and the mode. ``now_s`` is the caller's clock
    (monotonic receive time in the node, sim time in the study).
    """

    def __init__(self, params: HapticsParams | None = None):
        self.p = params or HapticsParams()
        self.engine = HapticsEngine(params=self.p, limits=self.p, mode=self.p.mode)
        self.odom_lag = SourceLag(tolerance_s=self.p.odom_stale_s)

    @property
    def mode(self) -> str:
        return self.engine.mode

    def set_mode(self, mode: str) -> None:
        self.engine.set_mode(mode)

    def odometry(
        self, stamp_s: float, position, orientation, linear_velocity, now_s: float
    ) -> OdometryOutcome:
        """One odometry sample: its age judged by the source stamp (its effective receive
        time is ``now_s - age``), whether that is late, and the error if it was refused."""
        age = self.odom_lag.age(stamp_s, now_s)
        try:
            yaw = yaw_from_quaternion(orientation)
            self.engine.update_odometry(position[:2], yaw, linear_velocity[:2], now_s - age)
        except ValueError as exc:
            return OdometryOutcome(age, age > self.p.odom_stale_s, str(exc))
        return OdometryOutcome(age, age > self.p.odom_stale_s)

    def occupancy(self, window: MapWindow, now_s: float) -> None:
        """The mapper's occupancy window (values -1 unknown, 0..100), received at ``now_s``."""
        self.engine.update_occupancy(*window, now_s)

    def attentiveness(self, window: MapWindow, now_s: float) -> None:
        """The memory's attentiveness window (values in [0, 1]), received at ``now_s``."""
        self.engine.update_attentiveness(*window, now_s)

    def tick(self, now_s: float) -> HapticOutput:
        return self.engine.compute(now_s)
