"""Device service: haptic device I/O at 1 kHz, cmd_vel at ~100 Hz.

Reads
  ame/{robot}/haptics/force   HapticForce      repulsion (robot frame) and the haptics status
Writes
  ame/{robot}/cmd_vel         VelocityCommand  at cmd_rate_hz (zero when unsafe, see below)
  ame/{robot}/device/state    DeviceState      at cmd_rate_hz
  ame/{robot}/alive/device    liveliness token
  ame/{robot}/config/device   (get) effective config, counters, safety state

The I/O loop (rate_hz) reads the device, renders spring-damper + z damping + the latest fresh
repulsion (services/device/mapping.py) clamped to the device maximum. cmd_vel is zero when the
device stopped updating (device_stale_s), when the force stream is stale (force_stale_s, if
require_force) or reports an unsafe status (e.g. stale odometry), and at shutdown.
"""

from __future__ import annotations

import sys
import time
from collections import deque

from common.realtime import run_fixed_rate, set_realtime
from common.runtime import Service
from common.schema import HapticForce
from services.device.backends import (
    DeviceBackend,
    KeyboardBackend,
    NiFalconBackend,
    SimFalconBackend,
    make_operator,
)
from services.device.config import DeviceConfig
from services.device.core import DeviceStep
from services.device.falcon_sim import FalconParams, HandParams


def make_backend(cfg: DeviceConfig) -> DeviceBackend:
    if cfg.backend == "sim-falcon":
        falcon = FalconParams(workspace_m=cfg.workspace_m, max_force_n=cfg.max_force_n)
        hand = HandParams(
            stiffness_npm=cfg.hand_stiffness_npm,
            damping_nspm=cfg.hand_damping_nspm,
            mass_kg=cfg.hand_mass_kg,
        )
        operator = make_operator(cfg.sim_script, cfg.sim_replay_path, cfg.sim_loop)
        return SimFalconBackend(operator, falcon, hand)
    if cfg.backend == "nifalcon":
        return NiFalconBackend(
            cfg.nifalcon_index,
            cfg.nifalcon_firmware,
            cfg.nifalcon_library,
            cfg.nifalcon_z_center_m,
            cfg.nifalcon_axis_signs,
        )
    return KeyboardBackend(workspace_half_m=cfg.workspace_m, read_stdin=True)


CHANGES_KEPT = 32  # safety changes kept for the config reply, with their wall time


class DeviceNode(Service):
    name = "device"

    def __init__(self, cfg: DeviceConfig, runtime=None, backend: DeviceBackend | None = None):
        super().__init__(cfg, runtime)
        self._backend_override = backend
        self.step = DeviceStep(cfg)  # the config section is the core's DeviceParams
        self._reason = "starting"
        self.safety_changes: deque = deque(maxlen=CHANGES_KEPT)  # (wall s, reason or "ok")

    def setup(self) -> None:
        cfg = self.cfg
        self.backend = self._backend_override or make_backend(cfg)
        self.backend.open()  # DeviceUnavailable propagates: start() fails with its message
        self.mapping = self.step.mapping
        self.pub_cmd = self.publisher(self.keys.cmd_vel)
        self.pub_state = self.publisher(self.keys.device_state)
        self.subscribe(self.keys.haptics_force, self.on_force)
        self.thread(self._io_loop, "device:io")
        self.every(1.0 / cfg.cmd_rate_hz, self.cmd_tick, "device:cmd")
        if isinstance(self.backend, KeyboardBackend) and sys.stderr.isatty():
            self.every(1.0 / cfg.keyboard_readout_hz, self._readout, "device:readout")

    def on_force(self, msg: HapticForce, _sample) -> None:
        self.step.haptic_force(msg.force, msg.status, time.monotonic())

    # -- 1 kHz device I/O
    def _io_loop(self) -> None:
        set_realtime(self.cfg.realtime_priority, self.log, "device I/O")
        last = time.monotonic()

        def tick(now: float) -> None:
            nonlocal last
            dt, last = now - last, now
            self._io_tick(now, dt)

        def failed(exc: Exception) -> None:
            self.count("io_errors")
            self.rlog.warning("io", f"device I/O failed: {exc.__class__.__name__}: {exc}")

        run_fixed_rate(1.0 / self.cfg.rate_hz, tick, self.stop_event, on_error=failed)

    def _io_tick(self, now: float, dt: float) -> None:
        missed = self.step.io_cycle(self.backend, dt, now)  # the lockstep study's cycle too
        if missed is not None:
            self.count(missed)  # device_misses, device_bad_position

    # -- ~100 Hz command
    def safety_reason(self, now: float) -> str | None:
        """None when it is safe to command motion, else why not (services/device/core.py)."""
        return self.step.safety_reason(now)

    def cmd_tick(self) -> None:
        cmd = self.step.command(time.monotonic())
        reason = cmd.reason
        if reason != self._reason:
            (self.log.info if reason is None else self.log.warning)(
                "cmd_vel %s", "enabled" if reason is None else f"zeroed: {reason}"
            )
            self._reason = reason
            self.safety_changes.append((round(time.time(), 4), reason or "ok"))
        vel = self.pub_cmd.publish(linear=cmd.linear_mps, angular=cmd.angular_radps)
        self.pub_state.publish(
            stamp=vel.stamp,
            seq=vel.seq,
            backend=self.backend.name,
            position=cmd.position,
            buttons=int(self.backend.buttons()),
            force=self.backend.rendered_force(),
            ok=cmd.device_ok,
        )

    def _readout(self) -> None:
        sys.stderr.write("\r" + self.backend.readout() + f" | {self._reason or 'ok'}   ")
        sys.stderr.flush()

    def extra_status(self) -> dict:
        return {
            "backend": self.backend.name,
            "safety": self._reason or "ok",
            "position": self.step.position,
            "safety_changes": [list(c) for c in self.safety_changes],
        }

    def teardown(self) -> None:
        """Zero cmd_vel (a few times, in case one is lost), zero force, release the device."""
        backend = getattr(self, "backend", None)
        if backend is None or not hasattr(self, "pub_cmd"):
            return
        for _ in range(3):
            self.pub_cmd.publish(linear=0.0, angular=0.0)
        try:
            backend.write_force((0.0, 0.0, 0.0))
            backend.update(time.monotonic())
        finally:
            backend.close()
