"""deploy/install.sh and the README's two commands.

The slow test clones the repository into a temporary folder and runs the README's install
command there with the distribution's own ``/usr/bin/python3``, which carries an
``EXTERNALLY-MANAGED`` marker (PEP 668), then ``ame --help`` and the README's test command
through the commands the README names. The quick tests run the script with fake
interpreters (too old, no venv module) and check that README and ``.ci/run`` agree.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SYSTEM_PY = Path("/usr/bin/python3")


def readme_commands() -> tuple[str, str, str]:
    """(install command, the ame it then runs, test command) from the README's first block."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## On a fresh machine", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    lines = [ln.split("#", 1)[0].strip() for ln in block.splitlines() if ln.strip()]
    install_line, test_line = lines[0], next(ln for ln in lines if "pytest" in ln)
    install, run_demo = (part.strip() for part in install_line.split("&&"))
    return install, run_demo.split()[0], test_line


def clean_env(**extra: str) -> dict[str, str]:
    """The caller's environment without what would let the clone import this checkout."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k
        not in (
            "PYTHONPATH",
            "VIRTUAL_ENV",
            "PYTHONHOME",
            "AME_EXTRAS",
            "PYTHON",
            "AME_SYSTEM_PACKAGES",
        )
    }
    env.update(extra)
    return env


def write_exe(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


# --------------------------------------------------------------------- README and CI


def test_ci_runs_exactly_the_readme_test_command():
    install, ame, test_cmd = readme_commands()
    assert install == "bash deploy/install.sh"
    assert ame == ".venv/bin/ame", "the README must name the ame just installed, not PATH's"
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert test_cmd in ci, f".ci/run does not run the README's test command {test_cmd!r}"
    assert any(ln.endswith(install) for ln in ci[: ci.index(test_cmd)]), (
        ".ci/run must run the README's install command before the tests"
    )


# --------------------------------------------------------------------- unusable interpreters


@pytest.fixture
def bare_repo(tmp_path):
    """A folder with only what install.sh reads before it creates .venv."""
    repo = tmp_path / "repo"
    (repo / "deploy").mkdir(parents=True)
    shutil.copy(ROOT / "deploy" / "install.sh", repo / "deploy" / "install.sh")
    shutil.copy(ROOT / "pyproject.toml", repo / "pyproject.toml")
    return repo


def fake_python(tmp_path: Path, name: str, shadow: dict[str, str]) -> Path:
    """A real interpreter (this one) whose import path starts with the modules in ``shadow``."""
    sdir = tmp_path / f"{name}-shadow"
    for rel, body in shadow.items():
        (sdir / rel).parent.mkdir(parents=True, exist_ok=True)
        (sdir / rel).write_text(body)
    bindir = tmp_path / f"{name}-bin"
    bindir.mkdir()
    write_exe(bindir / "python3", f'#!/bin/sh\nPYTHONPATH="{sdir}" exec "{sys.executable}" "$@"\n')
    return bindir


def run_install(repo: Path, env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", str(repo / "deploy" / "install.sh"), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def assert_one_line_error(r: subprocess.CompletedProcess, *words: str) -> str:
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def test_python_older_than_3_11_on_path_gets_one_line_and_exit_2(tmp_path, bare_repo):
    bindir = fake_python(
        tmp_path,
        "old",
        {"sitecustomize.py": "import sys\nsys.version_info = (3, 10, 12, 'final', 0)\n"},
    )
    env = clean_env(PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}")
    r = run_install(bare_repo, env)
    assert_one_line_error(r, "Python 3.10.12", ">= 3.11", "PYTHON=")
    assert not (bare_repo / ".venv").exists()


def test_python_without_venv_module_gets_one_line_and_exit_2(tmp_path, bare_repo):
    bindir = fake_python(
        tmp_path,
        "novenv",
        {"ensurepip/__init__.py": "raise ModuleNotFoundError(\"No module named 'ensurepip'\")\n"},
    )
    mm = f"{sys.version_info[0]}.{sys.version_info[1]}"
    r = run_install(bare_repo, clean_env(PYTHON=str(bindir / "python3")))
    assert_one_line_error(r, "venv", f"python{mm}-venv")
    assert not (bare_repo / ".venv").exists()


def test_missing_interpreter_and_unknown_extra_get_one_line_and_exit_2(tmp_path, bare_repo):
    r = run_install(bare_repo, clean_env(PYTHON=str(tmp_path / "no-such-python")))
    assert_one_line_error(r, "no-such-python", ">= 3.11")
    r = run_install(bare_repo, clean_env(PYTHON=sys.executable), "--extras", "test,nosuch")
    assert_one_line_error(r, "unknown extra nosuch", "test")
    assert not (bare_repo / ".venv").exists()


# --------------------------------------------------------------------- a fresh clone


def externally_managed_python() -> Path:
    """/usr/bin/python3 when it is >= 3.11, distribution-managed and has venv; else skip."""
    if not SYSTEM_PY.exists():
        pytest.skip("no /usr/bin/python3 on this machine")
    probe = (
        "import sys, sysconfig, pathlib, importlib.util as u; "
        "print(sys.version_info >= (3, 11), "
        "(pathlib.Path(sysconfig.get_path('stdlib')) / 'EXTERNALLY-MANAGED').exists(), "
        "all(u.find_spec(m) for m in ('venv', 'ensurepip')))"
    )
    r = subprocess.run([str(SYSTEM_PY), "-I", "-c", probe], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"/usr/bin/python3 does not run: {r.stderr.strip()[-200:]}")
    new_enough, managed, has_venv = (w == "True" for w in r.stdout.split())
    if not new_enough:
        pytest.skip("/usr/bin/python3 is older than 3.11")
    if not managed:
        pytest.skip("/usr/bin/python3 carries no EXTERNALLY-MANAGED marker")
    if not has_venv:
        pytest.skip("/usr/bin/python3 lacks the venv module (Debian: apt install python3-venv)")
    return SYSTEM_PY


def fresh_clone(dest: Path) -> Path:
    """``git clone`` of this checkout, with its uncommitted edits laid over it (none in CI)."""
    if shutil.which("git") is None:
        pytest.skip("no git command")
    git = ["git", "-C", str(ROOT)]
    if subprocess.run([*git, "rev-parse", "--git-dir"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    subprocess.run(["git", "clone", "-q", str(ROOT), str(dest)], check=True, timeout=120)
    changed = subprocess.run(
        [*git, "ls-files", "-z", "--modified", "--others", "--exclude-standard"],
        capture_output=True,
        check=True,
    ).stdout
    deleted = subprocess.run(
        [*git, "ls-files", "-z", "--deleted"], capture_output=True, check=True
    ).stdout
    for rel in filter(None, deleted.decode().split("\0")):
        (dest / rel).unlink(missing_ok=True)
    for rel in filter(None, changed.decode().split("\0")):
        if (ROOT / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)
    return dest


def no_root_no_sudo_path(tmp_path: Path) -> tuple[str, Path]:
    """A PATH on which the user is not root, there is no sudo and no EGL, and apt-get only
    records that it was called."""
    bindir = tmp_path / "nosudo-bin"
    bindir.mkdir()
    for tool in ("bash", "dirname", "cat", "rm", "grep", "tail", "env", "sed"):
        found = shutil.which(tool)
        assert found, f"{tool} is needed to run install.sh"
        (bindir / tool).symlink_to(found)
    write_exe(bindir / "id", "#!/bin/sh\necho 1000\n")
    write_exe(bindir / "ldconfig", "#!/bin/sh\nexit 0\n")
    marker = tmp_path / "apt-get-was-called"
    write_exe(bindir / "apt-get", f'#!/bin/sh\ntouch "{marker}"\nexit 1\n')
    return str(bindir), marker


def test_readme_commands_work_in_a_fresh_clone_with_an_externally_managed_python(tmp_path):
    py = externally_managed_python()
    clone = fresh_clone(tmp_path / "clone")
    install, ame, test_cmd = readme_commands()
    # A test must not apt-get on the machine it runs on: the Debian step is checked below
    # with a fake apt-get instead.
    env = clean_env(PYTHON=str(py), AME_SYSTEM_PACKAGES="0")

    r = subprocess.run(
        ["bash", "-c", install], cwd=clone, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "externally-managed-environment" not in r.stderr
    assert "creating .venv" in r.stdout

    r = subprocess.run(
        [str(clone / ame), "--help"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "usage: ame" in r.stdout, r.stdout + r.stderr
    venv_py = clone / ".venv" / "bin" / "python"
    r = subprocess.run(
        [str(venv_py), "-c", "import sys, common; print(common.__file__); print(sys.base_prefix)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    common_file, base = r.stdout.split()
    assert Path(common_file).is_relative_to(clone), "ame must run the clone's code"
    real_base = subprocess.run(
        [str(py), "-I", "-c", "import sys; print(sys.base_prefix)"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert base == real_base, "the .venv is built from /usr/bin/python3"
    r = subprocess.run(
        [str(py), "-I", "-c", "import importlib.util as u; print(u.find_spec('common') is None)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    assert r.stdout.strip() == "True", "nothing may be installed into the system's Python"

    # The README's test command, on this file's quickest test only.
    r = subprocess.run(
        [
            "bash",
            "-c",
            f"{test_cmd} -p no:cacheprovider "
            "tests/test_install.py::test_ci_runs_exactly_the_readme_test_command",
        ],
        cwd=clone,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout + r.stderr

    # Again, as a user who is not root and has no sudo: nothing reinstalled, the missing
    # Debian packages named, apt-get never called, and the install still succeeds.
    path, apt_called = no_root_no_sudo_path(tmp_path)
    r = subprocess.run(
        ["bash", "-c", install],
        cwd=clone,
        capture_output=True,
        text=True,
        env=clean_env(PYTHON=str(py), PATH=path),
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert ".venv is up to date" in r.stdout, r.stdout
    assert "not root and no sudo" in r.stderr
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in r.stderr, r.stderr
    assert "apt-get install chromium chromium-driver" in r.stderr, r.stderr
    assert not apt_called.exists()

    # A changed pyproject.toml is picked up.
    with open(clone / "pyproject.toml", "a") as f:
        f.write("\n# changed by test_install\n")
    r = subprocess.run(
        ["bash", "-c", install], cwd=clone, env=env, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "installing AME" in r.stdout and "creating" not in r.stdout, r.stdout
    r = subprocess.run(
        [str(clone / ame), "--help"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
