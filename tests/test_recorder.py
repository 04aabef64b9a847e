"""``ame record`` writes Zenoh traffic to MCAP; ``ame replay`` publishes it again."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import msgpack
import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, DataEnd, Footer, Message
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from common.keys import Keys
from common.recording import McapRecorder, Recording, RecordingError, read_messages
from common.schema import Odometry, RgbdFrame, VelocityCommand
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


# --------------------------------------------------------------------------- truncated files


def write_recording(path: Path, n_frames: int = 24) -> None:
    """Several chunks: each 120x160 frame is about 0.3 MB, the writer's chunks 1 MiB."""
    rec = McapRecorder(path, "rec")
    rng = np.random.default_rng(0)
    for i in range(n_frames):
        f = RgbdFrame(
            100.0 + i,
            i,
            160,
            120,
            (80.0, 80.0, 80.0, 60.0),
            rng.integers(0, 256, (120, 160, 3), dtype=np.uint8),
            rng.uniform(0.3, 5.0, (120, 160)).astype(np.float32),
        )
        rec.offer(KEYS.camera_rgbd, f.encode())
        for j in range(4):
            rec.offer(KEYS.odom, odom(i * 4 + j).encode())
    rec.close()


def complete_before(path: Path) -> list[tuple[int, int]]:
    """(end offset, messages so far) after each chunk, from the complete file's own index."""
    out, n = [], 0
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            fh.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(fh))
            n += sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((ci.chunk_start_offset + ci.chunk_length, n))
    return out


def test_a_recording_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path):
    """issue 27.10: a recording without footer (recorder killed) gave a traceback."""
    full = tmp_path / "full.mcap"
    write_recording(full)
    data = full.read_bytes()
    whole = list(read_messages(full))
    ends = complete_before(full)
    assert len(ends) >= 3 and ends[-1][1] == len(whole) == 24 * 5
    cuts = [40 + 200, ends[0][0] - 1, ends[0][0], ends[1][0] + 999, len(data) // 2]
    cuts += [ends[-1][0] + 1, len(data) - 30]  # in the message indexes; in the footer
    for cut in cuts:
        part = tmp_path / f"cut-{cut}.mcap"
        part.write_bytes(data[:cut])
        expected = max([n for end, n in ends if end <= cut], default=0)
        with Recording(part) as rec:
            got = list(read_messages(rec))
            report = rec.report
        assert not report.complete
        assert got == whole[:expected], cut  # the same messages, in the same order
        assert report.messages == expected
        if expected:
            assert report.span_s == pytest.approx((got[-1][1] - got[0][1]) / 1e9)
            assert f"recovered {expected} messages over" in report.describe()
        else:
            assert "recovered no messages" in report.describe()
        assert report.read_bytes <= cut


def test_replay_and_export_of_a_cut_recording_say_what_they_recovered(
    zenoh_router, zsession, tmp_path
):
    full, part = tmp_path / "full.mcap", tmp_path / "part.mcap"
    write_recording(full)
    ends = complete_before(full)
    part.write_bytes(full.read_bytes()[: ends[1][0] + 5000])
    n = ends[1][1]
    got = []
    sub = zsession().declare_subscriber(KEYS.odom, lambda smp: got.append(1))
    rp = subprocess.run(
        [sys.executable, "-m", "ame.cli", "replay", str(part), "--rate", "0"]
        + ["--connect", zenoh_router],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert rp.returncode == 0, rp.stderr
    assert "Traceback" not in rp.stderr
    assert f"recovered {n} messages over" in rp.stderr and "last complete chunk" in rp.stderr
    assert f"{n} messages sent" in rp.stderr
    n_odom = sum(1 for k, _t, _p in read_messages(part) if k == KEYS.odom)
    wait_for(lambda: len(got) == n_odom, what="the recovered odometry replayed")
    sub.undeclare()

    if importlib.util.find_spec("foxglove") is not None:
        r = subprocess.run(
            [sys.executable, "-m", "ame.cli", "export", str(part), str(tmp_path / "f.mcap")],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        assert f"recovered {n} messages over" in r.stderr
        assert f"{n} of {n} messages converted" in r.stderr

    stub = tmp_path / "stub.mcap"
    stub.write_bytes(full.read_bytes()[:12])  # cut inside the header: nothing to read
    r = subprocess.run(
        [sys.executable, "-m", "ame.cli", "replay", str(stub), "--connect", zenoh_router],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr


def test_a_killed_recorder_leaves_what_it_wrote_more_than_a_second_ago(
    zenoh_router, zsession, tmp_path
):
    """The recorder ends its chunk every second, so kill -9 loses at most the last one."""
    out = tmp_path / "killed.mcap"
    rec = subprocess.Popen(
        [sys.executable, "-m", "ame.cli", "record", str(out), "--robot", "rec"]
        + ["--connect", zenoh_router],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        s = zsession()
        pub = s.declare_publisher(KEYS.odom)
        wait_for(lambda: pub.matching_status.matching, timeout_s=15, what="recorder subscribed")
        for i in range(30):
            pub.put(odom(i).encode())

        def on_disk() -> int:
            try:
                return sum(1 for _ in read_messages(out))
            except RecordingError:  # not even the header flushed yet
                return 0

        wait_for(
            lambda: on_disk() == 30,
            timeout_s=15,
            what="all 30 on disk while the recorder still runs",
        )
    finally:
        os.killpg(rec.pid, signal.SIGKILL)
        rec.wait(timeout=15)
    with Recording(out) as r:
        seqs = [Odometry.decode(p).seq for _k, _t, p in read_messages(r)]
        assert not r.report.complete
    assert seqs == list(range(30))


def test_the_recorder_writes_a_data_section_crc_that_the_reader_checks(tmp_path):
    """issue 27.10: the data-section CRC was 0 (= not computed), so nothing checked it."""
    path = tmp_path / "crc.mcap"
    write_recording(path, n_frames=2)
    data = path.read_bytes()
    records = list(StreamReader(str(path), emit_chunks=True).records)
    data_end = next(r for r in records if isinstance(r, DataEnd))
    assert data_end.data_section_crc != 0
    # the CRC covers everything before the DataEnd record (opcode + length + crc = 13 bytes)
    summary_start = next(r for r in records if isinstance(r, Footer)).summary_start
    assert data_end.data_section_crc == zlib.crc32(data[: summary_start - 13])
    with open(path, "rb") as fh:  # the mcap reader with CRC validation on reads it all
        assert sum(1 for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages()) == 10
    # a changed byte outside every chunk (in the metadata) fails the data-section CRC
    at = data.index(b"started_unix_s") + len(b"started_unix_s") + 6
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data[:at] + bytes([data[at] ^ 0x01]) + data[at + 1 :])
    with open(bad, "rb") as fh, pytest.raises(CRCValidationError):
        list(NonSeekingReader(fh, validate_crcs=True).iter_messages())
