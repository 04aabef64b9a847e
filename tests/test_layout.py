"""The layout issue 15 set up: pure modules stay pure, the console has no import cycle."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _loaded_after_import(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return set(out.stdout.split())


@pytest.mark.parametrize(
    "module",
    [
        "common.keys",
        "common.geometry",
        "common.realtime",
        "common.mapquery",
        "common.tilegrid",
    ],
)
def test_pure_modules_import_no_zenoh(module):
    loaded = _loaded_after_import(module)
    assert "zenoh" not in loaded, f"{module} pulls in zenoh"


def test_console_web_does_not_import_the_node():
    loaded = _loaded_after_import("services.console.web")
    assert "services.console.node" not in loaded


def test_the_references_live_in_reference_py():
    import services.memory.core as memory_core

    assert not hasattr(memory_core, "EagerMemory")
    for service in ("memory", "mapper", "saliency"):
        assert (ROOT / "services" / service / "reference.py").is_file()
    assert not (ROOT / "services" / "tilegrid.py").exists()
