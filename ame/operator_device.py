"""The device service with a simulated operator's hand on the simulated Falcon.

``python -m ame.operator_device --subject 3`` runs the ordinary device
service (``services.device``: the same 1 kHz I/O loop, mapping, cmd_vel safety),
with the ``sim-falcon`` backend driven by :class:`SimulatedOperator` instead of a
script. The operator learns the task from the simulator's config reply
(``ame/{robot}/config/sim``: working areas, goal, obstacles), watches the robot
through ``odom`` and the trial through ``sim/events`` (progress), and feels the
force the device renders. This is what ``ame demo`` runs.

With ``--gaze`` the operator's eyes are simulated too (``services.study.gaze``): it
watches the screen (``camera/rgbd``, newest frame only) and publishes where it looks
on ``operator/gaze`` at ``--gaze-rate-hz``, nothing during a blink; the eye-tracker
service with ``source: operator`` turns that into the saliency map
(``ame up local-eyetracker``).

Keys, in addition to the device service's own: reads ``odom``, ``sim/events``
(with ``--gaze`` also ``camera/rgbd``); writes ``operator/gaze`` (GazePoint, with
``--gaze``); queries ``config/sim``.
"""

from __future__ import annotations

import math
import threading
import time

import msgpack
import numpy as np

from common.geometry import yaw_from_quaternion
from common.runtime import run_service
from common.schema import Odometry, RgbdFrame, SimEvent
from services.device.backends import SimFalconBackend
from services.device.config import DeviceConfig
from services.device.falcon_sim import FalconParams, HandParams
from services.device.node import DeviceNode
from services.study.gaze import Camera, GazeModel, GazeModelParams
from services.study.operator import Percept, SimulatedOperator, SubjectParams, task_from_description


class LiveOperator:
    """Adapter: the ``target(t)`` a SimFalconBackend asks for, from a SimulatedOperator."""

    def __init__(self, subject: int, cfg: DeviceConfig):
        self.subject = subject
        self.params = SubjectParams.from_seed(subject)
        self.cfg = cfg
        self.backend: SimFalconBackend | None = None
        self._lock = threading.Lock()
        self._op: SimulatedOperator | None = None
        self._odom = None  # (stamp, x, y, yaw, rx monotonic)
        self._done: tuple = ()
        self._inside: tuple = ()
        self._last_t: float | None = None

    def set_task(self, description: dict) -> None:
        task = task_from_description(description)
        c = self.cfg
        with self._lock:
            self._op = SimulatedOperator(
                task,
                self.params,
                self.subject,
                c.workspace_m,
                c.deadband_m,
                c.max_linear_mps,
                c.max_angular_radps,
                c.centering_stiffness_npm,
            )
            self._done = tuple(False for _ in task.areas)
            self._inside = self._done

    @property
    def ready(self) -> bool:
        return self._op is not None

    def on_odom(self, msg: Odometry) -> None:
        yaw = yaw_from_quaternion(msg.orientation)
        self._odom = (msg.stamp, msg.position[0], msg.position[1], yaw, time.monotonic())

    def on_progress(self, data: dict) -> None:
        areas = data.get("areas") or []
        self._done = tuple(bool(a.get("done")) for a in areas)
        self._inside = tuple(bool(a.get("inside")) for a in areas)

    def on_reset(self) -> None:
        with self._lock:
            if self._op is not None:
                op = self._op
                self._op = SimulatedOperator(
                    op.task,
                    self.params,
                    self.subject,
                    op.ws,
                    op.db,
                    op.vmax,
                    op.wmax,
                    op.centering_npm,
                )
            self._last_t = None
            self._odom = None  # the last trial's pose must not reach the new operator

    def sim_now(self) -> float | None:
        """Sim time now, extrapolated from the last odometry since it arrived."""
        odom = self._odom
        return None if odom is None else odom[0] + (time.monotonic() - odom[4])

    def target(self, t_s: float) -> np.ndarray:
        odom, op = self._odom, self._op
        if odom is None or op is None or len(self._done) != len(op.task.areas):
            return np.zeros(3)
        stamp, x, y, yaw, rx = odom
        now = stamp + (time.monotonic() - rx)  # sim time, extrapolated since arrival
        dt = 0.001 if self._last_t is None else min(max(t_s - self._last_t, 0.0), 0.05)
        self._last_t = t_s
        force = self.backend.rendered_force() if self.backend else (0.0, 0.0, 0.0)
        with self._lock:
            return op.hand_target(
                Percept(now, x, y, yaw, (force[0], force[1]), self._done, self._inside),
                max(dt, 1e-4),
            )

    @property
    def hand_stiffness_npm(self) -> float | None:
        """The simulated hand's stiffness now (it co-contracts to hold a working area)."""
        op = self._op
        return op.stiffness_npm if op is not None else None

    @property
    def phase(self) -> str:
        return self._op.phase if self._op else "waiting"


class LiveGaze:
    """The simulated operator's eyes on the live screen: the newest frame is what the
    screen shows, the operator's state says what it attends, sim time (from odometry)
    clocks the scan path. A new trial (the sim clock going back, a new operator) starts
    a new scan path from the same seed."""

    def __init__(self, operator: LiveOperator, seed: int):
        self.operator, self.seed = operator, int(seed)
        self.params = GazeModelParams.from_seed(operator.subject)
        self.camera: Camera | None = None
        self.model: GazeModel | None = None

    def on_frame(self, frame: RgbdFrame) -> None:
        if frame.T_world_camera is None:
            return  # a camera without a pose: nothing to aim at
        self.camera = Camera(
            frame.width, frame.height, tuple(frame.K), frame.T_world_camera, frame.depth
        )

    def sample(self):
        """The tracker's sample now (services.eyetracker.core.GazeSample, t_s in sim
        time), or None: blinking, or nothing to look at yet."""
        op, cam, now = self.operator._op, self.camera, self.operator.sim_now()
        if op is None or cam is None or now is None:
            return None
        with self.operator._lock:
            if self.model is None or self.model.op is not op or now < self.model._t:
                self.model = GazeModel(op, self.params, self.seed)
            return self.model.sample(now, cam)


class OperatorDeviceNode(DeviceNode):
    """The device service whose sim-falcon hand is a simulated operator."""

    name = "device"

    def __init__(
        self,
        cfg: DeviceConfig,
        runtime=None,
        subject: int = 1,
        gaze: bool = False,
        gaze_rate_hz: float = 60.0,
    ):
        self.operator = LiveOperator(subject, cfg)
        self.live_gaze = LiveGaze(self.operator, subject) if gaze else None
        self.gaze_rate_hz = float(gaze_rate_hz)
        params = self.operator.params
        backend = SimFalconBackend(
            self.operator,
            FalconParams(workspace_m=cfg.workspace_m, max_force_n=cfg.max_force_n),
            HandParams(
                stiffness_npm=params.hand_stiffness_npm,
                damping_nspm=params.hand_damping_nspm,
                mass_kg=cfg.hand_mass_kg,
            ),
        )
        self.operator.backend = backend
        super().__init__(cfg, runtime, backend=backend)

    def setup(self) -> None:
        super().setup()
        self.subscribe(self.keys.odom, lambda m, _s: self.operator.on_odom(m))
        self.subscribe(self.keys.sim_events, self.on_event)
        self.thread(self._fetch_task, "device:task")
        if self.live_gaze is not None:
            self.gaze_pub = self.publisher(self.keys.operator_gaze)
            live_gaze = self.live_gaze
            self.subscribe(self.keys.camera_rgbd, lambda m, _s: live_gaze.on_frame(m))
            self.every(1.0 / self.gaze_rate_hz, self._publish_gaze, name="device:gaze")

    def _publish_gaze(self) -> None:
        s = self.live_gaze.sample()
        if s is None:
            self.count("gaze_none")  # blinking, or no frame / task / odometry yet
            return
        self.gaze_pub.publish(
            stamp=s.t_s, x=s.x, y=s.y, confidence=s.confidence, on_surface=s.on_surface
        )

    def on_event(self, msg: SimEvent, _sample) -> None:
        if msg.kind == "progress":
            self.operator.on_progress(msg.data)
        elif msg.kind in ("reset", "trial_started"):
            self.operator.on_reset()
        elif msg.kind == "env_loaded" and "working_areas" in msg.data:
            self.operator.set_task(msg.data)

    def _fetch_task(self) -> None:
        """Ask the simulator for the environment until it answers."""
        key = self.keys.config("sim")
        while not self.stop_event.is_set() and not self.operator.ready:
            try:
                for reply in self.session.get(key, timeout=1.0):
                    if reply.ok is None:
                        continue
                    body = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
                    env = (body.get("sim") or {}).get("env")
                    if env:
                        self.operator.set_task(env)
                        self.log.info(
                            "simulated operator (subject %d) knows the task in %s",
                            self.operator.subject,
                            env.get("env"),
                        )
                        return
            except Exception as exc:  # keep asking; the sim may not be up yet
                self.rlog.warning("task", f"no environment from the simulator yet: {exc}")
            self.stop_event.wait(0.5)

    def extra_status(self) -> dict:
        return super().extra_status() | {
            "operator": {"subject": self.operator.subject, "phase": self.operator.phase}
        }


def main(argv=None) -> int:
    def extra(p):
        p.add_argument("--subject", type=int, default=1, help="simulated subject (seed)")
        p.add_argument(
            "--gaze",
            action="store_true",
            help="also simulate the operator's eyes: publish operator/gaze",
        )
        p.add_argument(
            "--gaze-rate-hz",
            type=float,
            default=60.0,
            help="gaze sample rate with --gaze (default 60)",
        )

    def make(cfg, rt, args):
        if not math.isfinite(args.subject) or args.subject < 0:
            raise SystemExit("--subject must be a non-negative integer")
        if not (math.isfinite(args.gaze_rate_hz) and 1.0 <= args.gaze_rate_hz <= 500.0):
            raise SystemExit("--gaze-rate-hz must be in [1, 500]")
        return OperatorDeviceNode(
            cfg, rt, subject=args.subject, gaze=args.gaze, gaze_rate_hz=args.gaze_rate_hz
        )

    return run_service(
        OperatorDeviceNode,
        DeviceConfig,
        argv,
        description="device service with a simulated operator's hand",
        extra_args=extra,
        make_node=make,
    )


if __name__ == "__main__":
    raise SystemExit(main())
