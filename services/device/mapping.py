"""Device <-> robot mapping of the paper's set-up (pure; reused by lockstep studies).

Device frame: x forward, y left, z up (metres, newtons), origin at the workspace centre.

* Velocity: device x -> target forward velocity, device y -> target angular velocity (left =
  positive yaw rate). Per axis a deadband, then linear up to the workspace edge:
  s = sign(p) * clip((|p| - deadband) / (workspace - deadband), 0, 1); v = s * v_max.
* Force: a light spring-damper toward the zero position in x-y, damping on z (keeps the hand
  in the x-y plane), plus the repulsion mapped onto the device axes: robot-frame fx (forward)
  -> device x, fy (left) -> device y (an obstacle on the right pushes the handle left, which
  commands a left turn, away from it). The total is clamped to the device's maximum force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MappingParams:
    workspace_half_m: float = 0.05
    deadband_m: float = 0.005
    max_linear_mps: float = 0.6
    max_angular_radps: float = 1.0
    centering_stiffness_n_per_m: float = 60.0  # 3 N at the edge: LH averages 2.4 N
    centering_damping_n_s_per_m: float = 2.0
    z_damping_n_s_per_m: float = 20.0
    z_stiffness_n_per_m: float = 0.0
    repulsion_gain_x: float = 1.0
    repulsion_gain_y: float = 1.0
    max_force_n: float = 9.0

    def __post_init__(self) -> None:
        for name in ("workspace_half_m", "max_linear_mps", "max_angular_radps", "max_force_n"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a finite positive number (got {v!r})")
        for name in ("deadband_m", "centering_stiffness_n_per_m", "centering_damping_n_s_per_m",
                     "z_damping_n_s_per_m", "z_stiffness_n_per_m", "repulsion_gain_x",
                     "repulsion_gain_y"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite non-negative number (got {v!r})")
        if self.deadband_m >= self.workspace_half_m:
            raise ValueError(f"deadband_m: must be below workspace_half_m (got {self.deadband_m})")


class DeviceMapping:
    def __init__(self, params: MappingParams | None = None):
        self.p = params or MappingParams()

    def _axis(self, value: float) -> float:
        p = self.p
        mag = (abs(value) - p.deadband_m) / (p.workspace_half_m - p.deadband_m)
        return math.copysign(min(max(mag, 0.0), 1.0), value)

    def velocity_command(self, position_xyz) -> tuple[float, float]:
        """(linear m/s, angular rad/s) for a device position."""
        return (self._axis(float(position_xyz[0])) * self.p.max_linear_mps,
                self._axis(float(position_xyz[1])) * self.p.max_angular_radps)

    def base_force(self, position_xyz, velocity_xyz) -> np.ndarray:
        """Spring-damper to zero in x-y and z damping (what LH renders)."""
        p = self.p
        x = np.asarray(position_xyz, dtype=np.float64)
        v = np.asarray(velocity_xyz, dtype=np.float64)
        f = np.empty(3)
        f[:2] = -p.centering_stiffness_n_per_m * x[:2] - p.centering_damping_n_s_per_m * v[:2]
        f[2] = -p.z_stiffness_n_per_m * x[2] - p.z_damping_n_s_per_m * v[2]
        return f

    def repulsion_on_device(self, force_robot_xy) -> np.ndarray:
        return np.array([self.p.repulsion_gain_x * float(force_robot_xy[0]),
                         self.p.repulsion_gain_y * float(force_robot_xy[1]), 0.0])

    def device_force(self, position_xyz, velocity_xyz, force_robot_xy=(0.0, 0.0)) -> np.ndarray:
        """Total device force (N), clamped to max_force_n in magnitude."""
        f = self.base_force(position_xyz, velocity_xyz) + self.repulsion_on_device(force_robot_xy)
        mag = float(np.sqrt(f @ f))
        if mag > self.p.max_force_n:
            f *= self.p.max_force_n / mag
        return f


class VelocityEstimator:
    """Handle velocity from positions: finite difference through a first-order low-pass."""

    def __init__(self, cutoff_hz: float = 50.0):
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz: must be positive (got {cutoff_hz!r})")
        self.cutoff_hz = cutoff_hz
        self.reset()

    def reset(self) -> None:
        self._last: np.ndarray | None = None
        self.velocity = np.zeros(3)

    def update(self, position_xyz, dt_s: float) -> np.ndarray:
        x = np.asarray(position_xyz, dtype=np.float64)
        if self._last is not None and dt_s > 0:
            raw = (x - self._last) / dt_s
            a = dt_s / (dt_s + 1.0 / (2.0 * math.pi * self.cutoff_hz))
            self.velocity = self.velocity + a * (raw - self.velocity)
        self._last = x.copy()
        return self.velocity.copy()
