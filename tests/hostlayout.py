"""Helpers that run the three-host layout on one machine (tests and bench).

- :func:`make_profiles` rewrites the shipped ``deploy/three-hosts`` profiles (plain or
  ``secure/``) for a test: free endpoints, a test robot id, generated secrets, and
  either the real services or ``tests/fixtures/dummy_service.py`` stand-ins.
- :class:`Up` runs ``ame up PROFILE`` as a process (optionally inside a network
  namespace) and collects its output.
- :class:`NetnsLab` creates three network namespaces joined by veth pairs (10.77.x
  addresses exist only inside them) and removes them again; :func:`netns_reason`
  says why it cannot, if it cannot.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import psutil

from common.config import read_json5
from tests.kit import wait_for

ROOT = Path(__file__).resolve().parent.parent
DEPLOY = ROOT / "deploy" / "three-hosts"
HOSTS = ("mapping", "camera", "haptic")
DUMMY = "tests.fixtures.dummy_service"


def real_services_missing() -> list[str]:
    """Modules or configs the real three-host layout needs that do not exist yet."""
    missing = []
    for host in HOSTS:
        prof = read_json5(DEPLOY / f"{host}.json5")
        for s in prof["services"]:
            mod = ROOT / s["module"].replace(".", "/")
            if not (mod / "node.py").is_file() or not (mod / "__main__.py").is_file():
                missing.append(s["module"])
            if s.get("config") and not (DEPLOY / s["config"]).resolve().is_file():
                missing.append(s["config"])
    return missing


def expected_services(include_router: bool = True) -> set[str]:
    names = {"router"} if include_router else set()
    for host in HOSTS:
        names |= {s["name"] for s in read_json5(DEPLOY / f"{host}.json5")["services"]}
    return names


def make_profiles(
    out: Path,
    robot: str,
    router_listen: list[str],
    connect: dict[str, str],
    secrets: Path | None = None,
    real: bool = False,
    service_args: dict[str, list[str]] | None = None,
) -> dict[str, Path]:
    """One profile per host in ``out``, derived from the shipped ones."""
    src_dir = DEPLOY / "secure" if secrets else DEPLOY
    if real and service_args is None:
        service_args = {
            n: [a for kv in sets for a in ("--set", kv)] for n, sets in LIGHT_SETTINGS.items()
        }
    paths = {}
    for host in HOSTS:
        prof = read_json5(src_dir / f"{host}.json5")
        prof["robot"] = robot
        prof["connect"] = connect[host]
        prof["zenoh_config"] = str(
            secrets / f"{host}-zenoh.json5"
            if secrets
            else (src_dir / prof["zenoh_config"]).resolve()
        )
        if "router" in prof:
            prof["router"]["listen"] = router_listen
            prof["router"]["prefer_zenohd"] = False
            if secrets:
                prof["router"]["zenoh_config"] = str(secrets / "router-zenoh.json5")
        for s in prof["services"]:
            client = "--mode" in s.get("args", [])
            if real:
                if s.get("config"):
                    s["config"] = str((src_dir / s["config"]).resolve())
            else:
                s["module"] = DUMMY
                s.pop("config", None)
                s["args"] = ["--name", s["name"]] + (["--mode", "client"] if client else [])
            s["args"] = s.get("args", []) + (service_args or {}).get(s["name"], [])
        paths[host] = out / f"{host}.json5"
        paths[host].write_text(json.dumps(prof, indent=2))
    return paths


class Up:
    """``ame up PROFILE`` as a process; ``prefix`` runs it elsewhere (``ip netns exec``)."""

    def __init__(
        self,
        profile: Path,
        prefix: list[str] | None = None,
        ready_timeout_s=60,
        extra: list[str] | None = None,
    ):
        self.robot = read_json5(profile).get("robot")  # every service has --robot ROBOT
        cmd = [
            *(prefix or []),
            sys.executable,
            "-m",
            "ame.cli",
            "up",
            str(profile),
            "--ready-timeout",
            str(ready_timeout_s),
            *(extra or []),
        ]
        self.proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def has(self, text: str) -> bool:
        return any(text in ln for ln in list(self.lines))

    def count(self, text: str) -> int:
        return sum(text in ln for ln in list(self.lines))

    def __str__(self):
        return "\n".join(self.lines[-60:])

    def children(self) -> list[psutil.Process]:
        try:
            return psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def child(self, name: str) -> psutil.Process:
        """The service process whose command line names ``name`` (module or --name)."""
        for c in self.children():
            try:
                cmd = c.cmdline()
            except psutil.Error:
                continue
            if (
                f"services.{name}" in cmd
                or (name in cmd and "--name" in cmd)
                or (name == "router" and "ame.router" in cmd)
            ):
                return c
        raise LookupError(f"no {name} process under ame up (pid {self.proc.pid})")

    def stop(self, timeout_s: float = 25.0) -> int | None:
        """SIGINT, wait; kill what is left. Returns the exit code (None if killed)."""
        pids = [c.pid for c in self.children()]
        code = None
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGINT)
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
        for pid in pids + [p.pid for p in self.strays()]:
            try:
                p = psutil.Process(pid)
                if p.status() != psutil.STATUS_ZOMBIE:
                    p.kill()
            except psutil.Error:
                pass
        self._t.join(timeout=2.0)
        return code

    def strays(self) -> list[psutil.Process]:
        """Services of our robot id that outlived their launcher (it crashed, say)."""
        out = []
        for pr in psutil.process_iter(["cmdline"]):
            cmd = pr.info.get("cmdline") or []
            if self.robot and "--robot" in cmd and self.robot in cmd and pr.pid != os.getpid():
                out.append(pr)
        return out

    def kill(self) -> None:
        for c in self.children() + self.strays():
            try:
                c.kill()
            except psutil.Error:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass


def ame_json(*args: str, prefix: list[str] | None = None, timeout_s: float = 30.0):
    """Run ``ame ARGS --json`` (status/get) and parse its output; None on failure, and on
    a call that outlasts ``timeout_s`` (a machine loaded by starting services: the caller
    polls to its own deadline)."""
    try:
        r = subprocess.run(
            [*(prefix or []), sys.executable, "-m", "ame.cli", *args, "--json"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0:
        return None
    try:
        return json.loads(r.stdout)
    except json.JSONDecodeError:
        return None


def wait_services(
    status_args: list[str], want: set[str], timeout_s: float, prefix: list[str] | None = None
) -> dict:
    """Poll ``ame status --json`` until every service in ``want`` answers with its status."""
    last: dict = {}

    def ok():
        nonlocal last
        last = ame_json("status", *status_args, prefix=prefix) or {}
        good = {n for n, st in last.items() if "error" not in st}
        return last if want <= good else None

    try:
        return wait_for(ok, timeout_s, period_s=0.5, what=f"services {sorted(want)}")
    except TimeoutError as exc:
        raise TimeoutError(f"{exc}; last status had {sorted(last)}") from None


# --------------------------------------------------------------------------- namespaces


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


def netns_reason() -> str | None:
    """None when this process may create network namespaces, else why not."""
    if not shutil.which("ip"):
        return "no `ip` command"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"ameprobe{uuid.uuid4().hex[:6]}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"`ip netns add` is not permitted here: {r.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class NetnsLab:
    """Three namespaces: the mapping host joined to camera and haptic by veth pairs.

    mapping 10.77.1.1 <-> camera 10.77.1.2, mapping 10.77.2.1 <-> haptic 10.77.2.2.
    The addresses exist only inside these namespaces; nothing touches the host's
    own interfaces. ``cut``/``restore`` take the haptic host's link down and up.
    """

    ADDR = {
        "mapping-camera": "10.77.1.1",
        "camera": "10.77.1.2",
        "mapping-haptic": "10.77.2.1",
        "haptic": "10.77.2.2",
    }

    def __init__(self):
        tag = uuid.uuid4().hex[:6]
        self.ns = {h: f"ame{h[:3]}{tag}" for h in HOSTS}

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host]]

    def __enter__(self) -> "NetnsLab":
        try:
            for ns in self.ns.values():
                _ip("netns", "add", ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            m = self.ns["mapping"]
            for host, net in (("camera", 1), ("haptic", 2)):
                other = self.ns[host]
                _ip(
                    "-n",
                    m,
                    "link",
                    "add",
                    f"to{host}",
                    "type",
                    "veth",
                    "peer",
                    "name",
                    "tomapping",
                    "netns",
                    other,
                )
                _ip("-n", m, "addr", "add", f"10.77.{net}.1/24", "dev", f"to{host}")
                _ip("-n", other, "addr", "add", f"10.77.{net}.2/24", "dev", "tomapping")
                _ip("-n", m, "link", "set", f"to{host}", "up")
                _ip("-n", other, "link", "set", "tomapping", "up")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def router_address(self, host: str) -> str:
        return self.ADDR[f"mapping-{host}"]

    def cut(self, host: str = "haptic") -> None:
        _ip("-n", self.ns[host], "link", "set", "tomapping", "down")

    def restore(self, host: str = "haptic") -> None:
        _ip("-n", self.ns[host], "link", "set", "tomapping", "up")

    def kill_inside(self) -> None:
        """Kill any process still running in one of our namespaces."""
        for ns in self.ns.values():
            r = _ip("netns", "pids", ns, check=False)
            for pid in r.stdout.split():
                try:
                    psutil.Process(int(pid)).kill()
                except (psutil.Error, ValueError):
                    pass

    def __exit__(self, *_exc) -> None:
        self.kill_inside()
        for ns in self.ns.values():
            _ip("netns", "del", ns, check=False)


# --------------------------------------------------------------------------- one-host pipeline

# Lighter than the shipped defaults so that the whole pipeline fits two shared cores;
# the structure (keys, rates relative to each other, stale thresholds) is unchanged.
LIGHT_SETTINGS = {
    "sim": ["width_px=160", "height_px=120", "camera_rate_hz=5", "odom_rate_hz=100"],
    "haptics": ["rate_hz=250"],
    "device": ["rate_hz=250", "cmd_rate_hz=50", 'sim_script="square"'],  # loops
}


def pipeline_profile(
    out: Path,
    robot: str,
    port: int,
    snapshot: Path | None = None,
    services: tuple[str, ...] | None = None,
    light: bool = True,
    extra: dict[str, list[str]] | None = None,
) -> Path:
    """A one-host profile of the real services (deploy/local.json5) on ``port``."""
    prof = read_json5(ROOT / "deploy" / "local.json5")
    prof["robot"] = robot
    prof["connect"] = f"tcp/127.0.0.1:{port}"
    prof["router"] = {"listen": [prof["connect"]], "prefer_zenohd": False}
    keep = []
    for s in prof["services"]:
        if services and s["name"] not in services:
            continue
        s["config"] = str((ROOT / "deploy" / s["config"]).resolve())
        sets = list(LIGHT_SETTINGS.get(s["name"], []) if light else [])
        if s["name"] == "memory" and snapshot:
            sets += [f'snapshot_path="{snapshot}"', "snapshot_period_s=0.5"]
        sets += (extra or {}).get(s["name"], [])
        s["args"] = s.get("args", []) + [a for kv in sets for a in ("--set", kv)]
        s["max_restarts"] = 10
        keep.append(s)
    prof["services"] = keep
    path = out / "pipeline.json5"
    path.write_text(json.dumps(prof, indent=2))
    return path
