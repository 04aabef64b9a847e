"""The whole AME loop in one process, in lockstep, faster than real time.

It calls the same step objects, with the same config sections and in the same
order, as the distributed services do over Zenoh (no node module, no Zenoh here):

    sim (SimCore) --frame--> SaliencyStep --> MapperStep --> MemoryStep
        --> HapticsStep --> DeviceStep (safety gate, mapping) + FalconSim
        <-- simulated operator's hand

What differs from the live system is only the clock and the transport: here
everything advances when the loop says so (sim time), so a trial takes as long as
the CPU needs, and the same seeds give the same trial. The decisions (frame
ordering, clock resets, stale inputs, which window is published) are the steps',
so they are the services' own; ``tests/test_study_equivalence.py`` checks that the
transport (encoding, joining frames with their saliency, publishing) loses nothing
on the same recorded input.

Rates: physics at the sim's timestep (2.5 ms); device, hand and haptic force at
``device_rate_hz`` (default 100 Hz: the operator re-plans at 50 Hz, the hand
model integrates in 0.5 ms substeps inside each tick, and the force only changes
as fast as the robot moves; the live device loop runs at 1 kHz); camera,
saliency, mapping and memory at ``camera_rate_hz`` (10 Hz, the paper's AME
rate); the occupancy map reaches haptics every ``mapper.occupancy_period_s``
(0.5 s) and the attentiveness map every ``memory.publish_period_s`` (0.1 s), the
periods the services publish them on. Each rate must be a whole number of the tick
below it (services/study/schedule.py refuses one that is not).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from common.config import (
    DeviceConfig,
    EyetrackerConfig,
    HapticsConfig,
    MapperConfig,
    MemoryConfig,
    SaliencyConfig,
)
from common.geometry import yaw_from_quaternion
from services.eyetracker.core import EyetrackerStep
from services.haptics.core import extract_obstacles, forces
from services.mapper.core import MapperStep
from services.mapper.tilegrid import window_to_cells
from services.memory.core import MemoryStep
from services.saliency.core import SaliencyStep, as_received
from services.sim.core import SimCore, SimSettings
from services.sim.render import CameraSpec
from services.study.awareness import AwarenessRecorder
from services.study.chain import HapticDevice
from services.study.gaze import Camera, GazeModel, GazeParams
from services.study.operator import (
    Percept,
    SimulatedOperator,
    SubjectParams,
    Task,
    task_from_description,
)
from services.study.schedule import Schedule

ENV_ALIASES = {"e1": "e1_hallway", "e2": "e2_warehouse"}
# Study conditions that are a haptic mode with another saliency source: amgpf-gaze is
# AMGPF whose saliency map is the eye-tracker service's foveal map around the
# simulated operator's gaze (services/study/gaze.py) instead of the image saliency.
GAZE_MODES = {"amgpf-gaze": "amgpf"}


def haptic_mode(mode: str) -> str:
    return GAZE_MODES.get(mode, mode)


def env_name(env: str) -> str:
    return ENV_ALIASES.get(env, env)


@dataclass(frozen=True)
class PipelineSettings:
    camera_width_px: int = 160
    camera_height_px: int = 120
    camera_rate_hz: float = 10.0
    device_rate_hz: float = 100.0
    max_trial_s: float = 420.0
    trace_rate_hz: float = 10.0


@dataclass
class Configs:
    """Service configs the lockstep chain uses (the same dataclasses as the services)."""

    saliency: SaliencyConfig = field(default_factory=SaliencyConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    haptics: HapticsConfig = field(default_factory=HapticsConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    eyetracker: EyetrackerConfig = field(default_factory=EyetrackerConfig)


# --------------------------------------------------------------------------- perception


class Perception:
    """Saliency -> mapper -> memory, as the three services chain them."""

    def __init__(self, cfg: Configs):
        self.cfg = cfg
        self.saliency = SaliencyStep(cfg.saliency)
        self.mapper = MapperStep(cfg.mapper)
        self.memory = MemoryStep(cfg.memory)
        self.occ = self.mapper.occ
        self.mem = self.memory.mem
        self.timing = {"saliency": 0.0, "mapper": 0.0, "memory": 0.0}

    @property
    def camera_xy(self) -> tuple[float, float] | None:
        return self.mapper.camera_xy

    def frame(self, stamp_s: float, rgb, depth, K, T_world_camera, saliency=None):
        """One frame through the chain; returns (saliency map, projection or None).
        ``saliency``: a map from another source (the eye tracker's) in place of the image
        saliency."""
        t0 = time.perf_counter()
        if saliency is not None:
            sal = saliency
        else:
            sal = self.saliency.frame(rgb, depth).saliency
            if self.saliency.quantise:  # what the mapper gets from the node (8-bit wire)
                sal = as_received(sal)
        t1 = time.perf_counter()
        # a rejected frame gets no saliency map; the mapper never maps it (as over Zenoh)
        proj = (
            None
            if sal is None
            else self.mapper.frame(stamp_s, depth, K, T_world_camera, sal).projection
        )
        t2 = time.perf_counter()
        if proj is not None:
            self.memory.visible(
                stamp_s, proj.cells, proj.saliency, self.cfg.mapper.resolution_m, proj.camera_xy
            )
        t3 = time.perf_counter()
        self.timing["saliency"] += t1 - t0
        self.timing["mapper"] += t2 - t1
        self.timing["memory"] += t3 - t2
        return sal, proj

    def occupancy_window(self):
        """(data, origin, resolution) as the mapper publishes it (window around the camera)."""
        win = self.mapper.occupancy_window()
        res = self.cfg.mapper.resolution_m
        return win.data, (win.bounds[0] * res, win.bounds[1] * res), res

    def attentiveness_window(self):
        """(data, origin, resolution) as the memory publishes it: a window around the
        robot, whose position the memory takes from VisibleCells.camera_xy."""
        _stamp, origin, data = self.memory.window()
        return data, origin, self.cfg.memory.resolution_m


# --------------------------------------------------------------------------- one trial


@dataclass(frozen=True)
class TrialSpec:
    env: str
    mode: str
    subject: int
    repetition: int = 0
    study_seed: int | None = None  # ``ame study --seed``; None: the default population
    order: int = -1  # position in the subject's trial sequence (0-11)

    @property
    def seed(self) -> int:
        # amgpf-gaze shares AMGPF's seed: the same trial, with gaze in place of saliency
        base = (
            1000 * self.subject
            + 10 * self.repetition
            + {"amgpf": 1, "gpf": 2, "lh": 3, "amgpf-gaze": 1}[self.mode]
        )
        if self.study_seed is None:
            return base
        return (base + 1_000_003 * (int(self.study_seed) + 1)) % (2**31 - 1)

    @property
    def key(self) -> str:
        k = f"{env_name(self.env)}-{self.mode}-s{self.subject:02d}-r{self.repetition}"
        return k if self.study_seed is None else f"{k}-S{self.study_seed}"


def task_from_sim(core: SimCore) -> Task:
    return task_from_description(core.describe())


@dataclass
class TrialResult:
    spec: dict
    subject_params: dict
    metrics: dict
    trace: dict
    events: list
    timing_s: dict
    awareness: dict = field(default_factory=dict)  # when the operator knew each obstacle

    def to_json(self) -> dict:
        return {
            "spec": self.spec,
            "subject_params": self.subject_params,
            "metrics": self.metrics,
            "events": self.events,
            "timing_s": self.timing_s,
            "awareness": self.awareness,
        }


class LockstepTrial:
    """Runs one trial of one simulated subject with one haptic mode."""

    def __init__(
        self,
        spec: TrialSpec,
        settings: PipelineSettings = PipelineSettings(),
        cfg: Configs | None = None,
        subject: SubjectParams | None = None,
    ):
        self.spec, self.settings = spec, settings
        self.cfg = cfg or Configs()
        cam = CameraSpec(width_px=settings.camera_width_px, height_px=settings.camera_height_px)
        sim_settings = SimSettings(
            camera=cam, camera_rate_hz=settings.camera_rate_hz, max_trial_s=settings.max_trial_s
        )
        self.schedule = Schedule.of(  # before the simulator: refused rates leave nothing open
            physics_step_s=sim_settings.timestep_s,
            device_rate_hz=settings.device_rate_hz,
            camera_rate_hz=settings.camera_rate_hz,
            occupancy_period_s=self.cfg.mapper.occupancy_period_s,
            attentiveness_period_s=self.cfg.memory.publish_period_s,
            trace_rate_hz=settings.trace_rate_hz,
        )
        self.sim = SimCore(env_name(spec.env), sim_settings, seed=spec.seed)
        self.perception = Perception(self.cfg)
        # ``subject``: a sweep over an operator trait (knobs.py); else drawn from the seed
        self.subject = subject or SubjectParams.from_seed(spec.subject, spec.study_seed)
        dc = self.cfg.device
        self.operator = SimulatedOperator(
            task_from_sim(self.sim),
            self.subject,
            spec.seed,
            dc.workspace_m,
            dc.deadband_m,
            dc.max_linear_mps,
            dc.max_angular_radps,
            dc.centering_stiffness_npm,
        )
        self.chain = HapticDevice.operated(
            replace(self.cfg.haptics, mode=haptic_mode(spec.mode)),
            dc,
            self.operator,
            self.subject.hand_stiffness_npm,
            self.subject.hand_damping_nspm,
        )
        self.haptics = self.chain.haptics
        self.device = self.chain.device  # the safety gate, the mapping, the I/O cycle
        self.mapping = self.device.mapping
        self.awareness = AwarenessRecorder(
            self.operator.task.obstacles,
            self.cfg.mapper.resolution_m,
            self.cfg.haptics.obstacle_radius_m,
            self.cfg.haptics.occupied_threshold,
        )
        self.gaze = GazeSaliency(self) if spec.mode in GAZE_MODES else None

    def run(self) -> TrialResult:
        st, sim = self.settings, self.sim
        sched = self.schedule
        dt_dev = sched.tick_s
        events = [e.__dict__ for e in sim.reset(self.spec.seed)]
        n_areas = len(sim.env.working_areas)
        cmd = (0.0, 0.0)
        dev_force = np.zeros(3)
        trace = {
            k: []
            for k in (
                "t",
                "x",
                "y",
                "yaw",
                "v_cmd",
                "w_cmd",
                "fx",
                "fy",
                "fx_gpf",
                "fy_gpf",
                "f_device",
                "phase",
                "attn_ok",
            )
        }
        timing = {"physics": 0.0, "render": 0.0, "haptics": 0.0, "awareness": 0.0}
        occ_window = None
        force_sum = contention = 0.0
        clamped = gpf_over = 0
        dc = self.cfg.device
        tick = n_frames = 0
        attn_window = None
        self.chain.start(sim.sim_time_s)
        wall0 = time.perf_counter()
        while sim.trial.running and not sim.fallen and self.operator.phase != "done":
            t0 = time.perf_counter()
            for _ in range(sched.physics_per_tick):
                for e in sim.step(*cmd):
                    events.append(e.__dict__)
            t1 = time.perf_counter()
            timing["physics"] += t1 - t0
            now = sim.sim_time_s
            odo = sim.odometry()
            yaw = yaw_from_quaternion(odo.orientation)
            self.haptics.odometry(now, odo.position, odo.orientation, odo.linear_velocity, now)
            if sched.frame_due(tick + 1):
                t2 = time.perf_counter()
                frame = sim.render()
                t3 = time.perf_counter()
                timing["render"] += t3 - t2
                sal = self.gaze.frame(frame) if self.gaze else None
                if self.gaze is None or sal is not None:
                    self.perception.frame(
                        frame.stamp_s,
                        frame.rgb,
                        frame.depth,
                        frame.K,
                        frame.T_world_camera,
                        saliency=sal,
                    )
                if self.perception.camera_xy is not None:
                    # (gaze mode: no map until the first frame with usable gaze)
                    if sched.occupancy_due(n_frames) or occ_window is None:
                        occ_window = self.perception.occupancy_window()
                        self.haptics.occupancy(*occ_window, now)
                    if sched.attentiveness_due(n_frames) or attn_window is None:
                        attn_window = self.perception.attentiveness_window()
                        self.haptics.attentiveness(*attn_window, now)
                    t3 = time.perf_counter()
                    self.awareness.step(
                        now,
                        odo.position[:2],
                        *self.operator.awareness(now),
                        occ_window,
                        attn_window,
                    )
                    timing["awareness"] += time.perf_counter() - t3
                n_frames += 1
            t4 = time.perf_counter()
            prog = sim.trial

            def see(force, odo=odo, yaw=yaw, now=now, prog=prog):
                return Percept(
                    now,
                    odo.position[0],
                    odo.position[1],
                    yaw,
                    (float(force[0]), float(force[1])),
                    tuple(a.done for a in prog.areas),
                    tuple(a.inside for a in prog.areas),
                )

            dev = self.chain.tick(now, dt_dev, see)
            out, dev_force = dev.haptics, dev.rendered
            clamped += dev.sample is not None and dev.sample.wanted_n > dc.max_force_n
            gpf_over += float(np.hypot(*out.force_gpf)) > dc.max_force_n
            cmd = (dev.command.linear_mps, dev.command.angular_radps)  # zero when gated
            timing["haptics"] += time.perf_counter() - t4
            # metrics: average rendered force; control contention = repulsive force
            # against the operator's intended hand displacement (N s)
            force_sum += float(np.hypot(*self.chain.backend.rendered_force()[:2])) * dt_dev
            intent = self.operator.intent
            norm = float(np.hypot(*intent))
            if norm > 1e-4:
                rep_dev = self.mapping.repulsion_on_device(out.force)[:2]
                contention += max(0.0, -float(rep_dev @ intent) / norm) * dt_dev
            if sched.trace_due(tick):
                for k, v in (
                    ("t", now),
                    ("x", odo.position[0]),
                    ("y", odo.position[1]),
                    ("yaw", yaw),
                    ("v_cmd", cmd[0]),
                    ("w_cmd", cmd[1]),
                    ("fx", out.force[0]),
                    ("fy", out.force[1]),
                    ("fx_gpf", out.force_gpf[0]),
                    ("fy_gpf", out.force_gpf[1]),
                    ("f_device", float(np.linalg.norm(dev_force[:2]))),
                    ("phase", self.operator.phase),
                    ("attn_ok", out.attentiveness_ok),
                ):
                    trace[k].append(v)
            tick += 1
        if sim.trial.running:
            reason = "operator_done" if self.operator.phase == "done" else "stopped"
            for e in sim.stop_trial() if reason == "stopped" else []:
                events.append(e.__dict__)
        wall = time.perf_counter() - wall0
        summary = sim.trial.summary()
        elapsed = float(summary.get("completion_time_s") or sim.trial.elapsed_s(sim.sim_time_s))
        metrics = {
            "completed": bool(summary.get("outcome") == "goal"),
            "outcome": summary.get("outcome"),
            "completion_time_s": elapsed,
            "collisions": int(summary.get("collisions", 0)),
            "distance_m": float(summary.get("distance_m", 0.0)),
            "average_speed_mps": float(summary.get("distance_m", 0.0)) / max(elapsed, 1e-9),
            "average_force_n": force_sum / max(sim.sim_time_s, 1e-9),
            "contention_ns": contention,
            "contention_n": contention / max(sim.sim_time_s, 1e-9),
            "areas_done": int(sum(a.done for a in sim.trial.areas)),
            "n_areas": n_areas,
            "fell": bool(sim.fallen),
            "backouts": self.operator.log.backouts,
            "unstucks": self.operator.log.unstucks,
            "sim_time_s": sim.sim_time_s,
            "frames": n_frames,
            "timed_out": summary.get("outcome") == "timeout",
            "force_clamped_fraction": clamped / max(tick, 1),
            "gpf_over_clamp_fraction": gpf_over / max(tick, 1),
            "device_ticks": tick,
            "max_trial_s": st.max_trial_s,
        }
        areas = gpf_at_area_centres(self.perception, sim.env, self.cfg.haptics)
        metrics["gpf_at_areas_n"] = areas
        metrics["gpf_at_area_centres_n"] = float(np.mean(list(areas.values())))
        aware = self.awareness.finish()
        metrics |= aware["metrics"]
        if self.gaze is not None:
            metrics |= self.gaze.metrics()
            timing["gaze"] = self.gaze.time_s
        timing.update({k: v for k, v in self.perception.timing.items()})
        timing["wall"] = wall
        res = TrialResult(
            asdict(self.spec) | {"key": self.spec.key, "seed": self.spec.seed},
            self.subject.to_dict(),
            metrics,
            trace,
            _jsonable(events),
            timing,
            aware["record"],
        )
        sim.close()
        return res


class GazeSaliency:
    """The amgpf-gaze condition's saliency source: the simulated operator's gaze on the
    frame (:class:`services.study.gaze.GazeModel`), the newest sample a tracker would
    have delivered by the frame's time, turned into the map by the eye-tracker core
    (``EyetrackerStep``, as the eye-tracker service does). A frame whose gaze is lost
    (a blink longer than the timeout, gaze off the screen) gets no map and so, as the
    mapper's join drops it in the live system, does not reach the mapper or memory."""

    def __init__(self, trial: LockstepTrial):
        spec = trial.spec
        self.params = GazeParams.from_seed(spec.subject, spec.study_seed)
        self.model = GazeModel(trial.operator, self.params, spec.seed)
        self.step = EyetrackerStep(trial.cfg.eyetracker)
        self.lost: dict[str, int] = {}
        self.used = 0
        self.time_s = 0.0

    def frame(self, frame):
        t0 = time.perf_counter()
        h, w = frame.depth.shape
        cam = Camera(w, h, tuple(frame.K), frame.T_world_camera, frame.depth)
        sample = self.model.latest(frame.stamp_s, cam)
        out = self.step.frame(sample, frame.stamp_s, w, h, frame.K, frame.depth)
        sal = out.saliency
        if out.lost is not None:
            self.lost[out.lost] = self.lost.get(out.lost, 0) + 1
        else:
            self.used += 1
        self.time_s += time.perf_counter() - t0
        return sal

    def metrics(self) -> dict:
        c = self.model.counts
        n = max(c["fixations"], 1)
        return {
            "gaze_frames_used": self.used,
            "gaze_frames_lost": dict(self.lost),
            "gaze_fixations": c["fixations"],
            "gaze_blinks": c["blinks"],
            "gaze_fixation_share": {k: c[k] / n for k in ("obstacle", "path", "scan", "centre")},
            "gaze_params": self.params.to_dict(),
        }


def gpf_at_area_centres(perception: Perception, env, haptics_cfg: HapticsConfig) -> dict:
    """Unclamped |GPF| (N) with the robot at rest at each working-area centre, on the
    occupancy map ``perception`` has built: what the paper's "approximately 10 N in the
    middle of a working area" is calibrated on (``ame calibrate``)."""
    gp = haptics_cfg  # the config section is the core's GpfParams
    res = perception.cfg.mapper.resolution_m
    out = {}
    for area in env.working_areas:
        cx, cy = area.center
        r = gp.obstacle_radius_m + 2 * res
        i0, j0, i1, j1 = window_to_cells(cx - r, cy - r, cx + r, cy + r, res)
        grid = perception.occ.render(i0, j0, i1, j1)
        xs, ys = extract_obstacles(
            grid, (i0 * res, j0 * res), res, (cx, cy), gp.obstacle_radius_m, gp.occupied_threshold
        )
        pair = forces(xs, ys, None, (cx, cy), (0.0, 0.0), gp)
        out[area.name] = float(np.hypot(*pair.gpf))
    return out


def _jsonable(events: list) -> list:
    out = []
    for e in events:
        out.append({k: (v if not isinstance(v, np.generic) else v.item()) for k, v in e.items()})
    return out
