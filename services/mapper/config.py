"""The mapper's section (``mapper``): the core's parameters plus the node's own
fields.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from common.params import POSITIVE, Int, param
from services.mapper.core import MapperParams


@register
@dataclass(frozen=True)
class MapperConfig(MapperParams, Section):
    """The mapper service: the core's :class:`MapperParams` plus the node's own fields."""

    join_timeout_s: float = param(0.5, POSITIVE)  # a frame's saliency later than this: drop
    join_buffer: int = param(8, Int(1, 1024))  # unmatched frames / saliency maps held
    occupancy_period_s: float = param(0.5, POSITIVE)  # OccupancyGrid publication (~2 Hz)
    saliency_source: str = ""  # only SaliencyMaps of this source; "" = any

    def validate(self) -> None:
        self.require(
            isinstance(self.saliency_source, str) and len(self.saliency_source) <= 64,
            "saliency_source",
            "must be a short string",
        )
