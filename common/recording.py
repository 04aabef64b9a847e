"""Recordings of AME traffic: MCAP files that keep each key's payloads as they were sent.

The writer half of ``ame record``, shared by the two formats it writes: the recorder
service's plain one (:class:`McapRecorder`: one channel per key, message encoding
``msgpack``, no schema, the exact bytes) and the Foxglove service's
(``services/foxglove/recording.py``), which converts each payload first. Both take
samples from a Zenoh callback thread through :class:`QueuedRecorder` and write on
their own thread. No Zenoh here: a recording is wire payloads and times.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import msgpack
from mcap.writer import CompressionType, Writer

from common.schema import ENCODING

PROFILE = "ame"
MESSAGE_ENCODING = "msgpack"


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

    Subclasses implement ``_write(key, payload, log_ns)``, ``_finish()`` and ``n_channels``;
    the queue is bounded, a full queue drops (and counts) rather than stall Zenoh.
    """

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

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._write(*item)

    def _write(self, key: str, payload: bytes, log_ns: int) -> None:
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
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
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

    def _finish(self) -> None:
        self._writer.finish()
        self._fh.close()
