"""Config loading: defaults, json5 files, overrides, and errors that name the field."""

from __future__ import annotations

import dataclasses

import pytest

from common import config as C
from services.device.config import DeviceConfig
from services.eyetracker.config import EyetrackerConfig
from services.haptics.config import HapticsConfig
from services.mapper.config import MapperConfig
from services.memory.config import MemoryConfig
from services.saliency.config import SaliencyConfig
from services.sim.config import SimConfig


def test_paper_defaults():
    assert MemoryConfig().encoding_scale == 50.0
    assert MemoryConfig().decay_rate == 0.04
    assert HapticsConfig().gamma == 0.65 and HapticsConfig().n == 1.0
    assert SaliencyConfig().k_m == 0.5 and SaliencyConfig().k_d == 0.5
    assert MapperConfig().resolution_m == 0.02


def test_file_with_comments_and_overrides(tmp_path):
    p = tmp_path / "memory.json5"
    p.write_text("""{
      // the robot this memory serves
      robot: "r2",
      memory: { decay_rate: 0.1, window_m: 4, },
      zenoh: { transport: { shared_memory: { enabled: false } } },
    }""")
    cfg, rt = C.load_service_config(
        MemoryConfig, p, {"window_m": 6.0}, {"connect": ["tcp/10.0.0.1:7447"], "mode": None}
    )
    assert cfg.decay_rate == 0.1 and cfg.window_m == 6.0
    assert rt.robot == "r2" and rt.connect == ["tcp/10.0.0.1:7447"] and rt.mode == "peer"
    assert rt.zenoh["transport"]["shared_memory"]["enabled"] is False


@pytest.mark.parametrize(
    "cls,values,needle",
    [
        (MemoryConfig, {"decay_rate": 1.5}, "memory.decay_rate"),
        (MemoryConfig, {"decay_rat": 0.1}, "memory.decay_rat: unknown field"),
        (MemoryConfig, {"window_m": "big"}, "memory.window_m: must be a number"),
        (SaliencyConfig, {"k_m": 0.7}, "saliency.k_m: k_m + k_d must be 1"),
        (HapticsConfig, {"mode": "turbo"}, "haptics.mode"),
        (HapticsConfig, {"gamma": float("nan")}, "haptics.gamma"),
        (DeviceConfig, {"deadband_m": 0.1}, "device.deadband_m"),
        (SimConfig, {"seed": -1}, "sim.seed"),
        (MapperConfig, {"base_T_camera": [1.0] * 15}, "mapper.base_T_camera"),
        (C.RuntimeConfig, {"mode": "server"}, "runtime.mode"),
        (C.RuntimeConfig, {"robot": "a/b"}, "robot"),
        (C.RuntimeConfig, {"connect": ["nonsense"]}, "runtime.connect"),
    ],
)
def test_errors_name_the_field(cls, values, needle):
    with pytest.raises(ValueError, match=needle.replace(".", r"\.").replace("+", r"\+")):
        C.build_section(cls, values)


def test_file_errors(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        C.load_service_config(MemoryConfig, tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ memory: { decay_rate: 0.1, ")
    with pytest.raises(ValueError, match="not valid json5"):
        C.load_service_config(MemoryConfig, bad)
    other = tmp_path / "other.json5"
    other.write_text("{ haptics: {} }")
    with pytest.raises(ValueError, match="haptics: unknown top-level key"):
        C.load_service_config(MemoryConfig, other)


def test_every_service_config_round_trips_through_its_dict():
    for cls in (
        SaliencyConfig,
        EyetrackerConfig,
        MapperConfig,
        MemoryConfig,
        HapticsConfig,
        DeviceConfig,
        SimConfig,
        C.RuntimeConfig,
    ):
        cfg = cls()
        assert C.build_section(cls, cfg.to_dict()) == cfg
        assert dataclasses.is_dataclass(cfg)
