"""``ame up`` / ``ame status`` / ``ame get`` as processes, the way a user runs them."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from ame.launcher import (
    AlreadyRunning,
    Backoff,
    busy_endpoints,
    claim_services,
    die_with_launcher,
    load_profile,
    parse_only,
    resolve_profile_path,
    router_listen,
)
from common.config import ConfigError
from common.runtime import zenoh_error_text
from tests.kit import free_port, wait_for

ROOT = Path(__file__).resolve().parent.parent


class Output:
    """Collects a process's output lines on a thread, with the time each arrived."""

    def __init__(self, proc):
        self.lines: list[str] = []
        self.times: list[float] = []
        self._t = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._t.start()

    def _pump(self, proc):
        for line in proc.stdout:
            self.times.append(time.monotonic())
            self.lines.append(line.rstrip("\n"))

    def has(self, text):
        return any(text in ln for ln in self.lines)

    def count(self, text):
        return sum(text in ln for ln in list(self.lines))

    def when(self, text) -> list[float]:
        """Arrival times of the lines containing ``text``."""
        pairs = zip(list(self.times), list(self.lines), strict=False)  # the pump may add one
        return [t for t, ln in pairs if text in ln]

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
    return subprocess.run(
        [sys.executable, "-m", "ame.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        **kw,
    )


def ame_up(*args) -> subprocess.Popen:
    """``ame up ARGS`` in its own session, stdout and stderr together as text."""
    return subprocess.Popen(
        [sys.executable, "-m", "ame.cli", "up", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def test_up_status_restart_and_clean_stop(tmp_path):
    port = free_port()
    marker = tmp_path / "crashed-once"
    profile = write_profile(tmp_path, port, marker)
    proc = ame_up(str(profile))
    out = Output(proc)
    try:
        wait_for(lambda: out.has("all 3 services up"), timeout_s=40, what=f"ready\n{out}")
        # beta crashes once on purpose: reported with its exit code and restarted
        wait_for(lambda: out.has("beta exited with code 3"), timeout_s=20, what="crash report")
        assert out.has("crashing on purpose")
        wait_for(lambda: out.has("restarting beta (1/5) in 0.5 s"), timeout_s=10, what="restart")

        def status_lists_all():
            r = ame("status", "--robot", "launchtest", "--connect", f"tcp/127.0.0.1:{port}")
            return r.returncode == 0 and all(n in r.stdout for n in ("alpha", "beta", "router"))

        wait_for(status_lists_all, timeout_s=20, what="status listing")
        r = ame(
            "get", "config", "alpha", "--robot", "launchtest", "--connect", f"tcp/127.0.0.1:{port}"
        )
        assert r.returncode == 0 and json.loads(r.stdout)["service"] == "alpha"

        # kill -9 alpha: reported and restarted
        children = psutil.Process(proc.pid).children(recursive=True)
        alpha = [c for c in children if "alpha" in " ".join(c.cmdline())]
        assert alpha
        alpha[0].kill()
        wait_for(lambda: out.has("alpha exited with code -9"), timeout_s=10, what="kill report")
        wait_for(
            lambda: out.has("restarting alpha (1/5) in 0.5 s"), timeout_s=10, what="alpha restart"
        )
        wait_for(status_lists_all, timeout_s=20, what="alpha back")

        pids = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        os.kill(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=20) == 0, str(out)
        assert out.has("all stopped")
        wait_for(
            lambda: (
                not [
                    p
                    for p in pids
                    if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
                ]
            ),
            timeout_s=5,
            what="no orphans",
        )
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _children(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _living(pids) -> list[int]:
    """Those of ``pids`` still running (a zombie has ended; its parent just has not reaped it)."""
    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            pass
    return alive


def test_kill_9_of_up_ends_its_children_and_a_second_up_says_the_first_runs(tmp_path):
    """Before: the router and the services stayed up (parent 1) after kill -9 of ``ame up``,
    and a second ``ame up`` said "all services up" while its own router looped on
    "Address already in use"."""
    port = free_port()
    profile = tmp_path / "one.json5"
    profile.write_text(f"""{{
      robot: "orphantest",
      connect: "tcp/127.0.0.1:{port}",
      router: {{ listen: ["tcp/127.0.0.1:{port}"], prefer_zenohd: false }},
      services: [
        {{ name: "alpha", module: "tests.fixtures.dummy_service", args: ["--name", "alpha"] }},
      ],
    }}""")
    proc = ame_up(str(profile))
    out = Output(proc)
    pids: list[int] = []
    try:
        wait_for(lambda: out.has("all 2 services up"), timeout_s=40, what=f"ready\n{out}")
        pids = [c.pid for c in _children(proc.pid)]
        assert len(pids) == 2, pids  # the router and alpha, each exec'd in place

        second = subprocess.Popen(
            [sys.executable, "-m", "ame.cli", "up", str(profile), "--ready-timeout", "5"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            stdout, stderr = second.communicate(timeout=20)
        finally:  # before the fix it started a router of its own, which stayed behind
            pids += [c.pid for c in _children(second.pid)]
            if second.poll() is None:
                os.killpg(second.pid, signal.SIGKILL)
        assert second.returncode == 2, stdout + stderr
        assert stdout == "" and "Traceback" not in stderr, stderr
        assert stderr.splitlines() == [stderr.strip()], stderr  # one line
        assert (
            f"ame up: router, alpha already run under another `ame up` (pid {proc.pid}) "
            f"for robot 'orphantest' at tcp/127.0.0.1:{port}; stop it first"
        ) in stderr, stderr

        proc.kill()  # kill -9: no handler of the launcher runs
        proc.wait(timeout=10)
        wait_for(lambda: not _living(pids), timeout_s=20, what="the children to end")
        for fd in claim_services(load_profile(profile)):  # its locks went with it
            os.close(fd)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for pid in _living(pids):  # each child is in a process group of its own
            os.killpg(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_child_whose_launcher_is_already_gone_does_not_start():
    """The wrapper execs the service only while its parent is the launcher that started it
    (a launcher killed between the fork and the prctl would otherwise leave it behind)."""
    ran = [sys.executable, "-c", "print('ran')"]
    assert subprocess.run(die_with_launcher(ran), capture_output=True, text=True).stdout == "ran\n"
    gone = die_with_launcher(ran)
    gone[gone.index(str(os.getpid()))] = "1"  # as if the launcher had died: parent is not it
    r = subprocess.run(gone, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout == "", r


def test_record_for_600_s_stopped_by_sigint_ends_at_once_with_a_valid_file(tmp_path):
    """Before: the file was closed, but a non-daemon ``--for`` timer kept the process
    alive for the rest of the 600 s."""
    from mcap.reader import make_reader

    out = tmp_path / "short.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ame.cli", "record", str(out), "--for", "600"]
        + ["--robot", "recordtest", "--connect", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        # the file exists once the recorder is set up, after its signal handlers are
        wait_for(out.is_file, timeout_s=30, what="the recording to start")
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert f"written to {out}" in err, err
        with open(out, "rb") as fh:
            assert make_reader(fh).get_summary() is not None  # finished: footer and summary
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_status_without_a_router_says_so():
    r = ame("status", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0 and "cannot reach Zenoh" in r.stderr
    assert ".rs:" not in r.stderr and "cargo" not in r.stderr, r.stderr  # no Rust source path
    assert "Single(" not in r.stderr, r.stderr


# --------------------------------------------------------------------------- crash loop


def test_backoff_doubles_to_a_cap_gives_up_and_resets_after_a_healthy_minute():
    b = Backoff(max_restarts=9)
    delays = [b.exited(0.1) for _ in range(9)]
    assert delays == [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0, 30.0]
    assert b.exited(0.1) is None and b.streak == 9 and b.total == 9  # given up
    b = Backoff(max_restarts=3)
    assert [b.exited(1.0) for _ in range(3)] == [0.5, 1.0, 2.0]
    assert b.exited(59.0) is None  # up 59 s: still the same crash loop
    b = Backoff(max_restarts=3)
    b.exited(1.0), b.exited(1.0)
    assert b.exited(60.0) == 0.5 and b.streak == 1  # up a minute: a fresh start
    assert b.total == 3  # the restarts still count


def write_crash_profile(tmp_path, port, max_restarts):
    p = tmp_path / "crashy.json5"
    p.write_text(f"""{{
      robot: "backofftest",
      connect: "tcp/127.0.0.1:{port}",
      router: {{ listen: ["tcp/127.0.0.1:{port}"], prefer_zenohd: false }},
      services: [
        {{ name: "alpha", module: "tests.fixtures.dummy_service", args: ["--name", "alpha"],
           restart: true }},
        {{ name: "crashy", module: "tests.fixtures.exit_at_once", restart: true,
           max_restarts: {max_restarts} }},
      ],
    }}""")
    return p


def test_crash_loop_backs_off_gives_up_and_keeps_saying_so(tmp_path):
    """A service that exits at once: restarts 0.5, 1, 2 and 4 s after each exit, then it is
    given up; the others keep running, the log says again what is down, ame status shows
    the restarts and the down service."""
    port = free_port()
    profile = write_crash_profile(tmp_path, port, max_restarts=4)
    proc = ame_up(str(profile), "--remind-every", "1")
    out = Output(proc)
    connect = ("--robot", "backofftest", "--connect", f"tcp/127.0.0.1:{port}")
    try:
        wait_for(lambda: out.has("giving up on it"), timeout_s=60, what=f"give-up\n{out}")
        wait_for(
            lambda: out.has("2 of 3 services up; down for good: crashy"),
            timeout_s=10,
            what="the start-up wait to end without it",
        )
        for k, delay in enumerate((0.5, 1, 2, 4), start=1):
            assert out.has(f"restarting crashy ({k}/4) in {delay:g} s"), str(out)
        # the recorded restart times: each start waited its delay after the exit report
        exits, starts = out.when("crashy exited with code 5"), out.when("started crashy again")
        assert len(exits) == 5 and len(starts) == 4, str(out)
        gaps = [s - e for e, s in zip(exits, starts, strict=False)]
        for gap, delay in zip(gaps, (0.5, 1.0, 2.0, 4.0), strict=True):
            assert delay - 0.05 <= gap <= delay + 3.0, gaps  # loose above: a shared CPU
        assert gaps[3] > gaps[0] + 2.0, gaps  # it really backs off

        def status():
            r = ame("status", *connect)
            return r.returncode == 0 and "crashy" in r.stdout and "alpha" in r.stdout and r

        r = wait_for(status, timeout_s=20, what="ame status")
        row = next(ln for ln in r.stdout.splitlines() if ln.startswith("crashy"))
        assert re.search(r"\b4\s+DOWN since", row), r.stdout
        assert "gave up after 4 restarts in a row (last exit code 5)" in row, r.stdout
        alpha = next(ln for ln in r.stdout.splitlines() if ln.startswith("alpha"))
        assert "DOWN" not in alpha and alpha.split()[-1] == "0", r.stdout
        assert "down: crashy" in r.stdout
        js = json.loads(ame("status", "--json", *connect).stdout)
        assert js["launcher"]["services"]["crashy"]["state"] == "gave_up"
        assert js["launcher"]["services"]["crashy"]["restarts"] == 4
        assert js["launcher"]["services"]["alpha"]["state"] == "running"
        assert js["launcher"]["down"] == ["crashy"] and "alpha" in js
        # the launcher keeps saying it, and keeps the rest running
        n = out.count("still down: crashy")
        wait_for(
            lambda: out.count("still down: crashy") >= n + 2,
            timeout_s=10,
            what="periodic reminders",
        )
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=20) == 1, str(out)  # a service was lost: not a clean run
        assert out.has("all stopped")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


# --------------------------------------------------------------------------- papercuts


def test_only_takes_comma_lists_and_repeats():
    assert parse_only(["sim,saliency", "mapper", "sim"]) == ["sim", "saliency", "mapper"]
    assert parse_only(None) is None
    with pytest.raises(ValueError, match="empty service name"):
        parse_only(["sim,,mapper"])
    prof = load_profile(resolve_profile_path("local"), only=parse_only(["sim, saliency", "mapper"]))
    assert [s.name for s in prof.services] == ["router", "sim", "saliency", "mapper"]
    r = ame("up", "local", "--only", "sim,saliency", "--only", "mapper", "--print-commands")
    assert r.returncode == 0, r.stderr
    assert [json.loads(ln)["name"] for ln in r.stdout.splitlines()] == [
        "router",
        "sim",
        "saliency",
        "mapper",
    ]


def test_only_rejects_names_not_in_the_profile():
    r = ame("up", "local", "--only", "sim,salency,mappr", "--print-commands")
    assert r.returncode == 2 and r.stdout == ""
    assert "salency, mappr not in profile local.json5" in r.stderr, r.stderr
    assert "its services: router, sim, saliency, mapper, memory, haptics, device" in r.stderr


def service(*args):
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=60
    )


def test_services_name_themselves_in_argument_and_config_errors():
    r = service("services.mapper", "--set", "max_rays=-3")
    assert r.returncode == 2 and r.stderr.startswith("mapper: config error: mapper.max_rays"), (
        r.stderr
    )
    assert "__main__" not in r.stderr
    r = service("services.haptics", "--no-such-flag")
    assert (
        r.returncode == 2
        and "haptics: error: unrecognized arguments: --no-such-flag" in r.stderr
        and "__main__" not in r.stderr
    ), r.stderr
    assert r.stderr.startswith("usage: haptics ")


def test_a_service_that_cannot_reach_zenoh_says_so_without_rust_paths():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    r = service(
        "tests.fixtures.dummy_service",
        "--name",
        "lonely",
        "--mode",
        "client",
        "--connect",
        endpoint,
    )
    assert r.returncode == 1, r.stderr
    line = next(ln for ln in r.stderr.splitlines() if "Zenoh" in ln)
    assert (
        f"lonely: Zenoh failed (connect: {endpoint}): Unable to connect to any of "
        f"[{endpoint}]" in line
    ), line
    assert ".rs:" not in r.stderr and "cargo" not in r.stderr, r.stderr


def test_zenoh_error_text_drops_the_source_location():
    raw = (
        "Unable to connect to any of [Single(tcp/127.0.0.1:1)]!  at /root/.cargo/git/"
        "checkouts/zenoh-9c599d5ef3e0480e/cc83980/zenoh/src/net/runtime/orchestrator.rs:447."
    )
    assert zenoh_error_text(RuntimeError(raw)) == "Unable to connect to any of [tcp/127.0.0.1:1]"
    assert zenoh_error_text(RuntimeError("bad key (at src/key_expr.rs:12)")) == "bad key"
    assert zenoh_error_text(RuntimeError("plain message")) == "plain message"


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


def _router_listen(commands: str) -> list[str]:
    router = next(json.loads(ln) for ln in commands.splitlines() if '"router"' in ln)
    cmd = router["command"]
    return [cmd[k + 1] for k, a in enumerate(cmd) if a in ("--listen", "-l")]


def test_the_profiles_router_follows_connect():
    """Before: ``ame up --connect tcp/127.0.0.1:27447`` moved the services, while the
    profile's router stayed on 7447."""
    r = ame("up", "local", "--connect", "tcp/127.0.0.1:27447", "--print-commands")
    assert r.returncode == 0, r.stderr
    assert _router_listen(r.stdout) == ["tcp/127.0.0.1:27447"]
    services = [json.loads(ln)["command"] for ln in r.stdout.splitlines()][1:]
    assert all(c[c.index("--connect") + 1] == "tcp/127.0.0.1:27447" for c in services)
    # the mapping host's router keeps listening on every interface, on the new port
    mapping = resolve_profile_path("deploy/three-hosts/mapping.json5")
    prof = load_profile(mapping, connect="tcp/127.0.0.1:27447")
    assert prof.router_listen == ["tcp/0.0.0.0:27447"] and prof.connect == "tcp/127.0.0.1:27447"
    assert load_profile(mapping).router_listen == ["tcp/0.0.0.0:7447"]  # no --connect


@pytest.mark.parametrize(
    "own,listen,connect,expect",
    [
        (
            "tcp/127.0.0.1:7447",
            ["tcp/127.0.0.1:7447"],
            "tcp/localhost:9000",
            ["tcp/127.0.0.1:9000"],
        ),
        (
            "tls/localhost:7447",
            ["tls/0.0.0.0:7447", "tcp/127.0.0.1:7448"],
            "tls/10.0.0.2:7500",
            ["tls/0.0.0.0:7500", "tcp/127.0.0.1:7448"],
        ),
        (
            "tcp/[::1]:7447",
            ["tcp/[::1]:7447#iface=lo"],
            "tcp/[::1]:8000",
            ["tcp/[::1]:8000#iface=lo"],
        ),
        ("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:7447"], "tls/127.0.0.1:7447", "speaks tcp"),
        ("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:7447"], "tcp/10.0.0.5:7447", "loopback only"),
        ("tcp/127.0.0.1:7447", ["tcp/[::1]:7447"], "tcp/mapper.lan:7000", "loopback only"),
        (
            "tcp/127.0.0.1:7447",
            ["tcp/127.0.0.1:7447"],
            "tcp/127.0.0.2:7000",
            ["tcp/127.0.0.1:7000"],
        ),
        ("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:7000"], "tcp/127.0.0.1:9000", "not listen on its"),
    ],
)
def test_router_listen_moves_to_the_connect_port_or_refuses(own, listen, connect, expect):
    if isinstance(expect, list):
        assert router_listen({"listen": listen}, own, connect, "router") == expect
    else:
        with pytest.raises(ConfigError, match=f"--connect {connect}: .*{expect}"):
            router_listen({"listen": listen}, own, connect, "router")


def test_a_second_claim_of_the_same_services_names_the_first(tmp_path):
    port = free_port()
    profile = load_profile(write_profile(tmp_path, port, tmp_path / "m"))
    fds = claim_services(profile)
    try:
        with pytest.raises(AlreadyRunning) as exc:
            claim_services(profile)
        assert str(exc.value).startswith(
            f"router, alpha, beta already run under another `ame up` (pid {os.getpid()})"
        )
        other = load_profile(write_profile(tmp_path, free_port(), tmp_path / "m"))
        for fd in claim_services(other):  # another endpoint: other services
            os.close(fd)
    finally:
        for fd in fds:
            os.close(fd)
    for fd in claim_services(profile):  # released
        os.close(fd)


def test_up_on_a_port_something_else_holds_says_so(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        r = ame("up", str(write_profile(tmp_path, port, tmp_path / "m")))
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith(f"ame up: tcp/127.0.0.1:{port} is already in use: another"), r
    assert len(r.stderr.splitlines()) == 1, r.stderr


def test_busy_endpoints_finds_a_listener():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        taken = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
        free = f"tcp/127.0.0.1:{free_port()}"
        assert busy_endpoints([taken, free, "tcp/127.0.0.1:0"]) == [taken]


@pytest.mark.parametrize("name", ["local"])
def test_shipped_profiles_resolve(name):
    prof = load_profile(resolve_profile_path(name))
    assert prof.services and all(s.command for s in prof.services)
    for s in prof.services:
        if s.name != "router":
            module = s.command[s.command.index("-m") + 1]
            assert (ROOT / module.replace(".", "/")).is_dir() or (
                ROOT / (module.replace(".", "/") + ".py")
            ).is_file(), module
