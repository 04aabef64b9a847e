"""Parameters declared once: limits on the fields, config sections that are the cores' params."""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pytest

from common import config as C
from common.params import NON_NEGATIVE, POSITIVE, UNIT, Int, Num, OneOf, Params, param
from services.console.config import ConsoleConfig
from services.device.config import DeviceConfig
from services.device.core import DeviceParams
from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.core import GazeParams
from services.foxglove.config import FoxgloveConfig
from services.haptics.config import HapticsConfig
from services.haptics.core import HapticsParams
from services.mapper.config import MapperConfig
from services.mapper.core import MapperParams
from services.memory.config import MemoryConfig
from services.memory.core import MemoryParams
from services.ros2.config import Ros2Config
from services.saliency.config import SaliencyConfig
from services.saliency.core import SaliencyParams
from services.sim.config import SimConfig
from services.sim.control import DriveParams
from services.sim.core import SimParams
from services.sim.render import SimCameraParams

ROOT = Path(__file__).resolve().parent.parent

# each service config section and the core parameters it is made of
SECTIONS = [
    (MemoryConfig, MemoryParams),
    (MapperConfig, MapperParams),
    (HapticsConfig, HapticsParams),
    (DeviceConfig, DeviceParams),
    (SaliencyConfig, SaliencyParams),
    (EyetrackerConfig, GazeParams),
    (SimConfig, SimParams),
    (SimConfig, SimCameraParams),
    (SimConfig, DriveParams),
]


@dataclass(frozen=True)
class Base(Params):
    SECTION: ClassVar[str] = "demo"
    rate_hz: float = param(10.0, POSITIVE)
    lo_m: float = param(0.0, NON_NEGATIVE)
    hi_m: float = param(1.0, Num(0.0, 5.0))
    share: float = param(0.5, UNIT)
    count: int = param(3, Int(1, 9))
    kind: str = param("a", OneOf(("a", "b")))

    def validate(self) -> None:
        self.require(self.hi_m > self.lo_m, "hi_m", "must exceed lo_m")


@dataclass(frozen=True)
class Derived(Base):
    extra_s: float = param(1.0, POSITIVE)
    calls: ClassVar[list] = []

    def validate(self) -> None:  # no super() call: the base's check still runs
        Derived.calls.append("derived")


@pytest.mark.parametrize(
    "values,message",
    [
        ({"rate_hz": 0.0}, "demo.rate_hz: must be a finite positive number (got 0.0)"),
        ({"rate_hz": math.inf}, "demo.rate_hz: must be a finite positive number (got inf)"),
        ({"lo_m": -1.0}, "demo.lo_m: must be a finite non-negative number (got -1.0)"),
        ({"hi_m": 6.0}, "demo.hi_m: must be in [0, 5] (got 6.0)"),
        ({"share": math.nan}, "demo.share: must be in [0, 1] (got nan)"),
        ({"count": 2.0}, "demo.count: must be an integer (got 2.0)"),
        ({"count": True}, "demo.count: must be an integer (got True)"),
        ({"count": 10}, "demo.count: must be in [1, 9] (got 10)"),
        ({"kind": "c"}, "demo.kind: must be one of ['a', 'b'] (got 'c')"),
        ({"hi_m": 0.5, "lo_m": 0.5}, "demo.hi_m: must exceed lo_m (got 0.5)"),
    ],
)
def test_limits_name_the_field_and_the_value(values, message):
    with pytest.raises(ValueError) as exc:
        Base(**values)
    assert str(exc.value) == message


def test_a_subclass_keeps_every_check_of_its_bases():
    Derived.calls.clear()
    assert Derived().extra_s == 1.0 and Derived.calls == ["derived"]
    with pytest.raises(ValueError, match="demo.hi_m: must exceed lo_m"):
        Derived(lo_m=2.0, hi_m=1.0)
    with pytest.raises(ValueError, match="demo.extra_s"):
        Derived(extra_s=-1.0)


@dataclass(frozen=True)
class Unlimited(Params):
    SECTION: ClassVar[str] = "demo"
    offset_m: float = 0.11  # a float declared without a limit of its own
    label: str = "x"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_float_without_a_limit_is_still_finite(bad):
    with pytest.raises(ValueError) as exc:
        Unlimited(offset_m=bad)
    assert str(exc.value) == f"demo.offset_m: must be a finite number (got {bad!r})"
    assert Unlimited(offset_m=-3.0).offset_m == -3.0  # any finite value: no range implied


def _float_fields_without_a_limit():
    """(section, field) for every float of a config section that declares no limit."""
    out = []
    sections = {s for s, _ in SECTIONS} | {Ros2Config, ConsoleConfig, FoxgloveConfig}
    # in a fixed order: pytest-xdist's workers must collect the same parameters
    for section in sorted(sections, key=lambda cls: cls.SECTION):
        hints = typing.get_type_hints(section)
        for f in dataclasses.fields(section):
            if hints[f.name] is float and "limit" not in f.metadata:
                out.append((section, f.name))
    return out


@pytest.mark.parametrize("section,name", _float_fields_without_a_limit())
@pytest.mark.parametrize("text", ["NaN", "Infinity", "-Infinity"])
def test_no_config_float_takes_nan_or_inf(section, name, text):
    """Before: nifalcon_z_center_m (no limit of its own) took --set nifalcon_z_center_m=NaN."""
    with pytest.raises(ValueError, match=rf"^{section.SECTION}\.{name}: "):
        C.build_section(section, {name: json.loads(text)})


def test_the_unlimited_floats_include_the_falcon_centre():
    assert (DeviceConfig, "nifalcon_z_center_m") in _float_fields_without_a_limit()


@pytest.mark.parametrize("section,core", SECTIONS)
def test_each_config_section_is_its_cores_parameters(section, core):
    cfg = section()
    assert isinstance(cfg, core)
    core_fields = {f.name: f for f in dataclasses.fields(core)}
    own = {f.name for f in dataclasses.fields(section)} - set(core_fields)
    for name in core_fields:  # one name and one default, from the core
        assert getattr(cfg, name) == getattr(core(), name), name
    assert not own & set(core_fields)
    # a bad value is refused by the section with the section's name in front
    limited = next(
        f
        for f in dataclasses.fields(core)
        if "limit" in f.metadata and isinstance(f.metadata["limit"], Num)
    )
    with pytest.raises(ValueError, match=rf"^{section.SECTION}\.{limited.name}: "):
        C.build_section(section, {limited.name: -1e30})


@pytest.mark.parametrize(
    "old,new,section",
    [
        ("max_range_m", "max_ray_m", MapperConfig),
        ("map_stale_after_s", "occupancy_stale_s", HapticsConfig),
        ("odom_stale_after_s", "odom_stale_s", HapticsConfig),
        ("workspace_half_m", "workspace_m", DeviceConfig),
        ("centering_stiffness_n_per_m", "centering_stiffness_npm", DeviceConfig),
    ],
)
def test_one_name_per_parameter(old, new, section):
    names = {f.name for f in dataclasses.fields(section)}
    assert new in names and old not in names
    with pytest.raises(ValueError, match=f"{section.SECTION}.{old}: unknown field"):
        C.build_section(section, {old: 1.0})


def test_resolved_drifts_keep_what_the_services_ran_with():
    h = HapticsConfig()
    assert (h.odom_stale_s, h.attentiveness_stale_s, h.occupancy_stale_s) == (0.1, 0.5, 2.0)
    with pytest.raises(ValueError, match="memory.resolution_m: must be in"):
        MemoryParams(resolution_m=0.001)
    with pytest.raises(ValueError, match="eyetracker.depth_max_m"):
        EyetrackerConfig(depth_max_m=math.nan)


@pytest.mark.parametrize("section,core", SECTIONS)
def test_the_deploy_files_load(section, core):
    cfg, _ = C.load_service_config(section, ROOT / "deploy" / "config" / f"{section.SECTION}.json5")
    assert isinstance(cfg, core)
