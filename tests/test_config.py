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


@pytest.mark.parametrize(
    "text,needle",
    [
        ("{ memory: 5 }", "memory: must be an object (got 5) in "),
        ("{ memory: [1, 2] }", "memory: must be an object (got [1, 2]) in "),
        ("{ runtime: 'peer' }", "runtime: must be an object (got 'peer') in "),
        ("{ zenoh: 7 }", "zenoh: must be an object (got 7) in "),
        ("{ memory: { decay_rate: 0.1, nested: 5 } }", "memory.nested: unknown field"),
    ],
)
def test_a_section_that_is_not_an_object_is_a_config_error(tmp_path, text, needle):
    """Before: ``{memory: 5}`` raised TypeError ('int' object is not iterable)."""
    p = tmp_path / "c.json5"
    p.write_text(text)
    with pytest.raises(C.ConfigError) as exc:
        C.load_service_config(MemoryConfig, p)
    assert needle in str(exc.value)


def test_files_that_are_not_json5_text_are_config_errors_naming_the_file(tmp_path):
    """Before: a binary file gave "'utf-8' codec can't decode byte ..." without the file's
    name; a 200 000-deep file a RecursionError."""
    binary = tmp_path / "binary.json5"
    binary.write_bytes(bytes(range(256)))
    deep = tmp_path / "deep.json5"
    deep.write_text("{ memory: " + "[" * 200_000 + "]" * 200_000 + " }")
    for path, why in ((binary, "is not UTF-8 text"), (deep, "is nested too deeply")):
        with pytest.raises(C.ConfigError) as exc:
            C.load_service_config(MemoryConfig, path)
        assert f"config: {path} {why}" in str(exc.value)
    with pytest.raises(C.ConfigError, match="cannot read"):
        C.read_json5(tmp_path)  # a folder


def test_every_loader_error_is_a_config_error():
    for values in ({"decay_rate": 1.5}, {"decay_rat": 0.1}, {"window_m": "big"}):
        with pytest.raises(C.ConfigError):
            C.build_section(MemoryConfig, values)
    with pytest.raises(C.ConfigError, match="memory: must be an object"):
        C.build_section(MemoryConfig, 5)  # type: ignore[arg-type]
