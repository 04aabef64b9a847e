"""Lockstep simulation core: SATYRR-like robot, environment, sensors and trial.

No middleware, no environment variables, no wall clock: everything advances only
when :meth:`SimCore.step` is called, so batch studies run as fast as the CPU allows
and the same seed gives the same trajectory. The live node (``node.py``) paces the
same core at real-time factor 1.

Typical batch use::

    core = SimCore("e1_hallway", SimCoreParams(), seed=0)
    core.reset()
    while not core.trial.finished:
        events = core.step(cmd_linear_mps=0.4, cmd_angular_radps=0.0, dt_s=0.1)
        odom = core.odometry()       # OdomSample at core.sim_time_s
        frame = core.render()        # RgbdSample (needs an OpenGL backend)
    print(core.trial.summary())

Each physics step runs in one order: measure state -> LQR torques -> ``mj_step`` ->
odometry drift -> (at ``trial_rate_hz``) contacts, fall check, trial update.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import mujoco
import numpy as np

from common.params import NON_NEGATIVE, POSITIVE, Num, Params, param

from . import control, envs
from .render import CameraSpec, RgbdRenderer
from .trial import Trial

CAMERA_NAME = envs.ROBOT_PREFIX + "head_cam"


@dataclasses.dataclass(frozen=True)
class SimParams(Params):
    """The simulation's scalar parameters; ``services.sim.config.SimConfig`` is this, the
    camera's and the drive limits' parameters (``render.SimCameraParams``,
    ``control.DriveParams``) and the node's own fields."""

    SECTION: ClassVar[str] = "sim"
    timestep_s: float = param(0.0025, Num(1e-4, 0.01))  # physics and LQR step
    odom_rate_hz: float = param(200.0, POSITIVE)  # 1/odom_rate_hz: a whole number of steps
    camera_rate_hz: float = param(10.0, POSITIVE)  # used by the live node; lockstep renders
    depth_noise_m: float = param(0.0, NON_NEGATIVE)  # sigma at 1 m; grows with depth squared
    odom_drift_mps: float = param(0.0, NON_NEGATIVE)  # constant drift speed, seeded direction
    odom_yaw_drift_radps: float = param(0.0, NON_NEGATIVE)  # constant heading drift, seeded sign
    fall_pitch_rad: float = param(0.8, Num(0.2, 1.4))
    collision_debounce_s: float = param(0.5, NON_NEGATIVE)
    collision_separation_m: float = param(0.1, NON_NEGATIVE)
    max_trial_s: float = param(900.0, POSITIVE)
    autostart: bool = True  # a reset also starts the trial

    def validate(self) -> None:
        steps = round(1.0 / (self.odom_rate_hz * self.timestep_s))
        if steps < 1 or abs(steps * self.timestep_s * self.odom_rate_hz - 1.0) > 1e-6:
            self.fail(
                "odom_rate_hz",
                f"1/{self.odom_rate_hz} s must be a whole number of "
                f"timestep_s={self.timestep_s} steps",
            )


@dataclasses.dataclass(frozen=True)
class SimCoreParams(SimParams):
    """Everything the core needs: the parameters, the camera and the drive limits."""

    camera: CameraSpec = CameraSpec()
    trial_rate_hz: float = 100.0  # contacts and trial checked at this rate
    weights: control.LqrWeights = control.LqrWeights()
    limits: control.DriveLimits = control.DriveLimits()

    def validate(self) -> None:
        steps_per_sample(self.timestep_s, self.trial_rate_hz, "trial_rate_hz")


def steps_per_sample(timestep_s: float, rate_hz: float, name: str = "rate") -> int:
    """Physics steps per sensor sample; the period must be a whole number of steps."""
    if rate_hz <= 0:
        raise ValueError(f"{name} must be > 0 (got {rate_hz})")
    n = round(1.0 / (rate_hz * timestep_s))
    if n < 1 or abs(n * timestep_s * rate_hz - 1.0) > 1e-6:
        raise ValueError(
            f"{name}: 1/{rate_hz} s is not a whole number of {timestep_s} s physics steps"
        )
    return n


@dataclasses.dataclass(frozen=True)
class SimEventRecord:
    stamp_s: float
    kind: str
    data: dict


@dataclasses.dataclass(frozen=True)
class OdomSample:
    """T265-like odometry of the chassis (axle centre): world frame, quaternion w,x,y,z."""

    stamp_s: float
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    linear_velocity: tuple[float, float, float]
    angular_velocity: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class RgbdSample:
    """L515-like frame; arrays are fresh copies owned by the caller."""

    stamp_s: float
    width: int
    height: int
    K: tuple[float, float, float, float]
    rgb: np.ndarray
    depth: np.ndarray
    T_world_camera: np.ndarray


@dataclasses.dataclass(frozen=True)
class CameraCapture:
    stamp_s: float
    T_world_camera: np.ndarray


@dataclasses.dataclass(frozen=True)
class RobotState:
    t_s: float
    x: float
    y: float
    yaw_rad: float
    pitch_rad: float
    forward_velocity_mps: float
    yaw_rate_radps: float
    fallen: bool


def _xyz(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SimCore:
    """One robot in one environment, advanced only by :meth:`step`."""

    def __init__(
        self, env: str = "e1_hallway", settings: SimCoreParams = SimCoreParams(), seed: int = 0
    ):
        self.settings = settings
        self.seed = int(seed)
        self.odom_every = steps_per_sample(settings.timestep_s, settings.odom_rate_hz)
        self.trial_every = steps_per_sample(settings.timestep_s, settings.trial_rate_hz)
        bare = envs.bare_floor_model(settings.timestep_s)
        self._bare_ix = control.RobotIndices.from_model(bare)
        self.controller = control.design_controller(
            bare, self._bare_ix, settings.weights, settings.limits
        )
        self._renderer: RgbdRenderer | None = None
        self.model: mujoco.MjModel  # set by load()
        self.load(env)

    # ----------------------------------------------------------------- setup
    def load(self, env: str) -> None:
        """Switch to another environment (by name or task-file path) and reset."""
        spec = envs.load_env(env)
        model = envs.build_spec(spec, self.settings.timestep_s).compile()
        self.close_renderer()
        self.env, self.model = spec, model
        self.data = mujoco.MjData(model)
        self.ix = control.RobotIndices.from_model(model)
        if self.ix.dof_root != self._bare_ix.dof_root:
            raise ValueError("the environment must not add joints before the robot")
        self._is_robot, self._floor, self._obstacle_of, self.obstacle_names = envs.classify_geoms(
            model
        )
        wheels = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, envs.ROBOT_PREFIX + w)
            for w in ("wheel_l", "wheel_r")
        ]
        self._is_body_geom = self._is_robot.copy()
        self._is_body_geom[wheels] = False
        mujoco.mj_forward(model, self.data)
        self.obstacles = envs.extract_obstacles(model, self.data)
        self.trial = Trial(
            spec,
            self.settings.collision_debounce_s,
            self.settings.max_trial_s,
            self.settings.collision_separation_m,
            obstacles=self.obstacles,
        )
        self.reset()

    def reset(self, seed: int | None = None) -> list[SimEventRecord]:
        """Robot back to the start pose, trial reset (and started if ``autostart``)."""
        if seed is not None:
            self.seed = int(seed)
        m, d, ix = self.model, self.data, self.ix
        mujoco.mj_resetData(m, d)
        yaw = math.radians(self.env.start_yaw_deg)
        q = ix.qpos_root
        d.qpos[q : q + 3] = (*self.env.start_xy, ix.wheel_radius_m)
        d.qpos[q + 3 : q + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(m, d)
        self.controller.reset()
        self._noise_rng = np.random.default_rng([self.seed, 1])
        self._drift_rng = np.random.default_rng([self.seed, 2])
        self._drift = np.zeros(3)  # dx, dy, dyaw
        st = self.settings
        heading = self._drift_rng.uniform(-math.pi, math.pi)
        sign = 1.0 if self._drift_rng.uniform() < 0.5 else -1.0
        self._drift_rate = st.timestep_s * np.array(
            [
                st.odom_drift_mps * math.cos(heading),
                st.odom_drift_mps * math.sin(heading),
                sign * st.odom_yaw_drift_radps,
            ]
        )
        self._drifting = bool(st.odom_drift_mps or st.odom_yaw_drift_radps)
        self.step_count = 0
        self.fallen = False
        self.last_command = (0.0, 0.0)
        self.trial.reset()
        events = [SimEventRecord(0.0, "reset", {"env": self.env.name, "seed": self.seed})]
        if self.settings.autostart:
            events += self.start_trial()
        return events

    def place(self, xy, yaw_deg: float = 0.0) -> None:
        """Put the robot upright and at rest at ``xy`` (for tests and scripted studies)."""
        d, q = self.data, self.ix.qpos_root
        yaw = math.radians(yaw_deg)
        d.qpos[q : q + 3] = (float(xy[0]), float(xy[1]), self.ix.wheel_radius_m)
        d.qpos[q + 3 : q + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self.controller.reset()

    def progress(self) -> dict:
        """Trial progress now: dwell timers, collisions, distance (for UIs and logs)."""
        t, tr = self.sim_time_s, self.trial
        return {
            "t_s": t,
            "running": tr.running,
            "elapsed_s": tr.elapsed_s(t),
            "areas": [
                {
                    "name": a.name,
                    "done": p.done,
                    "inside": p.inside,
                    "dwell_s": p.dwell_s(t),
                    "required_s": a.dwell_s,
                }
                for a, p in zip(self.env.working_areas, tr.areas, strict=True)
            ],
            "collisions": tr.collisions,
            "distance_m": tr.distance_m,
            "fallen": self.fallen,
        }

    def start_trial(self) -> list[SimEventRecord]:
        st = self.state()
        return self._records(self.trial.start(self.sim_time_s, (st.x, st.y)))

    def stop_trial(self) -> list[SimEventRecord]:
        return self._records(self.trial.finish(self.sim_time_s, "stopped"))

    @property
    def sim_time_s(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ step
    def step(
        self, cmd_linear_mps: float = 0.0, cmd_angular_radps: float = 0.0, dt_s: float | None = None
    ) -> list[SimEventRecord]:
        """Advance by ``dt_s`` (rounded to whole physics steps; default one step)
        holding the target velocities; returns the events that happened."""
        if dt_s is not None and not dt_s > 0:
            raise ValueError(f"dt_s must be > 0 (got {dt_s})")
        n = 1 if dt_s is None else max(1, round(dt_s / self.settings.timestep_s))
        self.last_command = (float(cmd_linear_mps), float(cmd_angular_radps))
        events: list[SimEventRecord] = []
        for _ in range(n):
            events += self._physics_step(*self.last_command)
        return events

    def _physics_step(self, v_target: float, w_target: float) -> list[SimEventRecord]:
        m, d, ix = self.model, self.data, self.ix
        if self.fallen:
            d.ctrl[:] = 0.0
        else:
            ul, ur = self.controller.torques_tuple(control.measure(d, ix), v_target, w_target)
            d.ctrl[ix.act_wheel_l] = ul
            d.ctrl[ix.act_wheel_r] = ur
        mujoco.mj_step(m, d)
        self.step_count += 1
        self._advance_drift()
        if self.step_count % self.trial_every:
            return []
        touching, body_on_floor = self._contacts()
        events = []
        q = ix.qpos_root
        xy = (float(d.qpos[q]), float(d.qpos[q + 1]))
        if not self.fallen:
            pitch = control.measure(d, ix)[0]
            if abs(pitch) > self.settings.fall_pitch_rad or body_on_floor:
                self.fallen = True
                events.append(("fall", {"pitch_rad": float(pitch), "x": xy[0], "y": xy[1]}))
                events += self.trial.finish(self.sim_time_s, "fall")
        events += self.trial.update(self.sim_time_s, xy, touching)
        return self._records(events) if events else []

    def _contacts(self) -> tuple[set[str], bool]:
        d = self.data
        if d.ncon == 0:
            return set(), False
        g = d.contact.geom[: d.ncon]
        r0, r1 = self._is_robot[g[:, 0]], self._is_robot[g[:, 1]]
        mixed = r0 ^ r1
        if not mixed.any():
            return set(), False
        robot_g = np.where(r0, g[:, 0], g[:, 1])[mixed]
        other = np.where(r0, g[:, 1], g[:, 0])[mixed]
        obs = self._obstacle_of[other]
        touching = {self.obstacle_names[k] for k in obs[obs >= 0]}
        body_on_floor = bool(np.any((other == self._floor) & self._is_body_geom[robot_g]))
        return touching, body_on_floor

    def _advance_drift(self) -> None:
        if self._drifting:
            self._drift += self._drift_rate

    def _records(self, events) -> list[SimEventRecord]:
        t = self.sim_time_s
        return [SimEventRecord(t, kind, data) for kind, data in events]

    # --------------------------------------------------------------- sensors
    @property
    def odom_due(self) -> bool:
        return self.step_count % self.odom_every == 0

    def _drift_transform(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = _rotz(self._drift[2])
        t[:2, 3] = self._drift[:2]
        return t

    def odometry(self) -> OdomSample:
        """Chassis pose and world-frame velocities now, with the configured drift."""
        d, ix = self.data, self.ix
        b = ix.chassis_body
        rot_drift = _rotz(self._drift[2])
        pos = rot_drift @ d.xpos[b] + np.array([self._drift[0], self._drift[1], 0.0])
        quat = np.empty(4)
        qd = np.array([math.cos(self._drift[2] / 2), 0.0, 0.0, math.sin(self._drift[2] / 2)])
        mujoco.mju_mulQuat(quat, qd, d.xquat[b])
        a = ix.dof_root
        lin = rot_drift @ d.qvel[a : a + 3]
        ang = rot_drift @ (d.xmat[b].reshape(3, 3) @ d.qvel[a + 3 : a + 6])
        w, x, y, z = map(float, quat)
        return OdomSample(self.sim_time_s, _xyz(pos), (w, x, y, z), _xyz(lin), _xyz(ang))

    def state(self) -> RobotState:
        """Ground-truth robot state (no drift)."""
        d, ix = self.data, self.ix
        s = control.measure(d, ix)
        q = ix.qpos_root
        x, y = d.qpos[q], d.qpos[q + 1]
        return RobotState(
            self.sim_time_s,
            float(x),
            float(y),
            control.heading_of(d, ix),
            float(s[0]),
            float(s[2]),
            float(s[3]),
            self.fallen,
        )

    def new_renderer(self) -> RgbdRenderer:
        """A renderer bound to the current model; use it on the thread that made it."""
        return RgbdRenderer(self.model, CAMERA_NAME, self.settings.camera)

    def capture(self, renderer: RgbdRenderer | None = None) -> CameraCapture:
        """Snapshot the camera's view now (needs ``data``; fast)."""
        r = renderer or self._default_renderer()
        pose = self._drift_transform() @ r.capture(self.data)
        return CameraCapture(self.sim_time_s, pose)

    def draw(self, cap: CameraCapture, renderer: RgbdRenderer | None = None) -> RgbdSample:
        """Render a capture into an RGB-D frame (does not read ``data``; slow)."""
        r = renderer or self._default_renderer()
        rgb, depth = r.draw()
        sigma = self.settings.depth_noise_m
        if sigma > 0:
            valid = depth > 0
            noise = self._noise_rng.normal(0.0, 1.0, depth.shape).astype(np.float32)
            depth = np.where(valid, depth + noise * sigma * depth * depth, 0.0)
            cam = self.settings.camera
            depth[(depth < cam.depth_min_m) | (depth > cam.depth_max_m)] = 0.0
            depth = depth.astype(np.float32)
        cam = self.settings.camera
        return RgbdSample(
            cap.stamp_s,
            cam.width_px,
            cam.height_px,
            cam.intrinsics(),
            rgb,
            depth,
            cap.T_world_camera.copy(),
        )

    def render(self) -> RgbdSample:
        """Capture and draw in one call (lockstep use)."""
        return self.draw(self.capture())

    def _default_renderer(self) -> RgbdRenderer:
        if self._renderer is None:
            self._renderer = self.new_renderer()
        return self._renderer

    def close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        self.close_renderer()

    # ---------------------------------------------------------------- export
    def robot_geometry(self) -> dict:
        """Robot dimensions other services calibrate against (metres)."""
        ix, m = self.ix, self.model
        wheel = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, envs.ROBOT_PREFIX + "wheel_l")
        half_width = ix.half_track_m + float(m.geom_size[wheel][1])
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        return {
            "wheel_radius_m": ix.wheel_radius_m,
            "half_track_m": ix.half_track_m,
            "half_width_m": half_width,
            "footprint_radius_m": round(math.hypot(ix.wheel_radius_m, half_width), 4),
            "camera_height_m": round(ix.wheel_radius_m + float(m.cam_pos[cam][2]), 4),
            "camera_forward_m": float(m.cam_pos[cam][0]),
            "mass_kg": round(float(m.body_subtreemass[ix.chassis_body]), 3),
        }

    def describe(self) -> dict:
        """Environment geometry for other services (haptics calibration, mapping tests)."""
        by_name = {o.name: o for o in self.obstacles}
        areas = []
        for a in self.env.working_areas:
            obs = by_name.get(a.obstacle)
            areas.append(
                {
                    "name": a.name,
                    "center": list(a.center),
                    "half_size": list(a.half_size),
                    "yaw_deg": a.yaw_deg,
                    "dwell_s": a.dwell_s,
                    "obstacle": a.obstacle,
                    "distance_to_obstacle_m": None
                    if obs is None
                    else round(obs.distance_m(a.center), 4),
                }
            )
        g = self.env.goal
        return {
            "env": self.env.name,
            "description": self.env.description,
            "robot": self.robot_geometry(),
            "start": {"xy": list(self.env.start_xy), "yaw_deg": self.env.start_yaw_deg},
            "working_areas": areas,
            "goal": {
                "center": list(g.center),
                "half_size": list(g.half_size),
                "yaw_deg": g.yaw_deg,
            },
            "obstacles": [o.to_dict() for o in self.obstacles],
        }
