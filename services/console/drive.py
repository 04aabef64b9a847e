"""The console's browser device on Zenoh: the device's step with the browser backend.

Reads
  ame/{robot}/haptics/force   HapticForce      repulsion and the haptics status (the safety gate)
Writes
  ame/{robot}/cmd_vel         VelocityCommand  at device.cmd_rate_hz (zero when unsafe)
  ame/{robot}/device/state    DeviceState      at device.cmd_rate_hz, backend "browser"
  ame/{robot}/alive/device-browser, config/device-browser (get)

It runs under its own service name, ``device-browser``, so that a device service on the same
robot shows as a second publisher of cmd_vel (the page warns). The behaviour is the device
service's: :class:`services.device.browser.BrowserDrive` runs the device's ``DeviceStep``
(services/device/core.py) on the page's input; this module only carries it (the I/O loop at
``rate_hz``, the command timer at ``cmd_rate_hz``, zero cmd_vel at shutdown).
"""

from __future__ import annotations

import time

from common.realtime import run_fixed_rate, set_realtime
from common.runtime import RuntimeConfig, Service
from common.schema import HapticForce
from services.device.browser import BrowserBackend, BrowserDrive
from services.device.config import DeviceConfig


class BrowserDevice(Service):
    """The page as the robot's haptic device (``console.drive``)."""

    name = "device-browser"
    cfg: DeviceConfig

    def __init__(
        self, cfg: DeviceConfig, backend: BrowserBackend, runtime: RuntimeConfig | None = None
    ):
        super().__init__(cfg, runtime)
        self.backend = backend
        self.drive = BrowserDrive(cfg, backend)

    @property
    def safety(self) -> str:
        """Why cmd_vel is zero ("device_stale", "force_stale", ...), or "ok"."""
        return self.drive.safety

    def setup(self) -> None:
        self.backend.open()
        self.pub_cmd = self.publisher(self.keys.cmd_vel)
        self.pub_state = self.publisher(self.keys.device_state)
        self.subscribe(self.keys.haptics_force, self.on_force)
        self.thread(self._io_loop, "device-browser:io")
        self.every(1.0 / self.cfg.cmd_rate_hz, self.cmd_tick, "device-browser:cmd")

    def on_force(self, msg: HapticForce, _sample) -> None:
        self.drive.haptic_force(msg.force, msg.status, time.monotonic())

    def _io_loop(self) -> None:
        set_realtime(self.cfg.realtime_priority, self.log, "browser device I/O")
        last = time.monotonic()

        def tick(now: float) -> None:
            nonlocal last
            dt, last = now - last, now
            if not self.drive.io_tick(now, dt):
                self.count("device_misses")  # no fresh input from the page

        def failed(exc: Exception) -> None:
            self.count("io_errors")
            self.rlog.warning("io", f"browser device I/O failed: {exc.__class__.__name__}: {exc}")

        run_fixed_rate(1.0 / self.cfg.rate_hz, tick, self.stop_event, on_error=failed)

    def cmd_tick(self) -> None:
        before = self.drive.safety
        cmd = self.drive.command(time.monotonic())
        if self.drive.safety != before:
            (self.log.info if cmd.reason is None else self.log.warning)(
                "cmd_vel %s", "enabled" if cmd.reason is None else f"zeroed: {cmd.reason}"
            )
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

    def extra_status(self) -> dict:
        return {
            "backend": self.backend.name,
            "safety": self.drive.safety,
            "position": self.drive.step.position,
            "safety_changes": [list(c) for c in self.drive.changes],
        }

    def teardown(self) -> None:
        """Zero cmd_vel (a few times, in case one is lost) and let go of the handle."""
        if not hasattr(self, "pub_cmd"):
            return
        for _ in range(3):
            self.pub_cmd.publish(linear=0.0, angular=0.0)
        self.backend.close()
