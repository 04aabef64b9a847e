"""The eye tracker's section (``eyetracker``): the gaze map's parameters and
the gaze sources' fields.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from common.config import Section, register
from common.params import NON_NEGATIVE, POSITIVE, Int, OneOf, param
from services.eyetracker.core import GazeParams


@register
@dataclass(frozen=True)
class EyetrackerConfig(GazeParams, Section):
    """The eye tracker: the core's :class:`GazeParams` (the fovea, and the saliency
    core's fusion parameters with their checks) plus the gaze sources' fields."""

    SECTION: ClassVar[str] = "eyetracker"
    source: str = param(
        "sim", OneOf(("sim", "csv", "pupil", "operator"))
    )  # operator: the simulated operator's gaze
    csv_path: str = ""  # csv rows t,x,y,confidence (norm_pos, origin bottom-left)
    csv_loop: bool = True  # csv source: start again at the end
    pupil_address: str = "127.0.0.1"  # Pupil Capture's Pupil Remote
    pupil_port: int = param(50020, Int(1, 65535))
    surface_name: str = "screen"  # surface tracker surface = the operator's screen
    sim_rate_hz: float = param(120.0, POSITIVE)  # sim source: sample rate
    sim_period_s: float = param(8.0, POSITIVE)  # sim source: one loop of the scan path
    sim_blink_every_s: float = param(0.0, NON_NEGATIVE)  # sim source: a blink this often (0: never)
    sim_blink_s: float = param(0.15, POSITIVE)  # sim source: blink length

    def validate(self) -> None:
        if self.source == "csv" and not self.csv_path:
            raise ValueError(f"{self.SECTION}.csv_path: required when source is 'csv' (got '')")
