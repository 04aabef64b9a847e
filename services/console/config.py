"""ConsoleConfig: the ``console`` section (see deploy/config/console.json5).

Kept next to the console rather than in common/config.py because nothing else reads it; it
uses the same Section machinery (validated at load, field names in every error).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from common.config import DeviceConfig, Section, check_positive, check_range


def _browser_device() -> DeviceConfig:
    # The mapping and safety fields are the Falcon's defaults; only the I/O rate is lower:
    # a browser handle has no force to render, 200 Hz is plenty for 100 Hz cmd_vel.
    return DeviceConfig(backend="keyboard", rate_hz=200.0)


@dataclass
class ConsoleConfig(Section):
    SECTION: ClassVar[str] = "console"
    host: str = "127.0.0.1"               # HTTP bind address; loopback unless you mean it
    port: int = 8080                      # 0 = any free port (tests)
    allowed_hosts: list[str] = field(default_factory=list)  # extra Host header names ("*": any)
    drive: bool = False                   # the page drives the robot (browser backend)
    input_stale_s: float = 0.25           # browser input older than this -> cmd_vel zero
    keyboard_deflection: float = 0.6      # a held key moves the virtual handle this far (0..1)
    device: DeviceConfig = field(default_factory=_browser_device)  # mapping + cmd_vel safety
    camera_stale_s: float = 1.0           # per-stream "down" thresholds (since last message)
    saliency_stale_s: float = 2.0
    odom_stale_s: float = 0.5
    occupancy_stale_s: float = 3.0
    attentiveness_stale_s: float = 1.5
    force_stale_s: float = 0.5
    device_stale_s: float = 0.5
    cmd_vel_stale_s: float = 0.5
    map_view_m: float = 10.0              # side of the top-down view around the robot
    map_px: int = 480                     # top-down image side
    jpeg_quality: int = 80
    overlay_alpha: float = 0.5            # saliency overlay opacity
    sim_query_period_s: float = 2.0       # ask config/sim for the geometry until it is known

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
        check_range(s, "port", self.port, 0, 65535)
        check_positive(s, "input_stale_s", self.input_stale_s)
        check_range(s, "keyboard_deflection", self.keyboard_deflection, 0.0, 1.0)
        for name in ("camera_stale_s", "saliency_stale_s", "odom_stale_s", "occupancy_stale_s",
                     "attentiveness_stale_s", "force_stale_s", "device_stale_s",
                     "cmd_vel_stale_s", "map_view_m", "sim_query_period_s"):
            check_positive(s, name, getattr(self, name))
        check_range(s, "map_px", self.map_px, 64, 2048)
        check_range(s, "jpeg_quality", self.jpeg_quality, 10, 100)
        check_range(s, "overlay_alpha", self.overlay_alpha, 0.0, 1.0)
