"""The operator console's section (``console``); its ``device`` field is a
whole device section (the browser handle's mapping and cmd_vel safety).

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar

from common.config import Section, register
from common.params import POSITIVE, UNIT, Int, param
from services.device.config import DeviceConfig

_TOKEN_RE = re.compile(r"^[A-Za-z0-9._~+/=-]{12,256}$")  # safe in a cookie and a header


def _browser_device() -> DeviceConfig:
    # The mapping and safety fields are the Falcon's defaults; only the I/O rate is lower:
    # a browser handle has no force to render, 200 Hz is plenty for 100 Hz cmd_vel.
    return DeviceConfig(backend="keyboard", rate_hz=200.0)


@register
@dataclass
class ConsoleConfig(Section):
    """The operator console (``ame console``): the page, its driving and its views."""

    SECTION: ClassVar[str] = "console"
    host: str = "127.0.0.1"  # HTTP bind address; loopback unless you mean it
    port: int = param(8080, Int(0, 65535))  # 0 = any free port (tests)
    allowed_hosts: list[str] = field(default_factory=list)  # extra Host header names ("*": any)
    token: str = ""  # off loopback every request needs it; "" = a new one
    # each start, printed in the log (loopback: none)
    drive: bool = False  # the page drives the robot (browser backend)
    input_stale_s: float = param(0.25, POSITIVE)  # browser input older than this -> cmd_vel 0
    keyboard_deflection: float = param(0.6, UNIT)  # a held key moves the handle this far (0..1)
    device: DeviceConfig = field(default_factory=_browser_device)  # mapping + cmd_vel safety
    camera_stale_s: float = param(1.0, POSITIVE)  # per-stream "down" thresholds (since last)
    saliency_stale_s: float = param(2.0, POSITIVE)
    odom_stale_s: float = param(0.5, POSITIVE)
    occupancy_stale_s: float = param(3.0, POSITIVE)
    attentiveness_stale_s: float = param(1.5, POSITIVE)
    force_stale_s: float = param(0.5, POSITIVE)
    device_stale_s: float = param(0.5, POSITIVE)
    cmd_vel_stale_s: float = param(0.5, POSITIVE)
    map_view_m: float = param(10.0, POSITIVE)  # side of the top-down view around the robot
    map_px: int = param(480, Int(64, 2048))  # top-down image side
    jpeg_quality: int = param(80, Int(10, 100))
    overlay_alpha: float = param(0.5, UNIT)  # saliency overlay opacity
    sim_query_period_s: float = param(2.0, POSITIVE)  # ask config/sim for the geometry until known

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
        if self.token and not _TOKEN_RE.match(self.token):
            raise ValueError(
                f"{s}.token: 12-256 characters from A-Z a-z 0-9 . _ ~ + / = - "
                f"(got {len(self.token)} characters)"
            )
