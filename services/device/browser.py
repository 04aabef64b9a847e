"""The ``browser`` device backend: a virtual handle moved by a web page (no middleware here).

The operator console (``services/console``) serves a page whose keyboard (arrows / WASD) and
Gamepad API input arrive as two axes in [-1, 1]: ``x`` forward, ``y`` left (the device frame of
services/device/mapping.py). The backend turns them into a handle position
``axis * workspace_half_m`` so the rest is exactly the Falcon path: DeviceNode maps the position
through DeviceMapping (deadband, linear, limits) and applies the same cmd_vel safety.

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

import numpy as np

from services.device.backends import DeviceBackend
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
        self._would = (0.0, 0.0, 0.0)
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
