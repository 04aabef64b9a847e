"""Zenoh wrapper of the simulator: the live clock (real-time factor 1 by default).

Reads
- ``ame/{robot}/cmd_vel``      VelocityCommand: target forward velocity and yaw rate.
  Older than ``cmd_stale_s`` (wall clock since it arrived) -> target zero. NaN is
  rejected by the schema and counted.
- ``ame/{robot}/sim/control``  SimCommand: ``reset`` (optional seed), ``start``,
  ``stop`` (ends the trial with a summary), ``load`` (``env`` = name or task-file path).

Writes
- ``ame/{robot}/camera/rgbd``  RgbdFrame at ``camera_rate_hz`` (QoS from common.keys),
  stamped in sim time, with ``K`` and ``T_world_camera``.
- ``ame/{robot}/odom``         Odometry at ``odom_rate_hz``, sim-time stamps.
- ``ame/{robot}/sim/events``   SimEvent: reset, env_loaded (geometry), trial_started,
  area_entered, area_left, area_done, collision, goal, fall, trial_summary, progress.

The config reply on ``ame/{robot}/config/sim`` also carries the environment geometry
(working areas, obstacles) and the trial progress.

Threads: physics (steps the core, publishes odometry and events, paces to wall time)
and render (owns the OpenGL context; draws a scene the physics thread captured, so
physics keeps its rate while a frame renders). A frame due while the previous one is
still rendering is captured as soon as the render thread is free (stamped then); one
that is still waiting when the next is due is skipped and counted (``frames_skipped``).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time

from common.runtime import Service
from common.schema import SimCommand, VelocityCommand
from services.sim.config import SimConfig

from .control import DriveLimits, DriveParams
from .core import CameraCapture, SimCore, SimCoreParams, SimEventRecord, SimParams
from .render import CameraSpec, SimCameraParams

MAX_LAG_S = 0.25  # behind wall time by more than this: resynchronise instead of bursting


def settings_from_config(cfg: SimConfig) -> SimCoreParams:
    """The core's settings: the config section is the core's SimParams, SimCameraParams
    and DriveParams, so each object takes its fields from it by name."""

    def pick(params: type) -> dict:
        return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(params)}

    return SimCoreParams(
        **pick(SimParams),
        camera=CameraSpec(**pick(SimCameraParams)),
        limits=DriveLimits(**pick(DriveParams)),
    )


class SimNode(Service):
    """MuJoCo SATYRR simulator: camera, odometry, trial events."""

    name = "sim"

    def setup(self) -> None:
        cfg = self.cfg
        self.core = SimCore(cfg.env, settings_from_config(cfg), seed=cfg.seed)
        self.pub_rgbd = self.publisher(self.keys.camera_rgbd)
        self.pub_odom = self.publisher(self.keys.odom)
        self.pub_events = self.publisher(self.keys.sim_events)
        self._cmd = (0.0, 0.0, -math.inf)  # linear, angular, monotonic arrival time
        self._cmd_lock = threading.Lock()
        self._control: queue.Queue[SimCommand] = queue.Queue(maxsize=64)
        # render hand-off: the physics thread captures only while the render thread is idle
        self._render_idle = threading.Event()
        self._render_go = threading.Event()
        self._capture: CameraCapture | None = None
        self._frame_pending = False
        self._renderer = None
        self._renderer_for = None
        self._model_lock = threading.Lock()  # core.load vs. making a renderer
        self._stats = {"frames": 0, "odom": 0, "steps": 0, "t0": time.monotonic()}
        self.subscribe(self.keys.cmd_vel, self.on_cmd_vel)
        self.subscribe(self.keys.sim_control, self.on_control)
        self.thread(self._render_loop, "sim:render")
        self.thread(self._physics_loop, "sim:physics")

    # ---------------------------------------------------------------- inputs
    def on_cmd_vel(self, msg: VelocityCommand, _sample) -> None:
        with self._cmd_lock:
            self._cmd = (msg.linear, msg.angular, time.monotonic())

    def on_control(self, msg: SimCommand, _sample) -> None:
        try:
            self._control.put_nowait(msg)
        except queue.Full:
            self.reject("control queue full", self.keys.sim_control)

    def _target(self) -> tuple[float, float]:
        with self._cmd_lock:
            v, w, t = self._cmd
        if time.monotonic() - t > self.cfg.cmd_stale_s:
            if t > -math.inf:
                self.count("cmd_stale_steps")
            return 0.0, 0.0
        return v, w

    # --------------------------------------------------------------- outputs
    def _publish_events(self, records) -> None:
        for r in records:
            self.pub_events.publish(stamp=r.stamp_s, kind=r.kind, data=r.data)
            if r.kind in ("collision", "fall", "goal", "trial_summary", "area_done"):
                self.log.info("event %s %s", r.kind, r.data)

    def _publish_odom(self) -> None:
        o = self.core.odometry()
        self.pub_odom.publish(
            stamp=o.stamp_s,
            position=o.position,
            orientation=o.orientation,
            linear_velocity=o.linear_velocity,
            angular_velocity=o.angular_velocity,
        )
        self._stats["odom"] += 1

    def _apply_control(self, cmd: SimCommand) -> None:
        core = self.core
        if cmd.command == "load":
            self._render_idle.wait(timeout=2.0)
            with self._model_lock:
                core.load(cmd.env or self.cfg.env)
            if cmd.seed is not None:
                core.reset(seed=cmd.seed)
            self._publish_events(core.reset())
            self._publish_env()
        elif cmd.command == "reset":
            self._publish_events(core.reset(seed=cmd.seed))
        elif cmd.command == "start":
            self._publish_events(core.start_trial())
        elif cmd.command == "stop":
            self._publish_events(core.stop_trial())
        self.log.info("control: %s env=%s seed=%s", cmd.command, cmd.env, cmd.seed)

    def _publish_env(self) -> None:
        self._publish_events(
            [SimEventRecord(self.core.sim_time_s, "env_loaded", self.core.describe())]
        )

    # --------------------------------------------------------------- threads
    def _physics_loop(self) -> None:
        try:
            self._physics()
        except Exception:
            self.log.exception("physics loop failed; stopping the service")
            self.stop_event.set()

    def _physics(self) -> None:
        core, cfg = self.core, self.cfg
        self._publish_events(core.reset())
        self._publish_env()
        chunk_s = core.odom_every * core.settings.timestep_s
        camera_period_s = 1.0 / cfg.camera_rate_hz
        progress_period_s = 1.0 / cfg.progress_rate_hz if cfg.progress_rate_hz > 0 else math.inf
        next_cam = next_progress = core.sim_time_s
        wall0, sim0 = time.monotonic(), core.sim_time_s
        while not self.stop_event.is_set():
            while not self._control.empty():
                cmd = self._control.get_nowait()
                try:
                    self._apply_control(cmd)
                except ValueError as exc:  # e.g. an unknown environment
                    self.reject(str(exc), self.keys.sim_control)
                wall0, sim0 = time.monotonic(), core.sim_time_s
                next_cam = next_progress = core.sim_time_s
                self._frame_pending = False
            v, w = self._target()
            self._publish_events(core.step(v, w, chunk_s))
            self._stats["steps"] += core.odom_every
            self._publish_odom()
            t = core.sim_time_s
            if t + 1e-9 >= next_cam:
                next_cam += camera_period_s * max(
                    1, math.floor((t - next_cam) / camera_period_s + 1.0)
                )
                if self._frame_pending:
                    self.count("frames_skipped")  # the previous one never got rendered
                self._frame_pending = True
            if self._frame_pending:
                self._request_frame()
            if t + 1e-9 >= next_progress:
                next_progress = t + progress_period_s
                self._publish_events([SimEventRecord(t, "progress", core.progress())])
            if cfg.realtime:
                wall0, sim0 = self._pace(wall0, sim0, t)

    def _pace(self, wall0: float, sim0: float, t: float) -> tuple[float, float]:
        due = wall0 + (t - sim0) / self.cfg.realtime_factor
        delay = due - time.monotonic()
        if delay > 0:
            self.stop_event.wait(delay)
        elif delay < -MAX_LAG_S:
            self.count("realtime_resyncs")
            return time.monotonic(), t
        return wall0, sim0

    def _request_frame(self) -> None:
        """Capture the due frame now if the render thread is free, else try next loop."""
        if (
            self._renderer is None
            or self._renderer_for is not self.core.model
            or not self._render_idle.is_set()
        ):
            return
        self._frame_pending = False
        self._render_idle.clear()
        self._capture = self.core.capture(self._renderer)
        self._render_go.set()

    def _render_loop(self) -> None:
        self._render_idle.set()
        try:
            while not self.stop_event.is_set():
                if self._renderer_for is not self.core.model and self._render_idle.is_set():
                    self._make_renderer()
                if not self._render_go.wait(0.05):
                    continue
                self._render_go.clear()
                try:
                    self._draw_and_publish()
                finally:
                    self._render_idle.set()
        finally:
            if self._renderer is not None:
                self._renderer.close()

    def _make_renderer(self) -> None:
        with self._model_lock:
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
            model = self.core.model
            self._renderer = self.core.new_renderer()
            self._renderer_for = model

    def _draw_and_publish(self) -> None:
        cap = self._capture
        f = self.core.draw(cap, self._renderer)
        self.pub_rgbd.publish(
            stamp=f.stamp_s,
            width=f.width,
            height=f.height,
            K=f.K,
            rgb=f.rgb,
            depth=f.depth,
            T_world_camera=f.T_world_camera,
        )
        self._stats["frames"] += 1

    # ---------------------------------------------------------------- status
    def extra_status(self) -> dict:
        core = getattr(self, "core", None)
        if core is None:
            return {}
        st = self._stats
        wall = max(time.monotonic() - st["t0"], 1e-6)
        return {
            "sim": {
                "env": core.describe(),
                "progress": core.progress(),
                "sim_time_s": core.sim_time_s,
                "rates_hz": {
                    "camera": st["frames"] / wall,
                    "odom": st["odom"] / wall,
                    "physics": st["steps"] / wall,
                },
            }
        }
