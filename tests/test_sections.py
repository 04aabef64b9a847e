"""The registry of config sections: each service registers its own, ``ame config`` finds
them by name and loads only the module it needs."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from typing import ClassVar

import pytest

from ame import sections
from common import config as C
from tests.test_layers import ROOT, imported_by


def test_every_service_config_module_is_listed():
    on_disk = {f"services.{p.parent.name}.config" for p in ROOT.glob("services/*/config.py")}
    assert on_disk <= set(sections.SERVICE_CONFIGS.values()), on_disk - set(
        sections.SERVICE_CONFIGS.values()
    )


@pytest.mark.parametrize("name", sorted(sections.SERVICE_CONFIGS))
def test_each_listed_module_registers_its_section(name):
    cls = sections.section(name)
    assert cls.SECTION == name and cls.__module__ == sections.SERVICE_CONFIGS[name]
    assert C.SECTIONS[name] is cls
    assert C.build_section(cls, {}) == cls()


def test_one_section_loads_only_its_own_module():
    probe = "from ame import sections; sections.section('memory')"
    out = subprocess.run(
        [sys.executable, "-c", probe + "; import sys; print(sorted(sys.modules))"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "'services.memory.config'" in out.stdout
    assert "'mujoco'" not in out.stdout and "'services.sim.config'" not in out.stdout


def test_reading_the_registry_module_loads_no_service():
    mods = imported_by("common.config")
    assert not [m for m in mods if m.startswith(("services", "mujoco"))]


def test_a_second_class_cannot_take_a_registered_name():
    @dataclasses.dataclass
    class Impostor(C.Section):
        SECTION: ClassVar[str] = "memory"

    sections.section("memory")
    with pytest.raises(ValueError, match="'memory'.*both claim it"):
        C.register(Impostor)


def test_an_unknown_section_names_the_known_ones():
    with pytest.raises(ValueError, match=r"^mapperr: unknown config section \(registered: "):
        sections.section("mapperr")


def ame_config(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ame", "config", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_ame_config_checks_files_and_names_the_field(tmp_path):
    good = ame_config("--check", *map(str, sorted((ROOT / "deploy" / "config").glob("*.json5"))))
    assert good.returncode == 0, good.stderr
    bad = tmp_path / "bad.json5"
    bad.write_text("{ robot: 'satyrr', memory: { decay_rate: 1.5 }, mapper: { typo_m: 1 } }")
    out = ame_config("--check", str(bad))
    assert out.returncode == 1
    assert "memory.decay_rate: must be in [0, 1] (got 1.5)" in out.stderr
    assert "mapper.typo_m: unknown field" in out.stderr


def test_ame_config_shows_a_section_with_overrides():
    out = ame_config("memory", "--set", "decay_rate=0.1")
    assert out.returncode == 0, out.stderr
    assert '"decay_rate": 0.1' in out.stdout
    assert ame_config("memory", "--set", "decay_rate=2").returncode == 2


def test_ame_config_checks_a_profiles_files():
    out = ame_config("--profile", "robot-ros2")
    assert out.returncode == 0, out.stderr
    assert "ros2.json5" in out.stdout
