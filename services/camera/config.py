"""The RealSense camera service's section (``camera``).

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from common.config import Section, register
from common.params import NON_NEGATIVE, POSITIVE, Int, Num, OneOf, param


@register
@dataclass
class CameraConfig(Section):
    """RealSense RGB-D camera service (services/camera)."""

    SECTION: ClassVar[str] = "camera"
    backend: str = param("realsense", OneOf(("realsense",)))  # pyrealsense2, `ame[realsense]`
    serial: str = ""  # a device's serial number; "" = the first one
    width_px: int = param(640, Int(16, 4096))
    height_px: int = param(480, Int(16, 4096))
    stream_rate_hz: int = param(30, Int(1, 300))  # the sensor's frame rate
    publish_rate_hz: float = param(10.0, Num(0.1, 300.0))  # camera/rgbd rate (the AME rate)
    depth_min_m: float = param(0.0, NON_NEGATIVE)  # depth outside [min, max] becomes 0 (no return)
    depth_max_m: float = param(9.0, Num())  # L515/D4xx useful range
    frame_timeout_s: float = param(1.0, POSITIVE)  # no frameset for this long -> lost, retry
    retry_period_s: float = param(2.0, POSITIVE)  # between attempts to reopen a lost device
    playback_path: str = ""  # replay a .bag instead of a device (--playback)
    playback_realtime: bool = True  # replay at the recorded pace
    record_path: str = ""  # also record the device to this .bag (--record)

    def validate(self):
        s = self.SECTION
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m!r})")
        if self.playback_path and self.record_path:
            raise ValueError(
                f"{s}.record_path: cannot record while playing back "
                f"(got playback_path {self.playback_path!r})"
            )
