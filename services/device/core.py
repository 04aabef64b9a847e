"""The device service's behaviour without transport: the mapping and the safety gate.

Pure; no middleware, no clocks (every time is passed in). :class:`DeviceStep` is
what the device node runs on its 1 kHz I/O loop and its ~100 Hz command timer,
and what the lockstep study runs at sim time:

* ``io_cycle``: one cycle of the device's I/O loop on a backend (services/device/backends.py
  or anything with the three methods of :class:`Backend`): update, read the handle, refuse
  a non-finite position, render ``device_sample``'s force. The device node runs it at
  1 kHz on the configured backend; the lockstep study (services/study/chain.py) at sim
  time on the simulated Falcon;
* ``device_sample``: a new handle position -> its velocity estimate and the force to
  render (spring-damper, z damping, the latest *fresh* repulsion, clamped); the last
  sample's parts are kept in ``sample``; ``handle`` records a position only;
* ``haptic_force``: the latest HapticForce (robot-frame repulsion and status);
* ``command``: the safety gate and the velocity command. cmd_vel is zero when the
  device stopped updating (``device_stale_s``), when the force stream is stale
  (``force_stale_s``, if ``require_force``) or reports an unsafe status.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from common.params import POSITIVE, Params, param
from services.device.mapping import DeviceMapping, MappingParams, VelocityEstimator


def _unsafe_statuses() -> list[str]:
    return ["no_odom", "stale_odom"]


@dataclass(frozen=True)
class SafetyParams(Params):
    """When the device may command motion."""

    SECTION: ClassVar[str] = "device"
    force_stale_s: float = param(0.1, POSITIVE)  # no HapticForce this long: no repulsion
    device_stale_s: float = param(0.05, POSITIVE)  # the device has not answered for this long
    require_force: bool = True  # cmd_vel stays 0 without a fresh force
    unsafe_force_status: list[str] = param(factory=_unsafe_statuses)

    def validate(self) -> None:
        self.require(
            isinstance(self.unsafe_force_status, list)
            and all(isinstance(v, str) for v in self.unsafe_force_status),
            "unsafe_force_status",
            "must be a list of status strings",
        )


@dataclass(frozen=True)
class DeviceParams(SafetyParams, MappingParams):
    """Everything the device step needs; ``services.device.config.DeviceConfig`` is this plus the
    backends' own fields."""


@dataclass(frozen=True)
class DeviceCommand:
    """One command tick: why motion is not allowed (None: it is), the velocity command
    (zero when not allowed) and the handle position it came from."""

    reason: str | None
    linear_mps: float
    angular_radps: float
    position: tuple

    @property
    def device_ok(self) -> bool:
        return not (self.reason or "").startswith("device")


@dataclass(frozen=True)
class DeviceSample:
    """One rendered sample: the handle velocity estimated from the positions, the repulsion
    it rendered (None: none was fresh), the force before the clamp and the force rendered."""

    velocity: tuple
    repulsion: tuple | None
    wanted_n: float  # |spring-damper + z damping + repulsion| before the clamp
    force: tuple


class Backend(Protocol):
    """What the I/O cycle needs of a device backend (services/device/backends.py)."""

    def update(self, now_s: float) -> bool: ...
    def position(self) -> tuple: ...
    def write_force(self, force_xyz) -> None: ...


IO_MISS = "device_misses"  # the device did not answer this cycle
IO_BAD_POSITION = "device_bad_position"  # it answered with a non-finite position


def is_finite3(values) -> bool:
    return len(values) == 3 and all(math.isfinite(float(v)) for v in values)


class DeviceStep:
    """The device's mapping and safety gate over the latest inputs.

    Thread model: ``device_sample`` runs on the I/O loop, ``haptic_force`` on a
    subscriber thread and ``command`` on the command timer; the handle state is
    guarded by a lock and the force is one tuple replaced whole.
    """

    def __init__(self, params: DeviceParams | None = None):
        self.p = params or DeviceParams()
        self.mapping = DeviceMapping(self.p)
        self.vel = VelocityEstimator()
        self._lock = threading.Lock()
        self._force: tuple | None = None  # (force_robot_xy, status, receive time)
        self.position: tuple = (0.0, 0.0, 0.0)
        self._dev_rx: float | None = None
        self.sample: DeviceSample | None = None  # the last device_sample's parts

    def io_cycle(self, backend: Backend, dt_s: float, now_s: float) -> str | None:
        """One cycle of the device I/O loop: the backend sends the force written last cycle
        and reads the handle; a fresh, finite position gets the force to render now.
        Returns None, or why no force was written (``IO_MISS``, ``IO_BAD_POSITION``: a
        glitching device must not command motion, so its position is not recorded)."""
        if not backend.update(now_s):
            return IO_MISS
        pos = backend.position()
        if not is_finite3(pos):
            return IO_BAD_POSITION
        backend.write_force(self.device_sample(pos, dt_s, now_s))
        return None

    def haptic_force(self, force_robot_xy, status: str, now_s: float) -> None:
        self._force = (force_robot_xy, status, now_s)

    def fresh_force(self, now_s: float):
        """The latest repulsion if it is younger than ``force_stale_s``, else None."""
        f = self._force
        if f is None or now_s - f[2] > self.p.force_stale_s:
            return None
        return f[0]

    def device_sample(self, position, dt_s: float, now_s: float) -> np.ndarray:
        """A new (finite) handle position: the device force to render now (N), with the
        handle velocity estimated from the positions."""
        vel = self.vel.update(position, dt_s)
        self.handle(position, now_s)
        rep = self.fresh_force(now_s)
        wanted = self.mapping.wanted_force(position, vel, rep or (0.0, 0.0))
        force = self.mapping.clamp(wanted)
        self.sample = DeviceSample(
            tuple(float(v) for v in vel),
            None if rep is None else (float(rep[0]), float(rep[1])),
            float(math.sqrt(wanted @ wanted)),
            tuple(float(v) for v in force),
        )
        return force

    def handle(self, position, now_s: float) -> None:
        """The handle answered at ``now_s`` with ``position`` (a backend that renders no
        force of its own may report only this)."""
        with self._lock:
            self.position, self._dev_rx = position, now_s

    def safety_reason(self, now_s: float) -> str | None:
        """None when it is safe to command motion, else why not."""
        with self._lock:
            dev_rx = self._dev_rx
        if dev_rx is None or now_s - dev_rx > self.p.device_stale_s:
            return "device_stale"
        if self.p.require_force:
            f = self._force
            if f is None or now_s - f[2] > self.p.force_stale_s:
                return "force_stale"
            if f[1] in self.p.unsafe_force_status:
                return f"haptics_{f[1]}"
        return None

    def command(self, now_s: float) -> DeviceCommand:
        """The safety gate, then the velocity command from the handle position."""
        reason = self.safety_reason(now_s)
        with self._lock:
            pos = self.position
        lin, ang = self.mapping.velocity_command(pos) if reason is None else (0.0, 0.0)
        return DeviceCommand(reason, lin, ang, pos)
