"""A simulated Novint Falcon held by a spring-damper model of the operator's hand.

Pure numpy, deterministic, no clocks: a lockstep study (a simulated operator) drives it with
``step(dt_s, hand_target_xyz, force_xyz) -> position``.

Device frame (shared by every backend and by services/device/mapping.py): x forward (the hand
pushes the handle away from the operator), y left, z up; metres, newtons, origin at the
workspace centre.

Model, integrated with semi-implicit Euler in substeps of at most ``max_substep_s``::

    (m_handle + m_hand) a = F_device + k_hand (x_target - x) - b_hand v

F_device is the commanded force clamped to ``max_force_n`` (vector magnitude). The workspace is
a box of +-workspace_m per axis with hard end stops (the velocity into a stop is zeroed).
The operator's intent is ``x_target`` (where the hand would be with no device force); a
rendered force displaces the handle from it by about F / k_hand, as it would push a real hand.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np


def _check_positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ValueError(
            f"{name}: must be a finite {'non-negative' if allow_zero else 'positive'}"
            f" number (got {value!r})"
        )


@dataclass(frozen=True)
class FalconParams:
    workspace_m: float = 0.05  # about +-5 cm per axis
    max_force_n: float = 9.0  # about 2 lbf
    handle_mass_kg: float = 0.15  # grip plus reflected linkage inertia
    max_substep_s: float = 0.0005

    def __post_init__(self) -> None:
        for name in ("workspace_m", "max_force_n", "handle_mass_kg", "max_substep_s"):
            _check_positive(name, getattr(self, name))


@dataclass(frozen=True)
class HandParams:
    stiffness_npm: float = 200.0  # a relaxed grip: 9 N moves the hand ~4.5 cm
    damping_nspm: float = 5.0
    mass_kg: float = 0.3

    def __post_init__(self) -> None:
        _check_positive("stiffness_npm", self.stiffness_npm)
        _check_positive("damping_nspm", self.damping_nspm, allow_zero=True)
        _check_positive("mass_kg", self.mass_kg)


def clamp_magnitude(f: np.ndarray, limit: float) -> np.ndarray:
    mag = float(np.sqrt(f @ f))
    return f * (limit / mag) if mag > limit else f


class FalconSim:
    """Handle + hand dynamics. Owns its state; returns copies."""

    MAX_STEP_S = 0.1

    def __init__(
        self,
        falcon: FalconParams | None = None,
        hand: HandParams | None = None,
        position_xyz=(0.0, 0.0, 0.0),
    ):
        self.falcon = falcon or FalconParams()
        self.hand = hand or HandParams()
        self._x0 = np.array(position_xyz, dtype=np.float64)
        if self._x0.shape != (3,) or not np.all(np.isfinite(self._x0)):
            raise ValueError(f"position_xyz: must be 3 finite numbers (got {position_xyz!r})")
        self.reset()

    def reset(self) -> None:
        lim = self.falcon.workspace_m
        self._x = np.clip(self._x0.copy(), -lim, lim)
        self._v = np.zeros(3)
        self._f = np.zeros(3)
        self.time_s = 0.0

    @property
    def position(self) -> np.ndarray:
        return self._x.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._v.copy()

    @property
    def rendered_force(self) -> np.ndarray:
        """The device force actually applied in the last step (after clamping)."""
        return self._f.copy()

    def step(
        self, dt_s: float, hand_target_xyz, force_xyz, hand_stiffness_npm: float | None = None
    ) -> np.ndarray:
        """Advance ``dt_s`` with the hand aiming at ``hand_target_xyz`` and the device
        commanded to ``force_xyz``; returns the new handle position (a copy).
        ``hand_stiffness_npm`` overrides the hand's stiffness for this step (a hand
        that co-contracts); None keeps ``HandParams.stiffness_npm``."""
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= self.MAX_STEP_S):
            raise ValueError(f"dt_s: must be in (0, {self.MAX_STEP_S}] (got {dt_s!r})")
        target = np.asarray(hand_target_xyz, dtype=np.float64)
        force = np.asarray(force_xyz, dtype=np.float64)
        if target.shape != (3,) or force.shape != (3,):
            raise ValueError("hand_target_xyz and force_xyz must have 3 components")
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(force))):
            raise ValueError("hand_target_xyz and force_xyz must be finite")
        self._f = clamp_magnitude(force, self.falcon.max_force_n)
        n = max(1, math.ceil(dt_s / self.falcon.max_substep_s - 1e-9))
        h = dt_s / n
        mass = self.falcon.handle_mass_kg + self.hand.mass_kg
        k, b, lim = (
            self.hand.stiffness_npm,
            self.hand.damping_nspm,
            self.falcon.workspace_m,
        )
        if hand_stiffness_npm is not None:
            k = float(hand_stiffness_npm)
            if not (math.isfinite(k) and k > 0):
                raise ValueError(f"hand_stiffness_npm: must be positive (got {k!r})")
        for _ in range(n):
            acc = (self._f + k * (target - self._x) - b * self._v) / mass
            self._v = self._v + h * acc
            self._x = self._x + h * self._v
            hit = np.abs(self._x) > lim
            if hit.any():
                self._x = np.clip(self._x, -lim, lim)
                self._v[hit] = 0.0
        self.time_s += dt_s
        return self._x.copy()


# ---------------------------------------------------------------- operators (hand targets)


class HandTarget(Protocol):
    """Where the hand aims at ``t_s`` (device frame, m): a script, a replay, or a
    simulated operator's aim (services/study/chain.py)."""

    def target(self, t_s: float) -> np.ndarray: ...


class TrajectoryOperator:
    """Hand target by piecewise-linear interpolation of (t, x, y, z) waypoints; held at the
    last point after the end. Used for scripted operators and replayed trajectories."""

    def __init__(self, times_s, points_xyz, loop: bool = False):
        t = np.asarray(times_s, dtype=np.float64)
        p = np.asarray(points_xyz, dtype=np.float64)
        if t.ndim != 1 or t.size == 0 or p.shape != (t.size, 3):
            raise ValueError(
                f"trajectory: need N times and N x 3 points (got {t.shape}, {p.shape})"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("trajectory: non-finite values")
        if np.any(np.diff(t) <= 0):
            raise ValueError("trajectory: times must be strictly increasing")
        self.times_s, self.points, self.loop = t, p, loop

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    def target(self, t_s: float) -> np.ndarray:
        if self.loop and self.duration_s > 0:
            t_s = self.times_s[0] + (t_s - self.times_s[0]) % (self.duration_s - self.times_s[0])
        return np.array([np.interp(t_s, self.times_s, self.points[:, i]) for i in range(3)])

    @classmethod
    def from_csv(cls, path: str | Path, loop: bool = False) -> TrajectoryOperator:
        """A replayed trajectory: CSV with a header ``t_s,x_m,y_m,z_m``."""
        rows = []
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            need = {"t_s", "x_m", "y_m", "z_m"}
            if not need.issubset(reader.fieldnames or ()):
                raise ValueError(f"{path}: header must contain {sorted(need)}")
            for row in reader:
                rows.append([float(row[k]) for k in ("t_s", "x_m", "y_m", "z_m")])
        if not rows:
            raise ValueError(f"{path}: no samples")
        a = np.array(rows)
        return cls(a[:, 0], a[:, 1:], loop=loop)


def scripted_operator(name: str) -> TrajectoryOperator:
    """Built-in scripts (device frame, metres): idle | forward | turn | square."""
    c = 0.03
    scripts = {
        "idle": ([0.0, 1.0], [[0, 0, 0], [0, 0, 0]]),
        # push forward for 4 s, then let go
        "forward": ([0.0, 1.0, 5.0, 6.0], [[0, 0, 0], [c, 0, 0], [c, 0, 0], [0, 0, 0]]),
        # forward while turning left, then right
        "turn": (
            [0.0, 1.0, 4.0, 5.0, 8.0, 9.0],
            [[0, 0, 0], [c, c, 0], [c, c, 0], [c, -c, 0], [c, -c, 0], [0, 0, 0]],
        ),
        "square": (
            [0.0, 2.0, 4.0, 6.0, 8.0],
            [[c, c, 0], [c, -c, 0], [-c, -c, 0], [-c, c, 0], [c, c, 0]],
        ),
    }
    if name not in scripts:
        raise ValueError(f"script: must be one of {sorted(scripts)} (got {name!r})")
    t, p = scripts[name]
    return TrajectoryOperator(t, p, loop=(name == "square"))
