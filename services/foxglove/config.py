"""The Foxglove bridge's section (``foxglove``).

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from common.config import Section, register
from common.params import POSITIVE, UNIT, Int, OneOf, param


@register
@dataclass
class FoxgloveConfig(Section):
    """``ame foxglove``: the AME keys served live to Foxglove (see docs/foxglove.md)."""

    SECTION: ClassVar[str] = "foxglove"
    host: str = "127.0.0.1"  # WebSocket bind address; loopback unless you mean it
    port: int = param(8765, Int(0, 65535))  # Foxglove's default; 0 = any free port (tests)
    camera_format: str = param("jpeg", OneOf(("jpeg", "raw")))  # CompressedImage | RawImage rgb8
    jpeg_quality: int = param(80, Int(10, 100))
    overlay_alpha: float = param(0.5, UNIT)  # saliency blended over the camera frame
    arrow_m_per_n: float = param(0.1, POSITIVE)  # force arrow length in the 3-D view per newton
    camera_max_hz: float = param(10.0, POSITIVE)  # rate bounds per Foxglove channel (newest wins)
    saliency_max_hz: float = param(10.0, POSITIVE)
    map_max_hz: float = param(2.0, POSITIVE)
    force_max_hz: float = param(50.0, POSITIVE)
    tf_max_hz: float = param(50.0, POSITIVE)
    health_period_s: float = param(0.5, POSITIVE)  # /ame/health and "quiet" status messages
    camera_stale_s: float = param(1.0, POSITIVE)  # a stream with no message this long is quiet
    saliency_stale_s: float = param(2.0, POSITIVE)
    odom_stale_s: float = param(0.5, POSITIVE)
    occupancy_stale_s: float = param(3.0, POSITIVE)
    attentiveness_stale_s: float = param(1.5, POSITIVE)
    force_stale_s: float = param(0.5, POSITIVE)
    message_backlog: int = param(64, Int(1, 100_000))  # per-client queue; oldest dropped first

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
