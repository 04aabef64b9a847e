"""The layers hold: pure cores never pull in the middleware, the study never a node.

Each module is imported in a fresh interpreter and its ``sys.modules`` is read
afterwards, so what a module imports indirectly (through ``common``, another
core, a package ``__init__``) counts as well.

* every ``services/*/core.py``, the references beside them, the pure device
  modules and ``common/params.py`` / ``common/config.py``: no ``zenoh``, no
  ``msgpack`` (the wire belongs to ``common/schema.py`` and the nodes), no node;
* the lockstep study (``services/study``: the pipeline, the study runner, the
  calibration, the simulated operator, the report and the statistics): no
  ``zenoh`` and no ``services.*.node`` module. The study package also holds two
  live tools that run the real services over Zenoh and so are exempt:
  ``demo.py`` (starts the distributed system) and ``operator_device.py`` (a
  device service driven by the simulated operator).
"""

from __future__ import annotations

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
]
LIVE_STUDY_TOOLS = {"services.study.demo", "services.study.operator_device"}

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
