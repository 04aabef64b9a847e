"""A bad value on the command line or in a file: one line naming it, exit code 2, no traceback.

Each case failed before (issue 27, points 15-17): a traceback (TypeError, RecursionError,
ValueError, FileNotFoundError), exit code 1, an error that did not name the file or the
field, or the value accepted. None of them needs a running Zenoh router: every check
happens before a session opens (the endpoint below has nobody listening).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.kit import free_port

ROOT = Path(__file__).resolve().parent.parent
NOBODY = f"tcp/127.0.0.1:{free_port()}"  # a router nobody runs: nothing may try to reach it


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "five.json5").write_text("{ memory: 5 }")
    (d / "deep.json5").write_text("{ memory: " + "[" * 200_000 + "]" * 200_000 + " }")
    (d / "binary.json5").write_bytes(bytes(range(256)) * 4)
    (d / "deep-profile.json5").write_text("{ services: " + "[" * 200_000 + "]" * 200_000 + " }")
    dummy = '{ name: "a", module: "tests.fixtures.dummy_service"'
    (d / "many.json5").write_text(f'{{ services: [ {dummy}, max_restarts: "many" }} ] }}')
    (d / "env.json5").write_text(f'{{ services: [ {dummy}, env: "X=1" }} ] }}')
    (d / "restart.json5").write_text(f'{{ services: [ {dummy}, restart: "yes" }} ] }}')
    (d / "text.mcap").write_text("not a recording\n")
    return d


# (argv after `python -m`, what the one line must say); {d}: the folder of bad files
CASES = [
    # 15: tracebacks before
    (["services.memory", "--config", "{d}/five.json5"], "memory: must be an object (got 5) in"),
    (["services.memory", "--config", "{d}/deep.json5"], "{d}/deep.json5 is nested too deeply"),
    (["ame.cli", "up", "{d}/deep-profile.json5"], "{d}/deep-profile.json5 is nested too deeply"),
    (["ame.cli", "get", "config", "bad name"], "must be 1-64 letters, digits, '_' or '-'"),
    (["ame.cli", "get", "config", "**"], "(got '**')"),
    (["ame.cli", "status", "--robot", "a/b"], "ame status: robot: must be 1-64 letters"),
    (["ame.cli", "get", "config", "sim", "--robot", "a/b"], "(got 'a/b')"),
    (["ame.cli", "status", "--timeout", "nan"], "argument --timeout: must be a finite positive"),
    (["ame.cli", "replay", "{d}/text.mcap"], "{d}/text.mcap is not an MCAP file"),
    (["ame.cli", "record", "/nonexistent/dir/x.mcap"], "no folder /nonexistent/dir"),
    # 16: exit code 1, or the file or field not named
    (
        ["ame.cli", "console", "--port", "70000"],
        "console.port: must be in [0, 65535] (got 70000)",
    ),
    (["ame.cli", "console", "--port", "-1"], "console.port: must be in [0, 65535] (got -1)"),
    (["ame.cli", "console", "--host", ""], "console.host: must be an address"),
    (["services.memory", "--config", "{d}/binary.json5"], "{d}/binary.json5 is not UTF-8 text"),
    (["ame.cli", "up", "{d}/many.json5"], "services[0].max_restarts: must be an integer"),
    (["ame.cli", "up", "{d}/env.json5"], "services[0].env: must be an object of strings"),
    (["ame.cli", "up", "{d}/restart.json5"], "services[0].restart: must be true or false"),
    # 17: accepted before
    (
        ["services.device", "--set", "nifalcon_z_center_m=NaN"],
        "device.nifalcon_z_center_m: must be a finite number (got nan)",
    ),
    (["ame.cli", "up", "local", "--for", "nan"], "argument --for: must be a finite positive"),
    (["ame.cli", "up", "local", "--remind-every", "nan"], "argument --remind-every: must be"),
    (["ame.cli", "up", "local", "--ready-timeout", "inf"], "argument --ready-timeout: must be"),
    (["ame.cli", "record", "--for", "nan", "{d}/x.mcap"], "argument --for: must be a finite"),
    (["ame.cli", "replay", "--rate", "nan", "{d}/text.mcap"], "argument --rate: must be a"),
    (["ame.cli", "get", "attentiveness", "--at", "nan", "0"], "argument --at: must be a finite"),
]


@pytest.mark.parametrize("argv,needle", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_bad_value_is_one_line_and_exit_2(files, argv, needle):
    argv = [a.format(d=files) for a in argv]
    needle = needle.format(d=files)
    if argv[0] == "ame.cli" and argv[1] in ("status", "get", "replay"):
        argv += ["--connect", NOBODY, "--mode", "client"]
    if argv[:2] == ["ame.cli", "up"]:  # checked before it would print them: nothing starts,
        argv.append("--print-commands")  # even where the check is missing
    r = subprocess.run(
        [sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if needle in ln]
    assert len(lines) == 1, r.stderr  # said once, on one line
    assert not lines[0].startswith("usage:") and r.stdout == "", r.stdout
