"""The test kit (tests and benchmarks only): routers, polling, in-thread nodes, processes.

Tests use real Zenoh sessions on loopback with multicast off, and poll until a
deadline instead of sleeping a fixed time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import zenoh

from common.config import RuntimeConfig
from common.runtime import client_config, free_port, zenoh_config

__all__ = [  # client_config and free_port are common.runtime's; tests find them here too
    "Collector",
    "Putter",
    "ServiceThread",
    "client_config",
    "free_port",
    "interrupt",
    "router_config",
    "runtime_for",
    "service_process",
    "start_service_thread",
    "wait_for",
]


def wait_for(
    predicate: Callable[[], object],
    timeout_s: float = 5.0,
    period_s: float = 0.02,
    what: str = "condition",
):
    """Poll ``predicate`` until it returns something truthy; raise on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(period_s)


class Collector:
    """Decodes every message of type ``cls`` on ``key`` into ``msgs`` (from the
    subscriber's thread); the accessors copy under the lock."""

    def __init__(self, session, key: str, cls):
        self.msgs: list = []
        self._cls, self._lock = cls, threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        msg = self._cls.decode(sample.payload.to_bytes())
        with self._lock:
            self.msgs.append(msg)

    def all(self) -> list:
        with self._lock:
            return list(self.msgs)

    def seqs(self) -> list[int]:
        with self._lock:
            return [m.seq for m in self.msgs]

    def by_seq(self) -> dict:
        with self._lock:
            return {m.seq: m for m in self.msgs}


class Putter:
    """A session whose ``put`` goes through a declared publisher (congestion control
    BLOCK) and first waits until a subscriber matches, so no message is lost to route
    propagation or to a congested queue."""

    def __init__(self, session):
        self._s = session
        self._pubs = {}

    def put(self, key, payload):
        pub = self._pubs.get(key)
        if pub is None:
            # BLOCK: under load a DROP publisher may shed a large payload, and a test that
            # counts what it sent would then wait for a message that never left
            pub = self._pubs[key] = self._s.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
            wait_for(lambda: pub.matching_status.matching, 10.0, what=f"a subscriber on {key}")
        pub.put(payload)

    def __getattr__(self, name):
        return getattr(self._s, name)


REPO_ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def service_process(module: str, *args: str):
    """``python -m module args`` in its own process group; killed at exit if still running."""
    proc = subprocess.Popen(
        [sys.executable, "-m", module, *args],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def interrupt(proc: subprocess.Popen, timeout_s: float = 5.0) -> int:
    """SIGINT to the process group, as Ctrl-C would; returns the exit code."""
    os.killpg(proc.pid, signal.SIGINT)
    return proc.wait(timeout=timeout_s)


def router_config(endpoint: str) -> zenoh.Config:
    """A test router listening on ``endpoint`` (made by the one builder, zenoh_config)."""
    return zenoh_config(RuntimeConfig(mode="router", connect=[], listen=[endpoint]))


def runtime_for(endpoint: str, robot: str = "satyrr", mode: str = "peer") -> RuntimeConfig:
    """A RuntimeConfig that joins the test router at ``endpoint``."""
    return RuntimeConfig(
        robot=robot,
        mode=mode,
        connect=[endpoint],
        listen=["tcp/127.0.0.1:0"] if mode == "peer" else [],
    )


class ServiceThread:
    """Runs a Service in a background thread of this process (for tests)."""

    def __init__(self, node):
        self.node = node
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"svc:{node.name}")

    def _run(self):
        try:
            self.node.start()
        except BaseException as exc:  # surfaced by start()
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self.node.stop_event.wait()

    def start(self, timeout_s: float = 10.0) -> "ServiceThread":
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"{self.node.name} did not start in {timeout_s} s")
        if self._error:
            raise self._error
        return self

    def stop(self) -> None:
        self.node.stop_event.set()
        self._thread.join(timeout=5.0)
        self.node.close()


def start_service_thread(
    node_cls, cfg, endpoint: str, robot: str = "satyrr", **kwargs
) -> ServiceThread:
    """Build ``node_cls(cfg, runtime, **kwargs)`` joined to ``endpoint`` and start it."""
    node = node_cls(cfg, runtime_for(endpoint, robot), **kwargs)
    return ServiceThread(node).start()
