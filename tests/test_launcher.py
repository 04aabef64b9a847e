"""``ame up`` / ``ame status`` / ``ame get`` as processes, the way a user runs them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import psutil
import pytest

from common.launcher import load_profile, resolve_profile_path
from common.testing import free_port, wait_for

ROOT = Path(__file__).resolve().parent.parent


class Output:
    """Collects a process's output lines on a thread."""

    def __init__(self, proc):
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._t.start()

    def _pump(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def has(self, text):
        return any(text in ln for ln in self.lines)

    def __str__(self):
        return "\n".join(self.lines)


def write_profile(tmp_path, port, marker):
    p = tmp_path / "small.json5"
    p.write_text(f"""{{
      robot: "launchtest",
      connect: "tcp/127.0.0.1:{port}",
      router: {{ listen: ["tcp/127.0.0.1:{port}"], prefer_zenohd: false }},
      services: [
        {{ name: "alpha", module: "tests.fixtures.dummy_service", args: ["--name", "alpha"],
           restart: true }},
        {{ name: "beta", module: "tests.fixtures.dummy_service",
           args: ["--name", "beta", "--crash-after", "1.0", "{marker}"], restart: true }},
      ],
    }}""")
    return p


def ame(*args, **kw):
    return subprocess.run([sys.executable, "-m", "common.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=30, **kw)


def test_up_status_restart_and_clean_stop(tmp_path):
    port = free_port()
    marker = tmp_path / "crashed-once"
    profile = write_profile(tmp_path, port, marker)
    proc = subprocess.Popen([sys.executable, "-m", "common.cli", "up", str(profile)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    out = Output(proc)
    try:
        wait_for(lambda: out.has("all 3 services up"), timeout_s=40, what=f"ready\n{out}")
        # beta crashes once on purpose: reported with its exit code and restarted
        wait_for(lambda: out.has("beta exited with code 3"), timeout_s=20, what="crash report")
        assert out.has("crashing on purpose")
        wait_for(lambda: out.has("restarting beta (1/5)"), timeout_s=10, what="restart")

        def status_lists_all():
            r = ame("status", "--robot", "launchtest", "--connect", f"tcp/127.0.0.1:{port}")
            return r.returncode == 0 and all(n in r.stdout for n in ("alpha", "beta", "router"))

        wait_for(status_lists_all, timeout_s=20, what="status listing")
        r = ame("get", "config", "alpha", "--robot", "launchtest",
                "--connect", f"tcp/127.0.0.1:{port}")
        assert r.returncode == 0 and json.loads(r.stdout)["service"] == "alpha"

        # kill -9 alpha: reported and restarted
        children = psutil.Process(proc.pid).children(recursive=True)
        alpha = [c for c in children if "alpha" in " ".join(c.cmdline())]
        assert alpha
        alpha[0].kill()
        wait_for(lambda: out.has("alpha exited with code -9"), timeout_s=10, what="kill report")
        wait_for(lambda: out.has("restarting alpha (1/5)"), timeout_s=10, what="alpha restart")
        wait_for(status_lists_all, timeout_s=20, what="alpha back")

        pids = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        os.kill(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=20) == 0, str(out)
        assert out.has("all stopped")
        wait_for(lambda: not [p for p in pids if psutil.pid_exists(p)
                              and psutil.Process(p).status() != psutil.STATUS_ZOMBIE],
                 timeout_s=5, what="no orphans")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_status_without_a_router_says_so():
    r = ame("status", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0 and "cannot reach Zenoh" in r.stderr


def test_profile_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        resolve_profile_path(str(tmp_path / "nope"))
    p = tmp_path / "p.json5"
    p.write_text('{ services: [ { name: "a" } ] }')
    with pytest.raises(ValueError, match="needs at least name and module"):
        load_profile(p)
    p.write_text('{ services: [ { name: "a", module: "m", restart: true, colour: 1 } ] }')
    with pytest.raises(ValueError, match="unknown key 'colour'"):
        load_profile(p)


@pytest.mark.parametrize("name", ["local"])
def test_shipped_profiles_resolve(name):
    prof = load_profile(resolve_profile_path(name))
    assert prof.services and all(s.command for s in prof.services)
    for s in prof.services:
        if s.name != "router":
            module = s.command[s.command.index("-m") + 1]
            assert (ROOT / module.replace(".", "/")).is_dir() or \
                (ROOT / (module.replace(".", "/") + ".py")).is_file(), module
