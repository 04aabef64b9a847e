"""``ame up [PROFILE]``: start the services a profile lists, watch them, stop them.

A profile is json5::

    {
      robot: "satyrr",
      connect: "tcp/127.0.0.1:7447",       // where every service joins
      router: { listen: ["tcp/127.0.0.1:7447"] },   // optional: start a router first
      services: [
        { name: "sim", module: "services.sim", config: "deploy/config/sim.json5",
          args: [], restart: true, max_restarts: 5 },
      ],
    }

Each service runs as its own process (``subprocess``, never a bare fork after
Zenoh is open), in its own process group so that the launcher alone decides how
it stops. Output lines are prefixed with the service's name. The launcher waits
until every service's liveliness token is up and says so, reports a service that
dies (exit code and its last lines) and restarts it when the profile says so.
Ctrl-C (or SIGTERM, SIGHUP) sends SIGINT to every service, waits, and kills what is left.
Should the launcher die without that (kill -9, a crash), the kernel sends each service
SIGTERM (Linux: ``PR_SET_PDEATHSIG``, see :func:`die_with_launcher`), so nothing is left
running. Before starting anything ``ame up`` says so (exit 2) when another ``ame up`` on
this host runs any of the same services (same robot, endpoint and name: a lock file per
service, :func:`claim_services`) or something else holds its router's listen address.

``--connect`` moves the services, and the profile's router with them
(:func:`router_listen`): its listen endpoints on the profile's port take the new port.

Restarts back off: the first comes 0.5 s after the exit, each further one waits twice
as long, up to 30 s; a service that then stays up for a minute starts again from 0.5 s
(and from 0 in its ``max_restarts`` count). A service restarted ``max_restarts`` times
in a row is left down while the rest keep running, and the launcher says so again
every minute. ``ame status`` shows each service's restarts and what is down: the
launcher answers ``get`` on ``ame/{robot}/config/launcher``.
"""

from __future__ import annotations

import argparse
import collections
import errno
import fcntl
import hashlib
import ipaddress
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from common.args import SECONDS
from common.config import ConfigError, read_json5
from common.keys import Keys, check_robot_id, check_service_name
from common.runtime import client_config, zenoh_error_text
from common.schema import ENCODING

REPO_ROOT = Path(__file__).resolve().parent.parent
PROFILE_DIR = REPO_ROOT / "deploy"
STOP_GRACE_S = 5.0
TAIL_LINES = 20
BACKOFF_FIRST_S = 0.5  # the first restart waits this long after the exit
BACKOFF_MAX_S = 30.0  # doubling up to this
HEALTHY_AFTER_S = 60.0  # up this long: the backoff and the restart streak start again
REMIND_EVERY_S = 60.0  # "still down: ..." while a service is given up
LAUNCHER_NAME = "launcher"  # ame/{robot}/config/launcher: the launcher's own state


@dataclass
class Backoff:
    """When to restart a service that keeps exiting (pure: times are passed in).

    ``exited(ran_s)`` is called when the process ended after running ``ran_s``; it
    returns the delay before the next start, or None once ``max_restarts`` restarts in
    a row were used up. A run of ``healthy_after_s`` or more ends the streak.
    """

    max_restarts: int = 5
    first_s: float = BACKOFF_FIRST_S
    max_s: float = BACKOFF_MAX_S
    healthy_after_s: float = HEALTHY_AFTER_S
    streak: int = 0  # restarts since the service last ran healthy_after_s
    total: int = 0  # restarts since the launcher started

    def exited(self, ran_s: float) -> float | None:
        if ran_s >= self.healthy_after_s:
            self.streak = 0
        if self.streak >= self.max_restarts:
            return None
        delay = min(self.max_s, self.first_s * 2.0**self.streak)
        self.streak += 1
        self.total += 1
        return delay


@dataclass
class ServiceSpec:
    name: str
    command: list[str]
    restart: bool = False
    max_restarts: int = 5
    env: dict = field(default_factory=dict)


@dataclass
class Profile:
    robot: str
    connect: str
    services: list[ServiceSpec]
    path: Path | None = None
    zenoh_config: str | None = None  # the profile's Zenoh file; the launcher's session uses it too
    router_listen: list[str] = field(default_factory=list)  # where the profile's router listens


def resolve_profile_path(name: str | None) -> Path:
    """A profile by path, or by name under deploy/ (``local`` -> deploy/local.json5)."""
    if not name:
        name = "local"
    p = Path(name)
    for cand in (p, PROFILE_DIR / name, PROFILE_DIR / f"{name}.json5"):
        if cand.is_file():
            return cand
    raise ValueError(f"profile {name!r} not found (looked in . and {PROFILE_DIR})")


def _resolve_config(path: str, base: Path) -> str:
    for cand in (Path(path), base / path, REPO_ROOT / path):
        if cand.is_file():
            return str(cand)
    raise ValueError(f"config file {path!r} not found")


def parse_only(values: list[str] | None) -> list[str] | None:
    """``--only a,b --only c`` -> ["a", "b", "c"] (None: no --only given)."""
    if not values:
        return None
    names = [n.strip() for v in values for n in v.split(",")]
    if any(not n for n in names):
        raise ValueError(f"--only: empty service name in {','.join(values)!r}")
    return list(dict.fromkeys(names))


def load_profile(
    path: Path, robot: str | None = None, connect: str | None = None, only: list[str] | None = None
) -> Profile:
    data = read_json5(path)
    unknown = sorted(
        set(data) - {"robot", "connect", "router", "services", "description", "zenoh_config"}
    )
    if unknown:
        raise ValueError(f"profile {path}: unknown key {unknown[0]!r}")
    robot = check_robot_id(robot or data.get("robot", "satyrr"))
    own_connect = _typed(data, "connect", str, "tcp/127.0.0.1:7447", f"profile {path}")
    connect = connect or own_connect
    common_args: list[str] = []
    zenoh_file = None
    if data.get("zenoh_config"):
        zenoh_file = _resolve_config(data["zenoh_config"], path.parent)
        read_json5(zenoh_file)  # a broken file: said now, not by every service in turn
        common_args = ["--zenoh-config", zenoh_file]
    specs: list[ServiceSpec] = []
    router = data.get("router")
    listen: list[str] = []
    if router is not None:
        where = f"profile {path}: router"
        if not isinstance(router, dict):
            raise ConfigError(f"{where}: must be an object (got {router!r})")
        listen = router_listen(router, own_connect, connect, where)
        specs.append(_router_spec(router, listen, path, robot, common_args))
    services = data.get("services", [])
    if not isinstance(services, list):
        raise ValueError(f"profile {path}: services must be a list")
    in_profile = [sp.name for sp in specs]  # the router, when there is one
    for k, s in enumerate(services):
        where = f"profile {path}: services[{k}]"
        name = _service_name(s, where)
        in_profile.append(name)
        if only and name not in only:
            continue
        cmd = [
            sys.executable,
            "-m",
            s["module"],
            "--robot",
            robot,
            "--connect",
            connect,
            *common_args,
        ]
        specs.append(_service_spec(name, s, where, cmd, path))
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"profile {path}: service names repeat: {names}")
    unknown = [n for n in (only or []) if n not in in_profile]
    if unknown:
        raise ValueError(
            f"--only: {', '.join(unknown)} not in profile {path.name} "
            f"(its services: {', '.join(in_profile)})"
        )
    return Profile(robot, connect, specs, path, zenoh_file, listen)


def _router_spec(
    router: dict, listen: list[str], path: Path, robot: str, common_args: list[str]
) -> ServiceSpec:
    """The profile's ``router`` entry: zenohd where it is installed (and preferred), else
    ``python -m ame.router``."""
    where = f"profile {path}: router"
    if shutil.which("zenohd") and _typed(router, "prefer_zenohd", bool, True, where):
        cmd = ["zenohd", "--no-multicast-scouting"]
        for ep in listen:
            cmd += ["-l", ep]
    else:
        cmd = [sys.executable, "-m", "ame.router", "--robot", robot, *common_args]
        if router.get("zenoh_config"):
            cmd += ["--zenoh-config", _resolve_config(router["zenoh_config"], path.parent)]
        for ep in listen:
            cmd += ["--listen", ep]
    return ServiceSpec(
        "router",
        cmd,
        _typed(router, "restart", bool, True, where),
        _max_restarts(router, where),
    )


# --------------------------------------------------------------------------- endpoints

_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z0-9]+)/(?P<host>\[[^\]]*\]|[^:/?#\[]*):(?P<port>\d+)")


def _loopback(host: str) -> bool:
    """127.0.0.0/8, ::1 or localhost: reachable from this host only."""
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: maybe this host's, maybe not


def parse_endpoint(ep: str) -> tuple[str, str, int] | None:
    """``tcp/127.0.0.1:7447`` -> ("tcp", "127.0.0.1", 7447); None for a form without a port."""
    m = _ENDPOINT_RE.match(ep) if isinstance(ep, str) else None
    if m is None:
        return None
    return m["proto"], m["host"].strip("[]"), int(m["port"])


def _with_port(ep: str, port: int) -> str:
    m = _ENDPOINT_RE.match(ep)
    assert m is not None
    return f"{ep[: m.start('port')]}{port}{ep[m.end('port') :]}"


def router_listen(router: dict, own_connect: str, connect: str, where: str) -> list[str]:
    """Where the profile's router listens, once ``--connect`` may have moved its services.

    The router follows them: each listen endpoint on the port of the profile's own
    ``connect`` takes the port of ``--connect`` (its protocol and address stay, so
    ``tcp/0.0.0.0:7447`` becomes ``tcp/0.0.0.0:27447``). Refused, as a ConfigError: a
    ``--connect`` the router could not serve (another protocol; another host while the
    router listens on loopback only; a router not listening on the profile's port).
    """
    listen = router.get("listen")
    if listen is None:
        return [connect]  # no listen of its own: it listens where the services connect
    if not isinstance(listen, list) or not all(parse_endpoint(e) for e in listen) or not listen:
        raise ConfigError(
            f"{where}.listen: must be a list of endpoints like 'tcp/127.0.0.1:7447' "
            f"(got {listen!r})"
        )
    if connect == own_connect:
        return list(listen)
    old, new = parse_endpoint(own_connect), parse_endpoint(connect)
    if old is None or new is None:
        raise ConfigError(f"--connect {connect}: must be an endpoint like tcp/127.0.0.1:7447")
    eps = {e: parse_endpoint(e) or ("", "", 0) for e in listen}  # all parse: checked above
    moved = [
        _with_port(e, new[2]) if (p[0], p[2]) == (old[0], old[2]) else e for e, p in eps.items()
    ]
    refusal = None
    if new[0] != old[0]:
        refusal = f"the profile's router speaks {old[0]} ({', '.join(listen)})"
    elif not any(p[2] == old[2] for p in eps.values()):
        refusal = f"the profile's router does not listen on its port {old[2]} ({', '.join(listen)})"
    elif not _loopback(new[1]) and all(_loopback(p[1]) for p in eps.values()):
        refusal = f"the profile's router listens on loopback only ({', '.join(moved)})"
    if refusal:
        raise ConfigError(
            f"--connect {connect}: {refusal}, so its services could not reach it there; "
            f"use a profile without a router, or edit router.listen"
        )
    return moved


def busy_endpoints(endpoints: list[str]) -> list[str]:
    """Those of ``endpoints`` (where a router is to listen) whose address is already taken
    on this host: another ``ame up`` or router is there."""
    busy = []
    for ep in endpoints:
        parsed = parse_endpoint(ep)
        if parsed is None or parsed[2] == 0:
            continue
        proto, host, port = parsed
        kind = socket.SOCK_DGRAM if proto in ("udp", "quic") else socket.SOCK_STREAM
        if _taken(host, port, kind):
            busy.append(ep)
    return busy


def _taken(host: str, port: int, kind: int) -> bool:
    try:
        infos = socket.getaddrinfo(host or None, port, type=kind, flags=socket.AI_PASSIVE)
    except socket.gaierror:
        return False  # not an address of this host: the router will say so itself
    for family, _type, _proto, _name, addr in infos:
        with socket.socket(family, kind) as sock:
            if kind == socket.SOCK_STREAM:  # like the router's listener: TIME_WAIT is no owner
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind(addr)
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    return True
    return False


# --------------------------------------------------------------------------- one launcher each

LOCK_DIR = Path(tempfile.gettempdir()) / f"ame-up-{os.getuid()}"


class AlreadyRunning(RuntimeError):
    """Another ``ame up`` on this host runs some of the profile's services already."""


def claim_services(profile: Profile) -> list[int]:
    """Lock each service of ``profile`` (robot, endpoint and name) on this host, so that a
    second ``ame up`` for the same services says so instead of starting copies. The kernel
    drops a lock when its holder dies, however it dies. Returns the lock files' descriptors
    (keep them open while the services run); raises :class:`AlreadyRunning` naming the
    services and the other launcher's pid."""
    LOCK_DIR.mkdir(mode=0o700, exist_ok=True)
    fds: list[int] = []
    held: list[str] = []
    owner = "?"
    for spec in profile.services:
        key = hashlib.sha256(f"{profile.robot}\0{profile.connect}\0{spec.name}".encode())
        fd = os.open(LOCK_DIR / f"{key.hexdigest()[:32]}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            held.append(spec.name)
            owner = os.pread(fd, 16, 0).decode(errors="replace").strip() or owner
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        fds.append(fd)
    if held:
        for fd in fds:
            os.close(fd)
        raise AlreadyRunning(
            f"{', '.join(held)} already run under another `ame up` (pid {owner}) for robot "
            f"{profile.robot!r} at {profile.connect}; stop it first"
        )
    return fds


# --------------------------------------------------------------------------- services


def _typed(entry: dict, key: str, kind: type, default, where: str):
    """``entry[key]`` (or ``default``) when it is a ``kind``; else a ConfigError naming it."""
    value = entry.get(key, default)
    if isinstance(value, kind) and not (kind is not bool and isinstance(value, bool)):
        return value
    what = {bool: "true or false", str: "a string", int: "an integer"}[kind]
    raise ConfigError(f"{where}.{key}: must be {what} (got {value!r})")


def _max_restarts(entry: dict, where: str) -> int:
    value = _typed(entry, "max_restarts", int, 5, where)
    if value < 0:
        raise ConfigError(f"{where}.max_restarts: must be an integer >= 0 (got {value!r})")
    return value


def _service_name(s, where: str) -> str:
    """The checked name of one ``services`` entry, after its keys are checked."""
    if not isinstance(s, dict) or "name" not in s or "module" not in s:
        raise ValueError(f"{where}: needs at least name and module")
    extra = sorted(set(s) - {"name", "module", "config", "args", "restart", "max_restarts", "env"})
    if extra:
        raise ValueError(f"{where}: unknown key {extra[0]!r}")
    return check_service_name(s["name"])


def _service_spec(name: str, s: dict, where: str, cmd: list[str], path: Path) -> ServiceSpec:
    """One ``services`` entry as a process to start: ``cmd`` plus its config file and args."""
    if s.get("config"):
        cmd += ["--config", _resolve_config(s["config"], path.parent)]
    args = s.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise ValueError(f"{where}: args must be a list of strings")
    cmd += args
    env = s.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(v, str) for v in env.values()):
        raise ConfigError(
            f'{where}.env: must be an object of strings like {{ MUJOCO_GL: "egl" }} (got {env!r})'
        )
    return ServiceSpec(
        name,
        cmd,
        _typed(s, "restart", bool, False, where),
        _max_restarts(s, where),
        dict(env),
    )


# Run before each service's own program (Linux): ask the kernel to send SIGTERM to the
# process when the launcher dies, however it dies (kill -9 included), then exec the
# service; the request survives the exec. A launcher already gone by then: exit at once.
# (A small program of its own rather than subprocess's preexec_fn, which is unsafe in a
# process with threads, as the launcher's Zenoh session has.) The kernel sends it when
# the *thread* that started the process ends: the launcher starts and restarts every
# service from the one thread that runs :meth:`Launcher.run`.
_DIE_WITH_PARENT = """\
import ctypes, os, signal, sys
ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG
if os.getppid() != int(sys.argv[1]):
    sys.exit(0)
os.execvp(sys.argv[2], sys.argv[2:])
"""


def die_with_launcher(command: list[str]) -> list[str]:
    """``command`` as started by the launcher: on Linux, through :data:`_DIE_WITH_PARENT`."""
    if not sys.platform.startswith("linux"):
        return list(command)
    return [sys.executable, "-I", "-S", "-c", _DIE_WITH_PARENT, str(os.getpid()), *command]


class Child:
    """One service process, its output pump, its recent lines and its restart state."""

    def __init__(self, spec: ServiceSpec, out=sys.stdout):
        self.spec = spec
        self.out = out
        self.tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
        self.proc: subprocess.Popen | None = None
        self.backoff = Backoff(spec.max_restarts)
        self.started_at: float | None = None  # monotonic, of the running process
        self.restart_at: float | None = None  # monotonic: due to start again
        self.down_since: float | None = None  # wall clock, while not running
        self.gave_up = False
        self.last_exit: int | None = None
        self._pump: threading.Thread | None = None

    @property
    def restarts(self) -> int:
        return self.backoff.total

    def start(self) -> int:
        """Starts the process and its output pump; returns its pid."""
        env = dict(os.environ)
        env.setdefault("MUJOCO_GL", "egl")
        env["PYTHONUNBUFFERED"] = "1"
        env.update(self.spec.env)
        self.proc = proc = subprocess.Popen(
            die_with_launcher(self.spec.command),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            cwd=REPO_ROOT,
            env=env,
            text=True,
            bufsize=1,
        )
        self.started_at = time.monotonic()
        self.restart_at = self.down_since = None
        self._pump = threading.Thread(target=self._read, daemon=True, name=f"pump:{self.spec.name}")
        self._pump.start()
        return proc.pid

    def _read(self) -> None:
        assert self.proc and self.proc.stdout
        width = 10
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.tail.append(line)
            self.out.write(f"{self.spec.name:<{width}}| {line}\n")
            self.out.flush()

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def signal(self, sig: int) -> None:
        if self.proc and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout_s: float) -> int | None:
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def join_pump(self) -> None:
        if self._pump:
            self._pump.join(timeout=1.0)

    def state(self, now: float) -> dict:
        """What ``ame status`` shows for this service."""
        if self.proc is not None:
            st = "running"
        elif self.gave_up:
            st = "gave_up"
        elif self.restart_at is not None:
            st = "restarting"
        else:
            st = "exited"
        out = {
            "state": st,
            "restarts": self.restarts,
            "streak": self.backoff.streak,
            "max_restarts": self.spec.max_restarts,
            "restart": self.spec.restart,
            "last_exit": self.last_exit,
            "pid": None if self.proc is None else self.proc.pid,
            "up_s": None
            if self.started_at is None or self.proc is None
            else round(now - self.started_at, 1),
            "down_since": self.down_since,
        }
        if self.restart_at is not None:
            out["restart_in_s"] = round(max(0.0, self.restart_at - now), 2)
        return out


class Launcher:
    def __init__(
        self,
        profile: Profile,
        ready_timeout_s: float = 60.0,
        out=sys.stdout,
        remind_every_s: float = REMIND_EVERY_S,
    ):
        self.profile = profile
        self.children = [Child(s, out) for s in profile.services]
        self.ready_timeout_s = ready_timeout_s
        self.remind_every_s = remind_every_s
        self.out = out
        self.stop = threading.Event()
        self.session: zenoh.Session | None = None
        self.exit_code = 0
        self._next_reminder: float | None = None
        self._lock = threading.Lock()  # children's state vs. the status queryable
        self._queryable: zenoh.Queryable | None = None

    def say(self, msg: str) -> None:
        self.out.write(f"{'ame up':<10}| {msg}\n")
        self.out.flush()

    def alive(self) -> set[str]:
        keys = Keys(self.profile.robot)
        names: set[str] = set()
        if self.session is None:
            raise LauncherError("no Zenoh session yet: start_all() opens it")
        try:
            for reply in self.session.liveliness().get(keys.alive_all, timeout=1.0):
                if reply.ok is not None:
                    names.add(keys.service_of(str(reply.ok.key_expr)))
        except zenoh.ZError:
            pass
        return names

    def wait_started(self, deadline: float, runner: threading.Thread | None = None) -> bool:
        """For a caller beside :meth:`run` (on another thread): True once the launcher's
        session is open and every service of the profile is alive; False when
        ``deadline`` (``time.monotonic()``) passes or ``runner``, the thread running
        :meth:`run`, has ended."""
        want = {s.name for s in self.profile.services}
        while time.monotonic() < deadline:
            if runner is not None and not runner.is_alive():
                return False
            if self.session is not None and want <= self.alive():
                return True
            time.sleep(0.3)
        return False

    def start_all(self) -> None:
        # Processes first, then our own session: nothing is forked after Zenoh opens.
        # (Restarts later spawn with subprocess, which execs at once: safe with Zenoh open.)
        for child in self.children:
            pid = child.start()
            self.say(f"started {child.spec.name} (pid {pid})")
            if child.spec.name == "router":
                time.sleep(0.3)  # give the router a moment to bind before the rest connect
        try:
            self.session = zenoh.open(self._session_config())
        except zenoh.ZError as exc:
            raise LauncherError(
                f"cannot reach Zenoh at {self.profile.connect}: {zenoh_error_text(exc)}"
            ) from None
        keys = Keys(self.profile.robot)
        self._queryable = self.session.declare_queryable(
            keys.config(LAUNCHER_NAME), self._on_status_query
        )

    def status(self) -> dict:
        """The launcher's view: every service's state, restarts and what is down."""
        now = time.monotonic()
        with self._lock:
            services = {c.spec.name: c.state(now) for c in self.children}
        down = sorted(n for n, s in services.items() if s["state"] != "running")
        return {
            "service": LAUNCHER_NAME,
            "robot": self.profile.robot,
            "profile": str(self.profile.path) if self.profile.path else None,
            "services": services,
            "down": down,
        }

    def _on_status_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(
                query.key_expr,
                msgpack.packb(self.status(), use_bin_type=True, default=str),
                encoding=zenoh.Encoding(ENCODING),
            )
        except Exception as exc:  # a status query must never take the launcher down
            try:
                query.reply_err(f"{exc.__class__.__name__}: {exc}")
            except Exception:
                pass

    def _session_config(self) -> zenoh.Config:
        """Our own session: the profile's Zenoh file (TLS, user) under mode and endpoints."""
        mode = "client" if self._router_in_profile() else "peer"
        raw = read_json5(self.profile.zenoh_config) if self.profile.zenoh_config else {}
        conf = client_config(self.profile.connect, mode=mode, raw=raw)
        if mode == "client":  # keep retrying while our router binds (TLS takes a moment)
            conf.insert_json5("connect/timeout_ms", "20000")
        return conf

    def _router_in_profile(self) -> bool:
        return any(c.spec.name == "router" for c in self.children)

    def wait_ready(self) -> bool:
        want = {c.spec.name for c in self.children}
        deadline = time.monotonic() + self.ready_timeout_s
        seen: set[str] = set()
        while not self.stop.is_set() and time.monotonic() < deadline:
            self.check_children()
            seen = self.alive() & want
            if seen == want:
                self.say(f"all {len(want)} services up: {', '.join(sorted(want))}")
                return True
            lost = {c.spec.name for c in self.down()}
            if lost and seen | lost == want:  # no use waiting for those
                self.say(
                    f"{len(seen)} of {len(want)} services up; down for good: "
                    f"{', '.join(sorted(lost))}"
                )
                return False
            self.stop.wait(0.2)
        if not self.stop.is_set():
            self.say(
                f"not every service came up within {self.ready_timeout_s:.0f} s; "
                f"missing: {', '.join(sorted(want - seen))}"
            )
        return False

    def check_children(self) -> None:
        now = time.monotonic()
        for child in self.children:
            if child.proc is None:
                if (
                    child.restart_at is not None
                    and now >= child.restart_at
                    and not self.stop.is_set()
                ):
                    with self._lock:
                        pid = child.start()
                    self.say(
                        f"started {child.spec.name} again (pid {pid}; "
                        f"restart {child.backoff.streak}/{child.spec.max_restarts})"
                    )
                continue
            code = child.poll()
            if code is None:
                continue
            self._on_exit(child, code, now)
        self._remind(now)

    def _on_exit(self, child: Child, code: int, now: float) -> None:
        child.join_pump()
        tail = "\n    ".join(list(child.tail)[-10:]) or "(no output)"
        self.say(f"{child.spec.name} exited with code {code}; its last lines:\n    {tail}")
        ran_s = now - (child.started_at or now)
        with self._lock:
            child.proc, child.last_exit, child.down_since = None, code, time.time()
            delay = child.backoff.exited(ran_s) if child.spec.restart else None
            if delay is not None:
                child.restart_at = now + delay
            elif child.spec.restart:
                child.gave_up = True
        if delay is not None:
            self.say(
                f"restarting {child.spec.name} ({child.backoff.streak}/"
                f"{child.spec.max_restarts}) in {delay:g} s"
            )
            return
        if child.spec.restart:
            self.say(
                f"{child.spec.name} restarted {child.backoff.streak} times in a row; "
                f"giving up on it, the other services keep running"
            )
        self.exit_code = 1
        if self._next_reminder is None:
            self._next_reminder = now + self.remind_every_s

    def down(self) -> list[Child]:
        """Services that will not come back by themselves (given up, or no restart)."""
        return [c for c in self.children if c.proc is None and c.restart_at is None]

    def _remind(self, now: float) -> None:
        if self._next_reminder is None or now < self._next_reminder:
            return
        down = self.down()
        if not down or len(down) == len(self.children):
            self._next_reminder = None
            return
        parts = [
            f"{c.spec.name} (down since {_clock(c.down_since)}, exit code {c.last_exit}, "
            f"{c.restarts} restarts)"
            for c in down
        ]
        self.say(f"still down: {'; '.join(parts)}")
        self._next_reminder = now + self.remind_every_s

    def run(self, duration_s: float | None = None) -> int:
        try:
            self.start_all()
        except LauncherError as exc:
            self.say(str(exc))
            self.shutdown()
            return 1
        try:
            self.wait_ready()
            end = None if duration_s is None else time.monotonic() + duration_s
            while not self.stop.is_set():
                if end is not None and time.monotonic() >= end:
                    break
                self.check_children()
                if len(self.down()) == len(self.children):
                    self.say("every service has exited")
                    break
                self.stop.wait(0.2)
        finally:
            self.shutdown()
        return self.exit_code

    def shutdown(self) -> None:
        self.say("stopping")
        for child in self.children:
            child.restart_at = None  # nothing starts again while we stop
        # Services first, the router last, so their sessions close cleanly.
        order = sorted(self.children, key=lambda c: c.spec.name == "router")
        for group in (
            [c for c in order if c.spec.name != "router"],
            [c for c in order if c.spec.name == "router"],
        ):
            for child in group:
                child.signal(signal.SIGINT)
            deadline = time.monotonic() + STOP_GRACE_S
            for child in group:
                code = child.wait(max(0.0, deadline - time.monotonic()))
                if code is None and child.proc is not None:
                    self.say(f"{child.spec.name} did not stop in {STOP_GRACE_S} s; killing it")
                    child.signal(signal.SIGKILL)
                    child.wait(2.0)
                    self.exit_code = 1
                elif code not in (None, 0):
                    self.say(f"{child.spec.name} stopped with exit code {code}")
                child.join_pump()
        if self.session is not None:
            if self._queryable is not None:
                self._queryable.undeclare()
                self._queryable = None
            self.session.close()
            self.session = None
        self.say("all stopped")


def _clock(wall: float | None) -> str:
    return "?" if wall is None else time.strftime("%H:%M:%S", time.localtime(wall))


class LauncherError(RuntimeError):
    """The launcher cannot do its job (its own Zenoh session does not open)."""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ame up", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "profile",
        nargs="?",
        default="local",
        help="profile name under deploy/ or a path (default: local)",
    )
    parser.add_argument("--robot", help="override the profile's robot id")
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="where the services connect, instead of the profile's endpoint; the profile's "
        "own router, if it has one, moves to this port (docs/deploy.md)",
    )
    parser.add_argument(
        "--only",
        action="append",
        metavar="NAME[,NAME...]",
        help="start only these services (comma list, or repeat the flag); "
        "the profile's router always starts",
    )
    parser.add_argument(
        "--for", dest="duration_s", type=SECONDS, help="stop by itself after this many seconds"
    )
    parser.add_argument(
        "--ready-timeout",
        type=SECONDS,
        default=60.0,
        help="seconds to wait for every liveliness token (default 60)",
    )
    parser.add_argument(
        "--remind-every",
        type=SECONDS,
        default=REMIND_EVERY_S,
        metavar="S",
        help=f"while a service is given up, say so every S seconds (default {REMIND_EVERY_S:g})",
    )
    parser.add_argument(
        "--print-commands", action="store_true", help="print the commands that would run, and exit"
    )
    args = parser.parse_args(argv)
    try:
        profile = load_profile(
            resolve_profile_path(args.profile), args.robot, args.connect, parse_only(args.only)
        )
    except ValueError as exc:
        parser.exit(2, f"ame up: {exc}\n")
    if args.print_commands:
        for s in profile.services:
            print(json.dumps({"name": s.name, "command": s.command, "restart": s.restart}))
        return 0
    try:
        locks = claim_services(profile)  # held until this process ends
    except AlreadyRunning as exc:
        parser.exit(2, f"ame up: {exc}\n")
    busy = busy_endpoints(profile.router_listen)
    if busy:
        parser.exit(
            2,
            f"ame up: {', '.join(busy)} is already in use: another `ame up` or router runs "
            f"there (`ame status --connect {busy[0]}` shows it); stop it, or move this one "
            f"with --connect\n",
        )
    launcher = Launcher(profile, args.ready_timeout, remind_every_s=args.remind_every)

    def on_signal(signum, _frame):
        launcher.stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: its terminal closed
        signal.signal(sig, on_signal)
    try:
        return launcher.run(args.duration_s)
    finally:
        for fd in locks:
            os.close(fd)


if __name__ == "__main__":
    raise SystemExit(main())
