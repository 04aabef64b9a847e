"""RealSense frames -> AME RgbdFrame content (numpy only; no librealsense, no Zenoh).

Depth arrives as uint16 in the device's depth units (``depth_scale`` metres per unit, 1 mm on
the D400 family by default) and is already aligned to the colour image by librealsense; the
intrinsics are the colour stream's. Device timestamps are mapped to the host clock here.
"""

from __future__ import annotations

import math

import numpy as np


class NoDevice(RuntimeError):
    """No RealSense device (or the recording cannot be opened)."""


class EndOfRecording(RuntimeError):
    """A playback reached its end."""


# librealsense timestamp domains (rs2_timestamp_domain) by name
HARDWARE_CLOCK = "hardware_clock"
SYSTEM_TIME = "system_time"
GLOBAL_TIME = "global_time"


def depth_to_metres(
    raw: np.ndarray, depth_scale_m: float, min_m: float = 0.0, max_m: float = math.inf
) -> np.ndarray:
    """uint16 depth units -> float32 metres; 0 (no return) and depth outside the range -> 0."""
    if raw.ndim != 2:
        raise ValueError(f"depth must be H x W, got shape {raw.shape}")
    if not (math.isfinite(depth_scale_m) and depth_scale_m > 0):
        raise ValueError(f"depth scale must be positive, got {depth_scale_m}")
    d = raw.astype(np.float32) * np.float32(depth_scale_m)
    d[(d < min_m) | (d > max_m)] = 0.0
    return d


def intrinsics_K(fx: float, fy: float, ppx: float, ppy: float) -> tuple:
    """librealsense intrinsics -> AME ``K = (fx, fy, cx, cy)``."""
    K = (float(fx), float(fy), float(ppx), float(ppy))
    if not all(math.isfinite(v) for v in K) or K[0] <= 0 or K[1] <= 0:
        raise ValueError(f"bad intrinsics {K}")
    return K


class DeviceClock:
    """Maps frame timestamps (ms) to host seconds.

    ``system_time`` and ``global_time`` stamps are already on the host clock (librealsense
    maps global time itself). ``hardware_clock`` stamps are the device's own: the offset
    host - device is the smallest seen so far (the frame with the least transport delay), and
    starts again when it jumps by more than ``reset_s`` (device reset, replay loop).
    """

    def __init__(self, reset_s: float = 1.0):
        self.reset_s = reset_s
        self._offset: float | None = None
        self.resets = 0

    def host_time(self, timestamp_ms: float, domain: str, host_now_s: float) -> float:
        t = timestamp_ms / 1000.0
        if domain in (SYSTEM_TIME, GLOBAL_TIME):
            return t
        off = host_now_s - t
        if self._offset is None or abs(off - self._offset) > self.reset_s:
            if self._offset is not None:
                self.resets += 1
            self._offset = off
        else:
            self._offset = min(self._offset, off)
        return t + self._offset


class RateLimiter:
    """Passes a frame when ``period_s`` of frame time (less 5 % for jitter) has gone by since
    the last one passed: a 30 Hz stream -> every third frame, 10 Hz; never a burst. A stamp
    before the last passed one (a clock reset) passes and starts again."""

    def __init__(self, rate_hz: float):
        self.period_s = 1.0 / rate_hz
        self._last: float | None = None
        self.skipped = 0

    def ready(self, stamp_s: float) -> bool:
        last = self._last
        if last is not None and last <= stamp_s < last + 0.95 * self.period_s:
            self.skipped += 1
            return False
        self._last = stamp_s
        return True
