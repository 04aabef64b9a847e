"""Recordings of AME traffic: MCAP files that keep each key's payloads as they were sent.

The writer half of ``ame record``, shared by the two formats it writes: the recorder
service's plain one (:class:`McapRecorder`: one channel per key, message encoding
``msgpack``, no schema, the exact bytes, data CRCs, a chunk closed every second so a
killed recorder loses at most the last second) and the Foxglove service's
(``services/foxglove/recording.py``), which converts each payload first. Both take
samples from a Zenoh callback thread through :class:`QueuedRecorder` and write on
their own thread.

The reader half, :class:`Recording` and :func:`read_messages`, for ``ame replay`` and
``ame export``: a closed file through its index, a file with no footer (its recorder
killed) up to its last complete chunk, with :class:`ReadReport` saying how much that
was. No Zenoh here: a recording is wire payloads and times.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgpack
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common.schema import ENCODING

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
