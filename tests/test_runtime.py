"""The service runtime through real Zenoh sessions on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest

from common.config import EmptyConfig
from common.keys import Keys, KeySpec
from common.runtime import Service
from common.schema import ENCODING, HapticForce, VelocityCommand
from tests.kit import start_service_thread, wait_for

ROOT = Path(__file__).resolve().parent.parent
KEYS = Keys("satyrr")
SLOW = KeySpec("probe/slow", VelocityCommand, frame_stream=True)  # a newest-only key


class Probe(Service):
    name = "probe"

    def __init__(self, cfg, runtime, handler_delay_s: float = 0.0):
        super().__init__(cfg, runtime)
        self.got: list[VelocityCommand] = []
        self.latest: list[VelocityCommand] = []
        self.delay = handler_delay_s

    def setup(self):
        self.subscribe(KEYS.cmd_vel, self.on_cmd)
        self.subscribe(SLOW, self.on_slow)
        self.queryable(KEYS.prefix + "/probe/q", self.on_query)

    def on_cmd(self, msg, _sample):
        if msg.linear < 0:
            raise RuntimeError("negative speed is a handler bug in this probe")
        self.got.append(msg)

    def on_slow(self, msg, _sample):
        time.sleep(self.delay)
        self.latest.append(msg)

    def on_query(self, query):
        if query.parameters.get("fail"):
            raise ValueError("asked to fail")
        query.reply(query.key_expr, b"fine")


def cmd(seq, linear=0.1):
    return VelocityCommand(time.time(), seq, linear, 0.0).encode()


def config_reply(session, service="probe"):
    replies = [r for r in session.get(KEYS.config(service), timeout=2.0) if r.ok is not None]
    return msgpack.unpackb(replies[0].ok.payload.to_bytes(), raw=False) if replies else None


def test_bad_payloads_are_counted_and_service_keeps_running(zenoh_router, zsession):
    h = start_service_thread(Probe, EmptyConfig(), zenoh_router)
    try:
        s = zsession()
        wait_for(lambda: config_reply(s), what="probe config")
        for payload in (b"junk", b"\x81\xa1v\x02", cmd(1, -1.0), cmd(2)):
            s.put(KEYS.cmd_vel, payload)
        wait_for(lambda: len(h.node.got) == 1, what="the good command")
        st = wait_for(
            lambda: (
                (c := config_reply(s))
                and c["counters"]["inputs"][KEYS.cmd_vel]["received"] == 4
                and c
            )
        )
        entry = st["counters"]["inputs"][KEYS.cmd_vel]
        assert entry["decode_errors"] == 2 and entry["handler_errors"] == 1
        assert st["config"] == {"service": {}} and st["service"] == "probe"
        assert h.node.got[0].seq == 2
    finally:
        h.stop()


def test_latest_subscriber_drops_stale(zenoh_router, zsession):
    h = start_service_thread(Probe, EmptyConfig(), zenoh_router, handler_delay_s=0.05)
    try:
        s = zsession()
        wait_for(lambda: config_reply(s), what="probe config")
        pub = s.declare_publisher(KEYS.of(SLOW))
        for i in range(200):
            pub.put(cmd(i))
        wait_for(lambda: h.node.latest and h.node.latest[-1].seq == 199, what="newest message")
        assert len(h.node.latest) < 100
        st = config_reply(s)
        assert st["counters"]["inputs"][KEYS.of(SLOW)]["dropped_stale"] > 0
    finally:
        h.stop()


def test_config_json_and_query_errors(zenoh_router, zsession):
    h = start_service_thread(Probe, EmptyConfig(), zenoh_router)
    try:
        s = zsession()
        wait_for(lambda: config_reply(s), what="probe config")
        replies = list(s.get(KEYS.config("probe") + "?format=json", timeout=2.0))
        body = json.loads(replies[0].ok.payload.to_bytes())
        assert body["robot"] == "satyrr"
        ok = list(s.get(KEYS.prefix + "/probe/q", timeout=2.0))
        assert ok[0].ok.payload.to_bytes() == b"fine"
        err = list(s.get(KEYS.prefix + "/probe/q?fail=1", timeout=2.0))
        assert err[0].err is not None and "asked to fail" in err[0].err.payload.to_string()
    finally:
        h.stop()


def test_liveliness_token_follows_the_service(zenoh_router, zsession):
    s = zsession()
    events = []
    sub = s.liveliness().declare_subscriber(
        KEYS.alive_all, lambda smp: events.append(str(smp.kind))
    )
    h = start_service_thread(Probe, EmptyConfig(), zenoh_router)
    wait_for(lambda: any("PUT" in e for e in events), what="token PUT")
    h.stop()
    wait_for(lambda: any("DELETE" in e for e in events), what="token DELETE")
    sub.undeclare()


def _start(endpoint, *extra):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tests.fixtures.dummy_service",
            "--connect",
            endpoint,
            "--name",
            "dummy",
            *extra,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_process_stops_cleanly_on_signal(zenoh_router, zsession, sig):
    proc = _start(zenoh_router)
    try:
        s = zsession()
        wait_for(
            lambda: list(s.liveliness().get(KEYS.alive("dummy"), timeout=1.0)),
            timeout_s=15,
            what="dummy token",
        )
        t0 = time.monotonic()
        os.killpg(proc.pid, sig)
        code = proc.wait(timeout=5)
        elapsed = time.monotonic() - t0
        out = proc.stdout.read().decode()
        assert code == 0, out
        assert elapsed < 2.0, f"took {elapsed:.2f} s to stop"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_bad_config_exits_with_clear_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ service: { nope: 1 } }")
    proc = subprocess.run(
        [sys.executable, "-m", "tests.fixtures.dummy_service", "--config", str(bad)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert "service.nope: unknown field" in proc.stderr


def test_publishers_use_the_msgpack_encoding(zenoh_router, zsession):
    class Talker(Service):
        name = "talker"

        def setup(self):
            self.pub = self.publisher(KEYS.haptics_force)
            self.every(0.01, lambda: self.pub.publish(mode="gpf", force=(0.0, 0.0)))

    s = zsession()
    seen = []
    lock = threading.Lock()

    def on(sample):
        with lock:
            seen.append(str(sample.encoding))

    sub = s.declare_subscriber(KEYS.haptics_force, on)
    h = start_service_thread(Talker, EmptyConfig(), zenoh_router)
    try:
        wait_for(lambda: seen, what="a haptic sample")
        assert seen[0] == f"{ENCODING};{HapticForce.SCHEMA}"  # the schema is the type's
    finally:
        h.stop()
        sub.undeclare()
