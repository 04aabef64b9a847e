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
import queue
import signal
import sys
import threading
import time
from pathlib import Path

import msgpack
import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ame.tools import open_client
from common.config import EmptyConfig
from common.runtime import (
    Service,
    add_runtime_args,
    install_stop_signals,
    parse_service_args,
    setup_logging,
)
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


def read_messages(path: Path, only: list[str] | None = None):
    """(key, log_time_ns, payload) in log-time order."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            if only and not any(
                channel.topic.endswith("/" + o) or channel.topic == o for o in only
            ):
                continue
            yield channel.topic, message.log_time, message.data


def replay(
    session: zenoh.Session,
    path: Path,
    rate: float = 1.0,
    only=None,
    robot: str | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Publish a recording again; returns how many samples were sent."""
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

    def setup(self):
        rec: QueuedRecorder
        if self.foxglove:
            from services.foxglove.recording import FoxgloveRecorder

            rec = FoxgloveRecorder(self.out, self.keys.robot)
        else:
            rec = McapRecorder(self.out, self.keys.robot)
        self.rec = rec
        skip = (self.keys.prefix + "/config/", self.keys.prefix + "/alive/")
        for expr in self.exprs or [self.keys.everything]:

            def on_sample(payload, sample, _skip=skip, _rec=rec):
                key = str(sample.key_expr)
                if not key.startswith(_skip):
                    _rec.offer(key, payload)

            self.subscribe_raw(expr, on_sample)

    def extra_status(self):
        rec = self.rec
        return {
            "file": str(self.out),
            "written": rec.written if rec else 0,
            "dropped": rec.dropped if rec else 0,
            "format": "foxglove" if self.foxglove else "msgpack",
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
        p.add_argument("--for", dest="duration_s", type=float, help="stop after this many seconds")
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
    setup_logging(rt.log_level, "recorder")
    node = RecorderNode(cfg, rt, Path(args.out), args.key, foxglove=args.foxglove)
    install_stop_signals(node.stop_event)
    if args.duration_s is not None:
        threading.Timer(args.duration_s, node.stop_event.set).start()
    node.run_forever()
    rec = node.rec
    assert rec is not None, "run_forever() calls setup(), which makes the recorder"
    what = "Foxglove messages on {} channels" if args.foxglove else "messages on {} keys"
    print(
        f"ame record: {rec.written} {what.format(rec.n_channels)} written to "
        f"{args.out}" + (f" ({rec.dropped} dropped: writer fell behind)" if rec.dropped else ""),
        file=sys.stderr,
    )
    return 0


def cmd_replay(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame replay", description="Publish an MCAP recording on Zenoh again."
    )
    add_runtime_args(p)
    p.add_argument("file", help="an .mcap file written by ame record")
    p.add_argument(
        "--rate",
        type=float,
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
    session, _keys = open_client(args)
    stop = _stop_on_signals()
    try:
        sent = replay(session, path, args.rate, args.only, args.robot, stop)
    finally:
        session.close()
    print(f"ame replay: {sent} messages sent from {path}", file=sys.stderr)
    return 0
