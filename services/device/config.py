"""The device service's section (``device``): the core's mapping and safety
gate plus the I/O rates and the backends' fields.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, register
from common.params import NON_NEGATIVE, POSITIVE, Int, OneOf, param
from services.device.core import DeviceParams


def _axis_signs() -> list[float]:
    return [-1.0, -1.0, 1.0]


@register
@dataclass(frozen=True)
class DeviceConfig(DeviceParams, Section):
    """The device service: the core's :class:`DeviceParams` (mapping and safety gate)
    plus the I/O rates and the backends' fields."""

    backend: str = param("sim-falcon", OneOf(("sim-falcon", "nifalcon", "keyboard")))
    rate_hz: float = param(1000.0, POSITIVE)  # device I/O and force rendering
    cmd_rate_hz: float = param(100.0, POSITIVE)  # cmd_vel and device/state
    sim_script: str = param("idle", OneOf(("idle", "forward", "turn", "square")))
    sim_replay_path: str = ""  # CSV t_s,x_m,y_m,z_m; overrides sim_script
    sim_loop: bool = False
    hand_stiffness_npm: float = param(200.0, POSITIVE)
    hand_damping_nspm: float = param(5.0, NON_NEGATIVE)
    hand_mass_kg: float = param(0.3, POSITIVE)
    nifalcon_index: int = param(0, Int(0, 15))
    nifalcon_firmware: str = ""  # path to novint.bin (needed after power-on)
    nifalcon_library: str = ""  # path to libame_falcon.so; "" = search
    nifalcon_z_center_m: float = 0.11
    nifalcon_axis_signs: list[float] = param(factory=_axis_signs)
    keyboard_readout_hz: float = param(5.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))  # >0: SCHED_FIFO for the I/O thread (Linux)

    def validate(self) -> None:
        self.require(
            len(self.nifalcon_axis_signs) == 3
            and all(v in (-1.0, 1.0) for v in self.nifalcon_axis_signs),
            "nifalcon_axis_signs",
            "must be three of +1/-1",
        )
