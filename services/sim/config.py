"""The simulator's section (``sim``): the core's, the camera's and the drive's
parameters plus the scenario and the pacing.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from common.params import NON_NEGATIVE, POSITIVE, Int, param
from services.sim.control import DriveParams
from services.sim.core import SimParams
from services.sim.render import SimCameraParams


@register
@dataclass(frozen=True)
class SimConfig(SimParams, SimCameraParams, DriveParams, Section):
    """The simulator: the core's :class:`SimParams`, the camera's :class:`SimCameraParams`
    and the drive limits' :class:`DriveParams` (each declared once, in the core), plus
    the scenario and the pacing."""

    env: str = "e1"
    seed: int = param(0, Int(0))
    cmd_stale_s: float = param(0.3, POSITIVE)
    realtime: bool = True  # False: free-running, as fast as the CPU allows
    realtime_factor: float = param(1.0, POSITIVE)
    progress_rate_hz: float = param(2.0, NON_NEGATIVE)  # "progress" events (dwell timers); 0 = off
