"""``ame record`` writes Zenoh traffic to MCAP; ``ame replay`` publishes it again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import msgpack

from common.keys import Keys
from common.schema import Odometry, VelocityCommand
from services.recorder.main import read_messages
from tests.kit import wait_for

ROOT = Path(__file__).resolve().parent.parent
KEYS = Keys("rec")


def odom(seq):
    return Odometry(
        100.0 + seq * 0.005,
        seq,
        (seq * 0.01, 0.0, 0.0),
        (1.0, 0.0, 0.0, 0.0),
        (0.2, 0.0, 0.0),
        (0.0, 0.0, 0.0),
    )


def test_record_then_replay(zenoh_router, zsession, tmp_path):
    out = tmp_path / "run.mcap"
    rec = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ame.cli",
            "record",
            str(out),
            "--robot",
            "rec",
            "--connect",
            zenoh_router,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        s = zsession()
        pub = s.declare_publisher(KEYS.odom)
        wait_for(lambda: pub.matching_status.matching, timeout_s=15, what="recorder subscribed")
        for i in range(50):
            pub.put(odom(i).encode())
        s.put(KEYS.cmd_vel, VelocityCommand(1.0, 0, 0.2, 0.0).encode())

        def written():
            replies = [r for r in s.get(KEYS.config("recorder"), timeout=1.0) if r.ok]
            return replies and msgpack.unpackb(replies[0].ok.payload.to_bytes())["written"] == 51

        wait_for(written, timeout_s=10, what="51 messages written")
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        assert rec.wait(timeout=15) == 0
    msgs = list(read_messages(out))
    odoms = [m for m in msgs if m[0] == KEYS.odom]
    assert len(odoms) == 50 and any(m[0] == KEYS.cmd_vel for m in msgs)
    assert [Odometry.decode(p).seq for _, _, p in odoms] == list(range(50))

    got = []
    sub_session = zsession()
    sub = sub_session.declare_subscriber(KEYS.odom, lambda smp: got.append(smp.payload.to_bytes()))
    rp = subprocess.run(
        [
            sys.executable,
            "-m",
            "ame.cli",
            "replay",
            str(out),
            "--rate",
            "0",
            "--only",
            "odom",
            "--connect",
            zenoh_router,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert rp.returncode == 0, rp.stderr
    assert "50 messages sent" in rp.stderr
    wait_for(lambda: len(got) == 50, what="replayed odometry")
    assert [Odometry.decode(p).seq for p in got] == list(range(50))
    sub.undeclare()


def test_replay_of_missing_file_is_a_clear_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "ame.cli", "replay", str(tmp_path / "x.mcap")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "does not exist" in r.stderr
