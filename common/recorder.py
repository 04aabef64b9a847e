"""``ame record`` and ``ame replay``: Zenoh traffic to and from MCAP files.

Each Zenoh key becomes one MCAP channel (topic = the key) with message encoding
``msgpack``, a registered MCAP encoding, and no schema (msgpack is
self-describing; the ``type`` field names the AME message). ``log_time`` is when
the recorder received the sample; ``publish_time`` is the payload's own
``stamp`` where it has one. The file keeps the exact bytes, so a replay
publishes what the services published.

Replay keeps the recorded spacing (``--rate 1``), scales it (``--rate 4``), or
sends as fast as it can (``--rate 0``). ``--only camera/rgbd --only odom``
replays just the sensors, so saliency, mapper and memory can be rerun on the
recorded input.

``ame record --foxglove`` writes Foxglove's schemas instead (images, grids,
transforms, arrows; services/foxglove/recording.py, needs ``ame[foxglove]``):
such a file opens in Foxglove as pictures but is not for ``ame replay``;
``ame export`` converts a msgpack recording afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import msgpack
import zenoh
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common.cli import RATE, SECONDS
from common.config import EmptyConfig
from common.runtime import (
    Service,
    add_runtime_args,
    install_stop_signals,
    parse_service_args,
    setup_logging,
)
from common.schema import ENCODING
from common.tools import open_client

if TYPE_CHECKING:
    from services.foxglove.mount import MountWatcher

PROFILE = "ame"
MESSAGE_ENCODING = "msgpack"
MOUNT_METADATA = "mapper"  # {"base_T_camera": JSON list of 16}: the mapper's, when it ran


def _stamp_ns(payload: bytes, fallback_ns: int) -> int:
    try:
        d = msgpack.unpackb(payload, raw=False)
        stamp = d.get("stamp") if isinstance(d, dict) else None
        if isinstance(stamp, (int, float)) and 0 <= stamp < 1e11:
            return int(stamp * 1e9)
    except Exception:
        pass
    return fallback_ns


class QueuedRecorder:
    """Takes samples from the Zenoh callback thread and writes them on its own thread.

    Subclasses implement ``_write(key, payload, log_ns)``, ``_finish()`` and ``n_channels``,
    and may implement ``_flush()``, called at most every ``flush_period_s`` while there is
    something new; the queue is bounded, a full queue drops (and counts) rather than stall
    Zenoh.
    """

    flush_period_s = 1.0

    def __init__(self):
        self._queue: queue.Queue = queue.Queue(maxsize=10_000)
        self.written = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._drain, daemon=True, name="mcap-writer")
        self._thread.start()

    @property
    def n_channels(self) -> int:
        """How many channels the file has so far."""
        raise NotImplementedError

    def offer(self, key: str, payload: bytes) -> None:
        try:
            self._queue.put_nowait((key, payload, time.time_ns()))
        except queue.Full:
            self.dropped += 1

    def offer_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (written in turn with the messages, on the writer thread)."""
        self._queue.put((None, name, data))

    def _drain(self) -> None:
        last_flush, dirty = time.monotonic(), False
        while True:
            try:
                item = self._queue.get(timeout=self.flush_period_s)
            except queue.Empty:
                item = ()
            if item is None:
                return
            if item and item[0] is None:
                self._write_metadata(item[1], item[2])
                dirty = True
            elif item:
                self._write(*item)
                dirty = True
            now = time.monotonic()
            if dirty and now - last_flush >= self.flush_period_s:
                self._flush()
                last_flush, dirty = now, False

    def _write(self, key: str, payload: bytes, log_ns: int) -> None:
        raise NotImplementedError

    def _flush(self) -> None:
        """Put what was written so far on disk (a killed recorder loses at most that)."""

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=30)
        self._finish()


class McapRecorder(QueuedRecorder):
    """Writes samples to an MCAP file as they came (msgpack), off the Zenoh callback thread."""

    def __init__(self, path: Path, robot: str):
        self.path = path
        self._fh = open(path, "wb")
        # enable_data_crcs: the mcap writer's own data-section CRC (DataEnd), which it
        # leaves at 0 (= not computed) unless asked
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile=PROFILE, library="ame-recorder")
        self._writer.add_metadata("ame", {"robot": robot, "started_unix_s": f"{time.time():.3f}"})
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        super().__init__()

    @property
    def n_channels(self) -> int:
        return len(self._channels)

    def _write(self, key: str, payload: bytes, log_ns: int) -> None:
        ch = self._channels.get(key)
        if ch is None:
            ch = self._writer.register_channel(
                key, MESSAGE_ENCODING, 0, {"zenoh_encoding": ENCODING}
            )
            self._channels[key] = ch
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        self._writer.add_message(ch, log_ns, payload, _stamp_ns(payload, log_ns), seq)
        self.written += 1

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def _flush(self) -> None:
        # ends the chunk in progress: a recorder killed after this loses nothing before it
        self._writer.flush()

    def _finish(self) -> None:
        self._writer.finish()
        self._fh.close()


# --------------------------------------------------------------------------- reading


class RecordingError(ValueError):
    """The file is not an MCAP recording, or not one any of which can be read."""


@dataclass
class ReadReport:
    """How much of a recording was read; for a truncated one, what was recovered."""

    complete: bool  # footer and summary read: the recorder closed the file
    size_bytes: int
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    read_bytes: int = 0  # up to the end of the last complete record (truncated files)
    stopped: str = ""  # why reading stopped before the end of the file

    def count(self, log_ns: int) -> None:
        self.messages += 1
        self.first_ns = log_ns if self.first_ns is None else min(self.first_ns, log_ns)
        self.last_ns = log_ns if self.last_ns is None else max(self.last_ns, log_ns)

    @property
    def span_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) / 1e9

    def describe(self) -> str:
        """One sentence: what a truncated file gave (empty for a complete one)."""
        if self.complete:
            return ""
        if self.first_ns is None or self.last_ns is None:
            got = "recovered no messages (no chunk was complete)"
        else:
            got = (
                f"recovered {self.messages} messages over {self.span_s:.1f} s "
                f"(log times {_utc(self.first_ns)} to {_utc(self.last_ns)} UTC)"
            )
        lost = self.size_bytes - self.read_bytes
        end = (
            f"the last {lost} bytes could not be read ({self.stopped})"
            if lost
            else "the file ends before its footer"
        )
        return (
            f"incomplete recording (no footer: the recorder did not close it); {got}, "
            f"up to its last complete chunk; {end}"
        )


def _utc(ns: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ns // 1_000_000_000)) + (
        f".{ns % 1_000_000_000 // 1_000_000:03d}"
    )


class Recording:
    """An MCAP recording opened for reading, whole or truncated.

    A file the recorder closed is read through its index (``mcap``'s seeking reader, in
    log-time order). A file without a footer (the recorder was killed, the disk filled)
    is read with ``mcap``'s own streaming reader, record by record, CRCs checked, up to
    the last chunk that is complete; ``report`` says how much that gave. Its messages
    come chunk by chunk, each chunk in log-time order (the recorder writes in arrival
    order, so that is log-time order too).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        try:
            self._fh = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: {exc.strerror or exc}") from None
        try:
            self.header = make_reader(self._fh).get_header()
        except Exception as exc:
            self._fh.close()
            raise RecordingError(f"{self.path} is not an MCAP file ({_why(exc)})") from None
        size = os.fstat(self._fh.fileno()).st_size
        self._fh.seek(0)
        self._seeking = make_reader(self._fh)
        try:
            self.summary = self._seeking.get_summary()
            complete = True
        except Exception:  # no footer, or a footer cut short: read it as a stream
            self.summary, complete = None, False
        self.report = ReadReport(complete=complete, size_bytes=size)

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def close(self) -> None:
        self._fh.close()

    def metadata(self) -> dict[str, dict[str, str]]:
        if self.report.complete:
            return {m.name: dict(m.metadata) for m in self._seeking.iter_metadata()}
        out = {}
        for batch in self._stream_records(open_chunks=False):  # metadata is outside chunks
            if isinstance(batch[0], Metadata):
                out[batch[0].name] = dict(batch[0].metadata)
        return out

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Every message that can be read, counted in ``report``."""
        if self.report.complete:
            for _schema, channel, message in self._seeking.iter_messages(log_time_order=True):
                self.report.count(message.log_time)
                yield channel, message
            return
        channels: dict[int, Channel] = {}
        for batch in self._stream_records(recover=True):
            found = []
            for r in batch:
                if isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message) and r.channel_id in channels:
                    found.append(r)
            for m in sorted(found, key=lambda m: m.log_time):
                self.report.count(m.log_time)
                yield channels[m.channel_id], m

    def _stream_records(self, recover: bool = False, open_chunks: bool = True) -> Iterator[list]:
        """Top-level records in file order, a chunk as the list of its records (checked
        whole, CRC included, before any of it is handed out; ``open_chunks=False`` skips
        them). With ``recover``, notes in ``report`` where and why reading stopped."""
        self._fh.seek(0)
        records = StreamReader(self._fh, emit_chunks=True, validate_crcs=True).records
        while True:
            try:
                record = next(records)
                if not isinstance(record, Chunk):
                    batch = [record]
                elif open_chunks:
                    batch = breakup_chunk(record, validate_crc=True)
                else:
                    batch = []
            except StopIteration:
                return
            except Exception as exc:  # whatever a cut or damaged record raises
                if recover:
                    self.report.stopped = _why(exc)
                return
            if recover:
                self.report.read_bytes = self._fh.tell()
            if batch:
                yield batch


def _why(exc: Exception) -> str:
    if isinstance(exc, EndOfFile):
        return "the file ends inside a record"
    if isinstance(exc, CRCValidationError):
        return f"a record fails its CRC: {exc}"
    return f"{exc.__class__.__name__}: {exc}" if str(exc) else exc.__class__.__name__


def _matches(topic: str, only: list[str] | None) -> bool:
    return not only or any(topic.endswith("/" + o) or topic == o for o in only)


def read_messages(recording: Path | Recording, only: list[str] | None = None):
    """(key, log_time_ns, payload) in log-time order; a truncated file up to its last
    complete chunk (see :class:`Recording`)."""
    rec = recording if isinstance(recording, Recording) else Recording(recording)
    try:
        for channel, message in rec.messages():
            if _matches(channel.topic, only):
                yield channel.topic, message.log_time, message.data
    finally:
        if rec is not recording:
            rec.close()


def replay(
    session: zenoh.Session,
    path: Path | Recording,
    rate: float = 1.0,
    only=None,
    robot: str | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Publish a recording again (a truncated one up to its last complete chunk); returns
    how many samples were sent."""
    stop = stop or threading.Event()
    pubs: dict[str, zenoh.Publisher] = {}
    t0_wall = time.monotonic()
    t0_log = None
    sent = 0
    for key, log_ns, payload in read_messages(path, only):
        if stop.is_set():
            break
        if robot:
            parts = key.split("/")
            if len(parts) > 2 and parts[0] == "ame":
                parts[1] = robot
                key = "/".join(parts)
        if t0_log is None:
            t0_log = log_ns
        if rate > 0:
            due = t0_wall + (log_ns - t0_log) / 1e9 / rate
            delay = due - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
        pub = pubs.get(key)
        if pub is None:
            pub = session.declare_publisher(
                key,
                encoding=zenoh.Encoding(ENCODING),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            pubs[key] = pub
        pub.put(payload)
        sent += 1
    for pub in pubs.values():
        pub.undeclare()
    return sent


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return stop


class RecorderNode(Service):
    """Records every key under ame/{robot}/ (or the given expressions) to MCAP.

    It is a service like the others, so ``ame status`` and ``ame get config
    recorder`` show how many messages it has written.
    """

    name = "recorder"

    def __init__(
        self, cfg, runtime, out: Path, exprs: list[str] | None = None, foxglove: bool = False
    ):
        super().__init__(cfg, runtime)
        self.out, self.exprs, self.foxglove = out, exprs, foxglove
        self.rec: QueuedRecorder | None = None
        self.mount_watcher: MountWatcher | None = None

    def setup(self):
        rec: QueuedRecorder
        if self.foxglove:
            from services.foxglove.recording import FoxgloveRecorder

            rec = FoxgloveRecorder(self.out, self.keys.robot)
        else:
            rec = McapRecorder(self.out, self.keys.robot)
        self.rec = rec
        self._watch_mount(rec)
        skip = (self.keys.prefix + "/config/", self.keys.prefix + "/alive/")
        for expr in self.exprs or [self.keys.everything]:

            def on_sample(payload, sample, _skip=skip, _rec=rec):
                key = str(sample.key_expr)
                if not key.startswith(_skip):
                    _rec.offer(key, payload)

            self.subscribe_raw(expr, on_sample)

    def _watch_mount(self, rec: QueuedRecorder) -> None:
        """The mapper's base_T_camera into the file (metadata ``mapper``), so ame export and
        Foxglove place a real camera, which sends no pose, on the robot."""
        from services.foxglove.mount import MountWatcher

        def on_mount(t) -> None:
            rec.offer_metadata(MOUNT_METADATA, {"base_T_camera": json.dumps(t.ravel().tolist())})

        watcher = MountWatcher(self._live_session, self.keys, on_mount, self.stop_event)
        self._entities.append(watcher.poke_when_the_mapper_comes())
        self.thread(watcher.run, "recorder:mount")
        self.mount_watcher = watcher

    def extra_status(self):
        rec = self.rec
        mount = None if self.mount_watcher is None else self.mount_watcher.mount
        return {
            "file": str(self.out),
            "written": rec.written if rec else 0,
            "dropped": rec.dropped if rec else 0,
            "format": "foxglove" if self.foxglove else "msgpack",
            "camera_mount": None if mount is None else mount.ravel().tolist(),
        }

    def teardown(self):
        if self.rec is not None:
            self.rec.close()


def cmd_record(argv=None) -> int:
    def extra(p):
        p.add_argument("out", help="output .mcap file")
        p.add_argument(
            "--key",
            action="append",
            help="key expression to record (default ame/{robot}/**); repeatable",
        )
        p.add_argument(
            "--for", dest="duration_s", type=SECONDS, help="stop after this many seconds"
        )
        p.add_argument(
            "--foxglove",
            action="store_true",
            help="write Foxglove's schemas (images, grids, transforms, arrows) "
            "instead of msgpack; needs ame[foxglove]; such a file opens in "
            "Foxglove but cannot be replayed (ame export converts a msgpack "
            "recording later)",
        )

    args, cfg, rt = parse_service_args(
        "Record AME traffic to an MCAP file.", EmptyConfig, argv, extra, prog="ame record"
    )
    if args.foxglove:
        try:
            import foxglove  # noqa: F401
        except ImportError:
            print(
                "ame record: --foxglove needs the foxglove-sdk package: "
                "bash deploy/install.sh --extras foxglove "
                "(in another environment: pip install 'ame[foxglove]')",
                file=sys.stderr,
            )
            return 2
    out = Path(args.out)
    why = _unwritable(out)
    if why:
        print(f"ame record: cannot write {out}: {why}", file=sys.stderr)
        return 2
    setup_logging(rt.log_level, "recorder")
    node = RecorderNode(cfg, rt, out, args.key, foxglove=args.foxglove)
    install_stop_signals(node.stop_event)
    timer = None
    if args.duration_s is not None:  # a daemon, cancelled: Ctrl-C before it ends the process now
        timer = threading.Timer(args.duration_s, node.stop_event.set)
        timer.daemon = True
        timer.start()
    try:
        node.run_forever()
    finally:
        if timer is not None:
            timer.cancel()
    rec = node.rec
    assert rec is not None, "run_forever() calls setup(), which makes the recorder"
    what = "Foxglove messages on {} channels" if args.foxglove else "messages on {} keys"
    print(
        f"ame record: {rec.written} {what.format(rec.n_channels)} written to "
        f"{args.out}" + (f" ({rec.dropped} dropped: writer fell behind)" if rec.dropped else ""),
        file=sys.stderr,
    )
    return 0


def _unwritable(path: Path) -> str | None:
    """Why ``ame record`` could not create ``path``, checked before it joins Zenoh; None: fine."""
    folder = path.parent
    if path.is_dir():
        return "it is a folder"
    if not folder.is_dir():
        return f"no folder {folder}"
    if not os.access(folder, os.W_OK):
        return f"folder {folder} is not writable"
    return None


def cmd_replay(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame replay", description="Publish an MCAP recording on Zenoh again."
    )
    add_runtime_args(p)
    p.add_argument("file", help="an .mcap file written by ame record")
    p.add_argument(
        "--rate",
        type=RATE,
        default=1.0,
        help="1 = recorded speed, 4 = four times faster, 0 = as fast as possible",
    )
    p.add_argument(
        "--only",
        action="append",
        help="replay only keys ending in this (e.g. camera/rgbd); repeatable",
    )
    args = p.parse_args(argv)
    if args.rate < 0:
        p.error("--rate must be >= 0")
    path = Path(args.file)
    if not path.is_file():
        p.error(f"{path} does not exist")
    try:
        rec = Recording(path)
    except RecordingError as exc:
        p.exit(2, f"ame replay: {exc}\n")
    if not rec.report.complete:
        print(
            f"ame replay: {path} has no footer; reading it up to its last complete chunk",
            file=sys.stderr,
        )
    session, _keys = open_client(args)
    stop = _stop_on_signals()
    try:
        with rec:
            sent = replay(session, rec, args.rate, args.only, args.robot, stop)
    finally:
        session.close()
    if not rec.report.complete:
        print(f"ame replay: {path}: {rec.report.describe()}", file=sys.stderr)
    print(f"ame replay: {sent} messages sent from {path}", file=sys.stderr)
    return 0
