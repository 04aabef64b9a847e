"""The saliency service's section (``saliency`` in a config file): exactly the
core's parameters.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from services.saliency.core import SaliencyParams


@register
@dataclass(frozen=True)
class SaliencyConfig(SaliencyParams, Section):
    """The saliency service: exactly the core's :class:`SaliencyParams`."""
