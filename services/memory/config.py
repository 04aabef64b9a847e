"""The memory's section (``memory``): the core's parameters plus the node's own
fields.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from common.params import POSITIVE, Int, param
from services.memory.core import MemoryParams


@register
@dataclass(frozen=True)
class MemoryConfig(MemoryParams, Section):
    """The memory service: the core's :class:`MemoryParams` plus the node's own fields."""

    publish_period_s: float = param(0.1, POSITIVE)  # AttentivenessMap window publication
    snapshot_path: str = ""  # "" = no persistence
    snapshot_period_s: float = param(10.0, POSITIVE)
    max_query_cells: int = param(12_000_000, Int(1, 16_000_000))  # larger get replies refused
