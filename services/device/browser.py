"""The ``browser`` device backend: a virtual handle moved by a web page (no middleware here).

The operator console (``services/console``) serves a page whose keyboard (arrows / WASD) and
Gamepad API input arrive as two axes in [-1, 1]: ``x`` forward, ``y`` left (the device frame of
services/device/mapping.py). The backend turns them into a handle position
``axis * workspace_half_m`` so the rest is exactly the Falcon path: :class:`BrowserDrive` runs
the device's own step on it (services/device/core.py ``DeviceStep``: DeviceMapping's deadband,
linear, limits, and the same cmd_vel safety gate), as the device node does for a Falcon.

Safety: input older than ``input_stale_s`` puts the handle back at the centre and makes
``update`` report the device as not answering, so the device node zeroes cmd_vel
(``device_stale``) when the page closes, loses focus or stops sending.

There is no actuator: like the keyboard backend it renders no force; the force it would render
is kept for display (``would_render``); a gamepad's rumble is driven by the page.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

from services.device.backends import DeviceBackend
from services.device.core import DeviceCommand, DeviceParams, DeviceStep, is_finite3
from services.device.falcon_sim import clamp_magnitude

INPUT_SOURCES = ("keyboard", "gamepad", "none")


class BrowserInputError(ValueError):
    """Browser input that is not two finite axes from a known source."""


def parse_axes(x, y, source: str = "keyboard") -> tuple[float, float, str]:
    """Validated ``(x, y, source)``: finite numbers clamped to [-1, 1]."""
    if source not in INPUT_SOURCES:
        raise BrowserInputError(f"source: must be one of {list(INPUT_SOURCES)} (got {source!r})")
    out = []
    for name, v in (("x", x), ("y", y)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise BrowserInputError(f"{name}: must be a finite number (got {_short(v)})")
        try:
            f = float(v)  # an int too large for a float raises OverflowError
        except OverflowError:
            f = math.inf
        if not math.isfinite(f):
            raise BrowserInputError(f"{name}: must be a finite number (got {_short(v)})")
        out.append(min(1.0, max(-1.0, f)))
    return out[0], out[1], source


def _short(v) -> str:
    """``repr(v)`` cut to 60 characters; a huge int by its size (its repr may not exist)."""
    if isinstance(v, int) and v.bit_length() > 128:
        return f"an int of {v.bit_length()} bits"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


class BrowserBackend(DeviceBackend):
    """Virtual handle whose position is the latest browser input."""

    name = "browser"

    def __init__(
        self,
        workspace_half_m: float = 0.05,
        input_stale_s: float = 0.25,
        max_force_n: float = 9.0,
        clock=time.monotonic,
    ):
        if not (math.isfinite(workspace_half_m) and workspace_half_m > 0):
            raise ValueError(f"workspace_half_m: must be positive (got {workspace_half_m!r})")
        if not (math.isfinite(input_stale_s) and input_stale_s > 0):
            raise ValueError(f"input_stale_s: must be positive (got {input_stale_s!r})")
        self.lim = workspace_half_m
        self.input_stale_s = input_stale_s
        self.max_force_n = max_force_n
        self._clock = clock
        self._lock = threading.Lock()
        self._axes = (0.0, 0.0)
        self._source = "none"
        self._rx: float | None = None
        self._fresh = False
        self._would: tuple = (0.0, 0.0, 0.0)
        self.inputs = 0

    # -- input side (HTTP handler threads)
    def set_input(self, x, y, source: str = "keyboard", now_s: float | None = None) -> None:
        """Latest axes from the page; raises BrowserInputError on bad values."""
        x, y, source = parse_axes(x, y, source)
        with self._lock:
            self._axes, self._source = (x, y), source
            self._rx = self._clock() if now_s is None else now_s
            self.inputs += 1

    def release(self, now_s: float | None = None) -> None:
        """The page let go (blur, close): centre at once.

        Counts as a fresh input of zero, so the next I/O cycle already commands zero instead of
        waiting for the device-stale timeout; it goes stale after ``input_stale_s`` as usual.
        """
        with self._lock:
            self._axes, self._source = (0.0, 0.0), "none"
            self._rx = self._clock() if now_s is None else now_s

    def input_age_s(self, now_s: float | None = None) -> float | None:
        with self._lock:
            rx = self._rx
        return None if rx is None else (self._clock() if now_s is None else now_s) - rx

    @property
    def source(self) -> str:
        return self._source

    # -- device side (the device node's I/O loop)
    def update(self, now_s: float) -> bool:
        age = self.input_age_s(now_s)
        fresh = age is not None and age <= self.input_stale_s
        if not fresh:
            with self._lock:
                self._axes = (0.0, 0.0)
        self._fresh = fresh
        return fresh

    def position(self) -> tuple:
        with self._lock:
            x, y = self._axes
        return (x * self.lim, y * self.lim, 0.0)

    def write_force(self, force_xyz) -> None:
        f = clamp_magnitude(np.array(force_xyz, dtype=np.float64), self.max_force_n)
        self._would = tuple(float(v) for v in f)

    def would_render(self) -> tuple:
        return self._would

    def close(self) -> None:
        with self._lock:
            self._axes, self._source, self._rx = (0.0, 0.0), "none", None


CHANGES_KEPT = 32  # safety changes kept for the config reply, with their wall time


class BrowserDrive:
    """The device's :class:`DeviceStep` on a :class:`BrowserBackend`, without transport.

    What the console runs when it drives (services/console/drive.py puts it on Zenoh):
    ``io_tick`` on the I/O loop (the handle position through the step's velocity estimate,
    fresh-force gate and mapping; the force it would render goes to the backend for display),
    ``haptic_force`` from the force subscriber and ``command`` on the command timer (the
    step's safety gate and velocity command). ``safety`` is why cmd_vel is zero ("ok" when it
    is not), ``changes`` the recent changes of it as ``(wall s, safety)``.
    """

    def __init__(self, params: DeviceParams, backend: BrowserBackend, wall_clock=time.time):
        self.step = DeviceStep(params)
        self.backend = backend
        self._wall = wall_clock
        self.safety = "starting"
        self.changes: deque = deque(maxlen=CHANGES_KEPT)

    def haptic_force(self, force_robot_xy, status: str, now_s: float) -> None:
        self.step.haptic_force(force_robot_xy, status, now_s)

    def io_tick(self, now_s: float, dt_s: float) -> bool:
        """One I/O cycle; False when the page's input is stale (the step then sees no
        handle, and the gate says ``device_stale`` once ``device_stale_s`` passed)."""
        if not self.backend.update(now_s):
            return False
        pos = self.backend.position()
        if not is_finite3(pos):
            return False
        self.backend.write_force(self.step.device_sample(pos, dt_s, now_s))
        return True

    def command(self, now_s: float) -> DeviceCommand:
        """The step's gate and velocity command; notes a change of ``safety``."""
        cmd = self.step.command(now_s)
        safety = cmd.reason or "ok"
        if safety != self.safety:
            self.safety = safety
            self.changes.append((round(self._wall(), 4), safety))
        return cmd
