"""The haptics service's section (``haptics``): the core's parameters plus the
loop's rate and priority.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from common.params import POSITIVE, Int, param
from services.haptics.core import HapticsParams


@register
@dataclass(frozen=True)
class HapticsConfig(HapticsParams, Section):
    """The haptics service: the core's :class:`HapticsParams` plus the node's own fields."""

    rate_hz: float = param(1000.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))  # >0: SCHED_FIFO priority (Linux)
