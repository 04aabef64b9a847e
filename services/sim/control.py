"""Balance and velocity control of the wheeled inverted pendulum (pure MuJoCo + SciPy).

The gains come from MuJoCo's own linearisation of the robot standing upright on a
flat floor: ``mujoco.mjd_transitionFD`` gives the discrete-time Jacobians of one
physics step in tangent space, from which we keep the six coordinates that matter
for balancing and driving:

    s = [pitch, pitch_rate, forward_velocity, yaw_rate, wheel_speed_l, wheel_speed_r]

and add two integrator states (forward-velocity error and yaw-rate error) so steady
commands are tracked without offset despite joint damping. ``scipy.linalg.
solve_discrete_are`` then gives the infinite-horizon LQR gain ``K`` and the control
law is ``u = -K (x - x_ref)``, ``u`` being the two wheel torques in N m.

Positions (x, y, yaw) and wheel angles are left out: the dynamics do not depend on
them (symmetry), and y is not controllable in a linearisation anyway.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import mujoco
import numpy as np
import scipy.linalg

from common.params import POSITIVE, Params, param

STATE_NAMES = (
    "pitch",
    "pitch_rate",
    "forward_velocity",
    "yaw_rate",
    "wheel_speed_l",
    "wheel_speed_r",
)


@dataclasses.dataclass(frozen=True)
class LqrWeights:
    """Diagonal LQR weights; the units follow the state (rad, rad/s, m/s, N m)."""

    pitch: float = 100.0
    pitch_rate: float = 1.0
    forward_velocity: float = 300.0
    yaw_rate: float = 20.0
    wheel_speed: float = 1e-3
    velocity_integral: float = 1.0
    yaw_integral: float = 150.0
    torque: float = 0.5

    def q_matrix(self) -> np.ndarray:
        return np.diag(
            [
                self.pitch,
                self.pitch_rate,
                self.forward_velocity,
                self.yaw_rate,
                self.wheel_speed,
                self.wheel_speed,
                self.velocity_integral,
                self.yaw_integral,
            ]
        )

    def r_matrix(self) -> np.ndarray:
        return np.diag([self.torque, self.torque])


@dataclasses.dataclass(frozen=True)
class DriveParams(Params):
    """The drive limits a config file sets; ``services.sim.config.SimConfig`` derives from this."""

    SECTION: ClassVar[str] = "sim"
    max_linear_mps: float = param(1.0, POSITIVE)  # targets are clipped to these
    max_angular_radps: float = param(1.5, POSITIVE)


@dataclasses.dataclass(frozen=True)
class DriveLimits(DriveParams):
    """Command limits and reference shaping applied before the LQR."""

    max_linear_accel_mps2: float = 1.0
    max_angular_accel_radps2: float = 4.0
    max_torque_nm: float = 12.0
    integral_limit: float = 0.5


@dataclasses.dataclass(frozen=True)
class RobotIndices:
    """Addresses of the robot's joints and geoms inside a compiled model."""

    qpos_root: int
    dof_root: int
    dof_wheel_l: int
    dof_wheel_r: int
    act_wheel_l: int
    act_wheel_r: int
    chassis_body: int
    wheel_radius_m: float
    half_track_m: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, prefix: str = "robot/") -> "RobotIndices":
        def jid(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + name)

        def aid(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, prefix + name)

        root, wl, wr = jid("root"), jid("wheel_l"), jid("wheel_r")
        if min(root, wl, wr, aid("wheel_l"), aid("wheel_r")) < 0:
            raise ValueError(f"model lacks the robot joints/actuators with prefix {prefix!r}")
        wheel_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, prefix + "wheel_l")
        wheel_body = model.jnt_bodyid[wl]
        return cls(
            qpos_root=int(model.jnt_qposadr[root]),
            dof_root=int(model.jnt_dofadr[root]),
            dof_wheel_l=int(model.jnt_dofadr[wl]),
            dof_wheel_r=int(model.jnt_dofadr[wr]),
            act_wheel_l=aid("wheel_l"),
            act_wheel_r=aid("wheel_r"),
            chassis_body=int(model.jnt_bodyid[root]),
            wheel_radius_m=float(model.geom_size[wheel_geom][0]),
            half_track_m=float(abs(model.body_pos[wheel_body][1])),
        )


def _quat_terms(qpos, q: int):
    w, x, y, z = qpos[q + 3], qpos[q + 4], qpos[q + 5], qpos[q + 6]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return r00, r10, r20, r21, r22


def measure(data: mujoco.MjData, ix: RobotIndices) -> tuple[float, ...]:
    """The six LQR coordinates (``STATE_NAMES``) as plain floats, heading-independent.

    Read from ``qpos``/``qvel`` directly, so it is exact right after ``mj_step``.
    """
    r00, r10, r20, r21, r22 = _quat_terms(data.qpos, ix.qpos_root)
    heading = math.atan2(r10, r00)
    pitch = math.atan2(-r20, math.hypot(r00, r10))
    qv = data.qvel
    a = ix.dof_root
    forward = qv[a] * math.cos(heading) + qv[a + 1] * math.sin(heading)
    yaw_rate = r20 * qv[a + 3] + r21 * qv[a + 4] + r22 * qv[a + 5]
    return (
        float(pitch),
        float(qv[a + 4]),
        float(forward),
        float(yaw_rate),
        float(qv[ix.dof_wheel_l]),
        float(qv[ix.dof_wheel_r]),
    )


def measure_state(model: mujoco.MjModel, data: mujoco.MjData, ix: RobotIndices) -> np.ndarray:
    """:func:`measure` as an array."""
    del model
    return np.array(measure(data, ix))


def heading_of(data: mujoco.MjData, ix: RobotIndices) -> float:
    r00, r10, *_ = _quat_terms(data.qpos, ix.qpos_root)
    return math.atan2(r10, r00)


def _settle_upright(model: mujoco.MjModel, data: mujoco.MjData, ix: RobotIndices) -> None:
    """Let the robot sink into the floor contacts while pitch and x/y are held fixed."""
    q, a = ix.qpos_root, ix.dof_root
    mujoco.mj_resetData(model, data)
    data.qpos[q : q + 3] = (0.0, 0.0, ix.wheel_radius_m)
    data.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
    for _ in range(400):
        mujoco.mj_step(model, data)
        data.qpos[q : q + 2] = 0.0
        data.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
        vz = data.qvel[a + 2]
        data.qvel[:] = 0.0
        data.qvel[a + 2] = vz
    data.qvel[:] = 0.0
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)


def linearise(model: mujoco.MjModel, ix: RobotIndices) -> tuple[np.ndarray, np.ndarray]:
    """Reduced discrete-time (A, B) of one physics step about upright rest.

    ``model`` should hold the robot on a flat floor with nothing else nearby.
    Returns A (6x6) and B (6x2) over ``STATE_NAMES`` and (wheel_l, wheel_r) torques.
    """
    data = mujoco.MjData(model)
    _settle_upright(model, data, ix)
    nv, nu = model.nv, model.nu
    a_full = np.zeros((2 * nv + model.na, 2 * nv + model.na))
    b_full = np.zeros((2 * nv + model.na, nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, a_full, b_full, None, None)
    a = ix.dof_root
    idx = [a + 4, nv + a + 4, nv + a, nv + a + 5, nv + ix.dof_wheel_l, nv + ix.dof_wheel_r]
    cols = [ix.act_wheel_l, ix.act_wheel_r]
    return a_full[np.ix_(idx, idx)], b_full[np.ix_(idx, cols)]


def augment_with_integrators(a_r: np.ndarray, b_r: np.ndarray, dt_s: float):
    """Add integrals of forward-velocity and yaw-rate error as two more states."""
    n = a_r.shape[0]
    a_aug = np.eye(n + 2)
    a_aug[:n, :n] = a_r
    a_aug[n, 2] = dt_s
    a_aug[n + 1, 3] = dt_s
    b_aug = np.zeros((n + 2, b_r.shape[1]))
    b_aug[:n] = b_r
    return a_aug, b_aug


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Discrete infinite-horizon LQR gain K (u = -K x)."""
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


class WipController:
    """LQR that balances pitch and tracks target forward velocity and yaw rate.

    Call :meth:`torques` once per physics step with the measured state.
    """

    def __init__(
        self, gain: np.ndarray, ix: RobotIndices, dt_s: float, limits: DriveLimits = DriveLimits()
    ):
        if gain.shape != (2, 8):
            raise ValueError(f"gain must be 2x8 (got {gain.shape})")
        self.gain = gain
        self._rows = [tuple(float(k) for k in row) for row in gain]
        self.ix = ix
        self.dt_s = float(dt_s)
        self.limits = limits
        self.reset()

    def reset(self) -> None:
        self.v_ref = 0.0
        self.w_ref = 0.0
        self.integral = [0.0, 0.0]

    def _shape(self, v_target: float, w_target: float) -> None:
        lim = self.limits
        v_target = min(max(v_target, -lim.max_linear_mps), lim.max_linear_mps)
        w_target = min(max(w_target, -lim.max_angular_radps), lim.max_angular_radps)
        dv = lim.max_linear_accel_mps2 * self.dt_s
        dw = lim.max_angular_accel_radps2 * self.dt_s
        self.v_ref += min(max(v_target - self.v_ref, -dv), dv)
        self.w_ref += min(max(w_target - self.w_ref, -dw), dw)

    def reference(self) -> np.ndarray:
        """The state the LQR drives to: upright, at the shaped targets, wheels rolling."""
        return np.array(self._reference())

    def _reference(self) -> tuple[float, ...]:
        r, b = self.ix.wheel_radius_m, self.ix.half_track_m
        v, w = self.v_ref, self.w_ref
        return (0.0, 0.0, v, w, (v - w * b) / r, (v + w * b) / r)

    def torques(self, state, v_target: float, w_target: float) -> np.ndarray:
        """Wheel torques (left, right) in N m for the measured ``state`` (six values)."""
        return np.array(self.torques_tuple(state, v_target, w_target))

    def torques_tuple(self, state, v_target: float, w_target: float) -> tuple[float, float]:
        """:meth:`torques` in plain floats (the per-step path; no numpy overhead)."""
        if not (math.isfinite(v_target) and math.isfinite(w_target)):
            v_target, w_target = 0.0, 0.0
        self._shape(float(v_target), float(w_target))
        err = [s - r for s, r in zip(state, self._reference(), strict=True)]
        lim = self.limits.integral_limit
        ig = self.integral
        ig[0] = min(max(ig[0] + self.dt_s * err[2], -lim), lim)
        ig[1] = min(max(ig[1] + self.dt_s * err[3], -lim), lim)
        err += ig
        tmax = self.limits.max_torque_nm
        out = []
        for row in self._rows:
            u = -sum(k * e for k, e in zip(row, err, strict=True))
            out.append(min(max(u, -tmax), tmax))
        return out[0], out[1]


def design_controller(
    model: mujoco.MjModel,
    ix: RobotIndices,
    weights: LqrWeights = LqrWeights(),
    limits: DriveLimits = DriveLimits(),
) -> WipController:
    """Linearise ``model`` (robot on a bare floor) and build the LQR controller."""
    a_r, b_r = linearise(model, ix)
    dt = float(model.opt.timestep)
    a_aug, b_aug = augment_with_integrators(a_r, b_r, dt)
    gain = lqr_gain(a_aug, b_aug, weights.q_matrix(), weights.r_matrix())
    return WipController(gain, ix, dt, limits)
