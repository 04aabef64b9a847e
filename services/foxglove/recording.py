"""MCAP files in Foxglove's schemas: ``ame record --foxglove`` and ``ame export``.

Both run every AME message through the live bridge's converter (convert.py), with no rate
bound: a recording keeps every message. Foxglove log times are the recorder's receive
times (``ame export`` keeps the original recording's), so a file written live and one
exported from the msgpack recording of the same run line up.

A payload that does not decode is counted and skipped; keys the converter has no picture
for (cmd_vel, device/state, haptics/mode, ...) are counted as skipped, not errors. Use
the msgpack recording (plain ``ame record``) for ``ame replay``. A recording whose
recorder was killed (no footer) is exported up to its last complete chunk, and the
summary says how much that was (common.recording.Recording).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import foxglove

from common.recording import (
    MESSAGE_ENCODING,
    MOUNT_METADATA,
    PROFILE,
    QueuedRecorder,
    ReadReport,
    Recording,
    RecordingError,
)
from common.schema import SchemaError, decode_any
from services.foxglove import convert as cv
from services.foxglove.channels import ChannelSet


@dataclass
class ConvertCounts:
    read: Counter = field(default_factory=Counter)  # by AME key
    converted: Counter = field(default_factory=Counter)  # by AME key
    bad: Counter = field(default_factory=Counter)  # by AME key: did not decode
    skipped: Counter = field(default_factory=Counter)  # by AME key: nothing to draw
    source: ReadReport | None = None  # how much of the input could be read (ame export)
    mount: bool = False  # the camera's mount (the mapper's base_T_camera) was known

    def summary(self) -> str:
        parts = [f"{sum(self.converted.values())} of {sum(self.read.values())} messages converted"]
        if self.source is not None and not self.source.complete:
            parts.insert(0, self.source.describe())
        if self.bad:
            parts.append(
                f"{sum(self.bad.values())} bad payloads skipped "
                f"({', '.join(f'{k}: {n}' for k, n in sorted(self.bad.items()))})"
            )
        if self.skipped:
            parts.append(f"{len(self.skipped)} keys with no Foxglove view skipped")
        if self.mount:
            parts.append("frames without a pose placed at the mapper's base_T_camera")
        return "; ".join(parts)


class FoxgloveMcapWriter:
    """AME payloads in, Foxglove-schema MCAP out (synchronous; see FoxgloveRecorder)."""

    def __init__(self, path: Path, robot: str = "", options: cv.ConvertParams | None = None):
        self.path = Path(path)
        self.context = foxglove.Context()
        self._mcap = foxglove.open_mcap(str(self.path), allow_overwrite=True, context=self.context)
        self._mcap.write_metadata(
            "ame", {"robot": robot, "converted_unix_s": f"{time.time():.3f}", "schemas": "foxglove"}
        )
        self.chans = ChannelSet(self.context)
        self.converter = cv.Converter(options)
        self.counts = ConvertCounts()

    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record; ``mapper``'s base_T_camera also places the camera from now on."""
        self._mcap.write_metadata(name, data)
        if name == MOUNT_METADATA:
            self.set_camera_mount(data.get("base_T_camera", ""))

    def set_camera_mount(self, base_T_camera_json: str) -> bool:
        """The camera's mount from its JSON (16 numbers); False if it is not usable."""
        try:
            self.converter.set_camera_mount(json.loads(base_T_camera_json))
        except ValueError:
            self.counts.bad[f"metadata:{MOUNT_METADATA}"] += 1
            return False
        self.counts.mount = True
        return True

    def write(self, key: str, payload: bytes, log_ns: int) -> int:
        """Convert one AME payload; returns how many Foxglove messages it gave."""
        self.counts.read[key] += 1
        try:
            msg = decode_any(payload)
        except SchemaError:
            self.counts.bad[key] += 1
            return 0
        self.converter.observe(msg)
        outs = [(t, m, log_ns) for t, m in self.converter.convert(msg, log_ns)]
        joined = self.converter.take_joined()  # saliency maps whose frame is this one
        if not outs and not joined:
            self.counts.skipped[key] += 1
            return 0
        for topic, fmsg, ns in outs + joined:
            self.chans.log(topic, fmsg, ns)
        if outs:
            self.counts.converted[key] += 1
        return len(outs) + len(joined)

    def close(self) -> None:
        self.chans.close()
        self._mcap.close()


class FoxgloveRecorder(QueuedRecorder):
    """``ame record --foxglove``: the recorder's queue and thread, writing Foxglove schemas."""

    def __init__(self, path: Path, robot: str):
        self.path = path
        self._out = FoxgloveMcapWriter(path, robot)
        super().__init__()

    @property
    def n_channels(self) -> int:
        return len(self._out.chans.channels)

    @property
    def counts(self) -> ConvertCounts:
        return self._out.counts

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        self._out.write_metadata(name, data)

    def _write(self, key: str, payload: bytes, log_ns: int) -> None:
        try:
            self.written += self._out.write(key, payload, log_ns)
        except Exception:  # the writer thread must survive anything a message does
            self._out.counts.bad[key] += 1

    def _finish(self) -> None:
        self._out.close()


class ExportError(ValueError):
    """The input is not a msgpack recording that can be converted."""


def export(src: Path, dst: Path) -> ConvertCounts:
    """Convert an ``ame record`` msgpack MCAP file into one in Foxglove's schemas."""
    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise ExportError(f"{src} does not exist")
    if src.resolve() == dst.resolve():
        raise ExportError("the output must be a different file from the input")
    try:
        rec = Recording(src)
    except RecordingError as exc:
        raise ExportError(str(exc)) from None
    with rec:
        meta = rec.metadata()
        robot = meta.get("ame", {}).get("robot", "")
        summary = rec.summary
        encodings = {c.message_encoding for c in summary.channels.values()} if summary else set()
        if rec.header.profile != PROFILE and "ame" not in meta:
            raise ExportError(
                f"{src} was not written by ame record (profile "
                f"{rec.header.profile!r}); nothing to convert"
            )
        if summary is not None and encodings and MESSAGE_ENCODING not in encodings:
            raise ExportError(
                f"{src} has no msgpack channels (encodings: "
                f"{sorted(encodings)}): not an ame record file, or already "
                f"converted"
            )
        out = FoxgloveMcapWriter(dst, robot)
        out.counts.source = rec.report
        if MOUNT_METADATA in meta:  # the camera's place on the robot, for frames with no pose
            out.set_camera_mount(meta[MOUNT_METADATA].get("base_T_camera", ""))
        try:
            for channel, message in rec.messages():
                if channel.message_encoding != MESSAGE_ENCODING:
                    out.counts.skipped[channel.topic] += 1
                    continue
                out.write(channel.topic, message.data, message.log_time)
        finally:
            out.close()
    return out.counts


def cmd_export(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame export",
        description="Convert an ame record (msgpack) MCAP file into Foxglove's schemas: "
        "images, grids, transforms, arrows and logs Foxglove can draw.",
    )
    p.add_argument("input", help="an .mcap file written by ame record")
    p.add_argument("output", help="the .mcap file to write (replaced if it exists)")
    args = p.parse_args(argv)
    try:
        counts = export(Path(args.input), Path(args.output))
    except ExportError as exc:
        p.exit(2, f"ame export: {exc}\n")
    print(f"ame export: {counts.summary()}; written to {args.output}", file=sys.stderr)
    return 0
