"""The layers hold (docs/architecture.md, "The layers"): ``common/`` looks only down and
knows no service, services meet only through ``common`` and the bus, pure cores never
pull in the middleware, the study never a node, and only applications import ``ame``.

Two kinds of check. Grep-level: every ``import`` statement of a file, read with
``ast`` (those inside functions too). Import-level: the module is imported in a fresh
interpreter and its ``sys.modules`` is read afterwards, so what a module imports
indirectly (through ``common``, another core, a package ``__init__``) counts as well.

* ``common/``: each module belongs to one layer, base < wire < runtime, and imports
  only ``common`` modules of its own layer or below; none imports ``services`` or
  ``ame``; importing any of them loads no MuJoCo, OpenCV or SciPy;
* ``services/``: no module imports another service's ``node`` (the console too), and
  none imports ``ame``; each ``services/*/config.py`` loads no Zenoh;

* every ``services/*/core.py``, the references beside them, the pure device
  modules and ``common/params.py`` / ``common/config.py``: no ``zenoh``, no
  ``msgpack`` (the wire belongs to ``common/schema.py`` and the nodes), no node;
* the lockstep study (``services/study``: the pipeline, the study runner, the
  calibration, the simulated operator, the report and the statistics): no
  ``zenoh`` and no ``services.*.node`` module. The two live tools that run the real
  services over Zenoh with the simulated operator, ``ame demo`` (starts the distributed
  system) and ``ame/operator_device.py`` (a device service driven by the simulated
  operator), are applications: they live in ``ame/``, which may import anything.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

CORES = sorted(f"services.{p.parent.name}.core" for p in ROOT.glob("services/*/core.py"))
PURE = CORES + [
    "common.params",
    "common.config",
    "services.mapper.reference",
    "services.saliency.reference",
    "services.device.mapping",
    "services.device.falcon_sim",
]
STUDY = [
    "services.study.pipeline",
    "services.study.chain",
    "services.study.schedule",
    "services.study.trial",
    "services.study.study",
    "services.study.calibrate",
    "services.study.operator",
    "services.study.report",
    "services.study.stats",
    "services.study.awareness",
    "services.study.gaze",
    "services.study.executors",
    "services.study.sweep",
    "services.study.knobs",
    "services.study.presets",
    "services.study.protocol",
    "services.study.design",
    "services.study.analysis",
    "services.study.tables",
    "services.study.traits",
    "services.study.collisions",
    "services.study.records",
    "services.study.verify",
    "services.study.people",
    "services.study.people_report",
]
LIVE_STUDY_TOOLS: set[str] = set()  # none left: the live tools are applications (ame/)

# common/ by layer, lowest first; a module imports common modules of its layer or below
COMMON_LAYERS: dict[str, tuple[str, ...]] = {
    "base": ("params", "args", "geometry", "tilegrid", "perception"),  # numpy; no I/O
    "wire": ("schema", "keys", "mapquery", "recording"),  # messages, keys, files of them
    "runtime": ("config", "runtime", "realtime", "tuning", "mount"),  # files, Zenoh, threads
}
LAYER_OF = {f"common.{m}": rank for rank, mods in enumerate(COMMON_LAYERS.values()) for m in mods}
HEAVY = ("mujoco", "cv2", "scipy")  # what no common module may load at import
CONFIGS = sorted(f"services.{p.parent.name}.config" for p in ROOT.glob("services/*/config.py"))
APPS_IN_SERVICES: set[str] = set()  # none: applications live in ame/
# Services that still import another one's node, until their fix lands (none now; the
# test below fails when a listed one is gone, so its line goes with it).
KNOWN_NODE_IMPORTS: set[tuple[str, str]] = set()

_PROBE = """
import importlib, json, sys
importlib.import_module(sys.argv[1])
print(json.dumps(sorted(sys.modules)))
"""


def imported_by(module: str) -> set[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, module],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, f"import {module} failed:\n{out.stderr[-2000:]}"
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def _offending(mods: set[str], roots: tuple[str, ...]) -> list[str]:
    return sorted(
        m
        for m in mods
        if m.split(".")[0] in roots
        or (m.startswith("services.") and m.endswith(".node"))
        or m == "common.runtime"
    )


def test_every_core_is_listed():
    assert len(CORES) >= 10 and "services.memory.core" in CORES


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_no_middleware(module):
    bad = _offending(imported_by(module), ("zenoh", "msgpack"))
    assert not bad, f"{module} pulls in {bad}"


@pytest.mark.parametrize("module", STUDY)
def test_the_study_imports_no_node_and_no_zenoh(module):
    bad = _offending(imported_by(module), ("zenoh",))
    assert not bad, f"{module} pulls in {bad}"


def test_the_study_list_covers_the_package():
    """A new module in services/study must be classed as study (checked) or live."""
    found = {
        f"services.study.{p.stem}"
        for p in (ROOT / "services" / "study").glob("*.py")
        if p.stem != "__init__"
    }
    assert found == set(STUDY) | LIVE_STUDY_TOOLS, found ^ (set(STUDY) | LIVE_STUDY_TOOLS)


def test_the_probe_sees_indirect_imports():
    """The check can fail: a node module does pull in zenoh through common.runtime."""
    mods = imported_by("services.memory.node")
    assert "zenoh" in mods and "common.runtime" in mods


# --------------------------------------------------------------------------- grep-level


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every module an ``import`` statement of ``path`` names (``from a import b``: a.b
    as well as a, so that ``from services.device import node`` counts as the node)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def py_files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_every_common_module_has_a_layer():
    found = {module_name(p) for p in py_files("common")} - {"common"}
    assert found == set(LAYER_OF), found ^ set(LAYER_OF)


def test_common_imports_no_service_and_no_application():
    bad = {
        module_name(p): sorted(m for m in imports_of(p) if m.split(".")[0] in ("services", "ame"))
        for p in py_files("common")
    }
    assert not {k: v for k, v in bad.items() if v}


def test_common_looks_only_down():
    bad = []
    for p in py_files("common"):
        me = module_name(p)
        for m in imports_of(p):
            if m in LAYER_OF and me in LAYER_OF and LAYER_OF[m] > LAYER_OF[me]:
                bad.append(f"{me} ({list(COMMON_LAYERS)[LAYER_OF[me]]}) imports {m}")
    assert not bad, bad


def _service_of(module: str) -> str:
    return module.split(".")[1]


def node_imports_across_services() -> set[tuple[str, str]]:
    found = set()
    for p in py_files("services"):
        me = module_name(p)
        for m in imports_of(p):
            parts = m.split(".")
            if (
                len(parts) == 3
                and parts[0] == "services"
                and parts[2] == "node"
                and parts[1] != _service_of(me)
            ):
                found.add((me, m))
    return found


def test_no_service_imports_another_services_node():
    found = node_imports_across_services()
    new = found - KNOWN_NODE_IMPORTS
    assert not new, f"a service imports another one's node: {sorted(new)}"
    gone = KNOWN_NODE_IMPORTS - found
    assert not gone, f"fixed, take it off KNOWN_NODE_IMPORTS: {sorted(gone)}"


def test_the_node_check_can_fail(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("def f():\n    from services.device import node\n")
    assert "services.device.node" in imports_of(bad)


def test_no_service_imports_an_application():
    bad = {
        module_name(p): sorted(m for m in imports_of(p) if m.split(".")[0] == "ame")
        for p in py_files("services")
        if module_name(p) not in APPS_IN_SERVICES
    }
    assert not {k: v for k, v in bad.items() if v}


def test_the_grep_finds_no_service_in_common():
    """The issue's own check, as it is written."""
    out = subprocess.run(
        ["grep", "-rn", r"from services\|import services", "common/"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 1 and not out.stdout, out.stdout


# --------------------------------------------------------------------------- import-level


@pytest.mark.parametrize("module", sorted(LAYER_OF))
def test_no_common_module_loads_mujoco_opencv_or_scipy(module):
    mods = imported_by(module)
    bad = sorted(m for m in mods if m.split(".")[0] in (*HEAVY, "services", "ame"))
    assert not bad, f"{module} pulls in {bad}"


def test_the_heavy_check_can_fail():
    assert "mujoco" in imported_by("services.sim.config")


@pytest.mark.parametrize("module", CONFIGS)
def test_service_configs_import_no_middleware_and_no_node(module):
    bad = _offending(imported_by(module), ("zenoh", "ame"))
    assert not bad, f"{module} pulls in {bad}"


def test_every_service_with_a_core_owns_its_config():
    with_core = {m.split(".")[1] for m in CORES}
    with_config = {m.split(".")[1] for m in CONFIGS}
    assert with_core <= with_config, with_core - with_config
