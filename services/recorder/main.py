"""``ame record`` and ``ame replay``: Zenoh traffic to and from MCAP files.

Each Zenoh key becomes one MCAP channel (topic = the key) with message encoding
``msgpack``, a registered MCAP encoding, and no schema (msgpack is
self-describing; the ``type`` field names the AME message). ``log_time`` is when
the recorder received the sample; ``publish_time`` is the payload's own
``stamp`` where it has one. The file keeps the exact bytes, so a replay
publishes what the services published. A recording whose recorder was killed
replays up to its last complete chunk, and ``ame replay`` says how much that was.

Replay keeps the recorded spacing (``--rate 1``), scales it (``--rate 4``), or
sends as fast as it can (``--rate 0``). ``--only camera/rgbd --only odom``
replays just the sensors, so saliency, mapper and memory can be rerun on the
recorded input.

The writers and the reader are :mod:`common.recording`'s, the node
:mod:`services.recorder.node`'s. ``ame record --foxglove`` writes Foxglove's schemas
instead (images, grids, transforms, arrows; services/foxglove/recording.py, needs
``ame[foxglove]``; the application, ``ame/record.py``, hands that writer in). Such a
file opens in Foxglove as pictures but is not for ``ame replay``; ``ame export``
converts a msgpack recording afterwards.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

import zenoh

from common.args import RATE, SECONDS
from common.config import EmptyConfig
from common.recording import Recording, RecordingError, read_messages
from common.runtime import (
    add_runtime_args,
    install_stop_signals,
    open_client,
    parse_service_args,
    setup_logging,
)
from common.schema import ENCODING
from services.recorder.node import MakeRecorder, RecorderNode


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


def cmd_record(argv=None, formats: Mapping[str, MakeRecorder] | None = None) -> int:
    """``ame record``; ``formats`` holds the writers other than msgpack that the caller
    offers (the application passes the Foxglove service's as ``"foxglove"``)."""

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
    make_foxglove = (formats or {}).get("foxglove")
    if args.foxglove and make_foxglove is None:
        print("ame record: --foxglove: run it as `ame record --foxglove`", file=sys.stderr)
        return 2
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
    if make_foxglove is not None and args.foxglove:
        node = RecorderNode(cfg, rt, out, args.key, make_foxglove, "foxglove")
    else:
        node = RecorderNode(cfg, rt, out, args.key)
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
