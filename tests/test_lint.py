""".ci/lint: CI runs it before the tests, and each failing check says how to fix it.

The script runs here on a small throw-away project (its own pyproject.toml, one package)
with the ruff and mypy of the interpreter that runs the tests.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

PYPROJECT = """\
[tool.ruff]
line-length = 100
[tool.ruff.lint]
select = ["E", "F", "I", "C90"]
[tool.mypy]
files = ["pkg"]
"""
# unsorted imports, not formatted, and a type error
BAD = 'import sys\nimport os\nx : int = "a"\nprint( os.sep, sys.argv )\n'


def tools() -> Path:
    if not ((BIN / "ruff").exists() and (BIN / "mypy").exists()):
        pytest.skip(f"no ruff/mypy beside {sys.executable} (install the 'lint' extra)")
    return BIN


def project(tmp_path: Path, body: str) -> Path:
    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "lint", tmp_path / ".ci" / "lint")
    (tmp_path / "pyproject.toml").write_text(PYPROJECT)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "mod.py").write_text(body)
    return tmp_path


def lint(repo: Path, *args: str, bin_dir: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, AME_LINT_BIN=str(bin_dir))
    return subprocess.run(
        ["bash", str(repo / ".ci" / "lint"), *args],
        cwd=repo,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_ci_runs_the_checks_after_the_install_and_before_the_tests():
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    lint_at = ci.index("bash .ci/lint")
    install_at = next(k for k, ln in enumerate(ci) if ln.endswith("deploy/install.sh"))
    tests_at = next(k for k, ln in enumerate(ci) if "pytest" in ln)
    assert install_at < lint_at < tests_at


def test_each_failing_check_is_named_with_its_fix(tmp_path):
    repo = project(tmp_path, BAD)
    r = lint(repo, bin_dir=tools())
    assert r.returncode == 1, r.stdout + r.stderr
    failed = [ln for ln in r.stderr.splitlines() if ln.startswith("lint: FAILED")]
    assert len(failed) == 3, r.stderr
    assert "ruff format ." in failed[0]
    assert "ruff check --fix ." in failed[1]
    assert "mypy" in failed[2]
    assert "I001" in r.stdout and "pkg/mod.py" in r.stdout


def test_fix_leaves_only_what_needs_hands_and_a_clean_project_passes(tmp_path):
    repo = project(tmp_path, BAD)
    r = lint(repo, "--fix", bin_dir=tools())
    assert r.returncode == 1
    failed = [ln for ln in r.stderr.splitlines() if ln.startswith("lint: FAILED")]
    assert len(failed) == 1 and "mypy" in failed[0], r.stderr
    assert (repo / "pkg" / "mod.py").read_text() == (
        'import os\nimport sys\n\nx: int = "a"\nprint(os.sep, sys.argv)\n'
    )

    (repo / "pkg" / "mod.py").write_text(
        'import os\nimport sys\n\nx: str = "a"\nprint(os.sep, sys.argv)\n'
    )
    r = lint(repo, bin_dir=tools())
    assert r.returncode == 0, r.stdout + r.stderr
    assert "lint: all checks passed" in r.stdout


def test_missing_tools_say_how_to_install_them(tmp_path):
    repo = project(tmp_path, "")
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    r = lint(repo, bin_dir=empty)
    assert r.returncode == 2
    assert "deploy/install.sh --extras lint" in r.stderr
