"""Where gaze comes from: a simulated scan path, a CSV replay, Pupil Core, or the
simulated operator's gaze on Zenoh.

Every source has ``start()``, ``latest() -> GazeSample | None`` and ``close()``;
``latest`` never blocks. Sample times are on the local monotonic clock (the
``clock`` argument, ``time.monotonic`` by default), so one timeout rule covers
all sources.

The Pupil Core source talks to Pupil Capture's Network API (ZeroMQ + msgpack):
it asks Pupil Remote for the SUB port and subscribes to
``surfaces.<surface_name>``, the surface tracker's gaze mapped onto the
operator's screen. It needs the optional extra ``pyzmq``
(``pip install 'ame[pupil]'``).
"""

from __future__ import annotations

import bisect
import csv
import logging
import math
import threading
import time
from pathlib import Path
from typing import Callable

import msgpack

from services.eyetracker.core import GazeSample

log = logging.getLogger("ame.eyetracker.sources")

PUPIL_MISSING = (
    "the Pupil Core gaze source needs pyzmq, which is not installed: "
    "bash deploy/install.sh --extras pupil "
    "(in another environment: pip install 'ame[pupil]')"
)


class GazeSourceError(RuntimeError):
    """A gaze source that cannot be used as configured (clear text for the operator)."""


class SimulatedGaze:
    """A deterministic Lissajous scan path over the screen, with optional blinks.

    The sample at time t is a pure function of t since ``start()``, quantised to
    ``rate_hz``; during a blink the confidence is 0.
    """

    def __init__(
        self,
        rate_hz: float = 120.0,
        period_s: float = 8.0,
        blink_every_s: float = 0.0,
        blink_s: float = 0.15,
        confidence: float = 0.95,
        clock: Callable[[], float] = time.monotonic,
    ):
        if not (rate_hz > 0 and period_s > 0 and blink_s > 0 and blink_every_s >= 0):
            raise ValueError("rate_hz, period_s and blink_s must be > 0, blink_every_s >= 0")
        self.rate_hz, self.period_s = rate_hz, period_s
        self.blink_every_s, self.blink_s = blink_every_s, blink_s
        self.confidence, self.clock = confidence, clock
        self._t0: float | None = None

    def start(self) -> None:
        self._t0 = self.clock()

    def sample_at(self, elapsed_s: float) -> GazeSample:
        phase = 2.0 * math.pi * elapsed_s / self.period_s
        x = 0.5 + 0.35 * math.sin(phase)
        y = 0.5 + 0.30 * math.sin(2.0 * phase + math.pi / 4.0)
        blinking = (
            self.blink_every_s > 0
            and (elapsed_s % self.blink_every_s) > self.blink_every_s - self.blink_s
        )
        return GazeSample(
            t_s=self._t0 + elapsed_s, x=x, y=y, confidence=0.0 if blinking else self.confidence
        )

    def latest(self) -> GazeSample | None:
        if self._t0 is None:
            return None
        elapsed = self.clock() - self._t0
        return self.sample_at(math.floor(elapsed * self.rate_hz + 1e-6) / self.rate_hz)

    def close(self) -> None:
        self._t0 = None


def read_gaze_csv(path: str | Path) -> list[tuple[float, float, float, float]]:
    """Rows (t, x, y, confidence) from a CSV with that header; t must not decrease."""
    rows = []
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            missing = {"t", "x", "y", "confidence"} - set(reader.fieldnames or [])
            if missing:
                raise GazeSourceError(
                    f"{path}: missing columns {sorted(missing)} (need t,x,y,confidence)"
                )
            for line, rec in enumerate(reader, start=2):
                try:
                    row = tuple(float(rec[k]) for k in ("t", "x", "y", "confidence"))
                except (TypeError, ValueError):
                    raise GazeSourceError(f"{path}:{line}: not a number in {rec}") from None
                if not math.isfinite(row[0]) or (rows and row[0] < rows[-1][0]):
                    raise GazeSourceError(f"{path}:{line}: t must be finite and not decrease")
                rows.append(row)
    except OSError as exc:
        raise GazeSourceError(f"cannot read gaze CSV {path}: {exc}") from None
    if not rows:
        raise GazeSourceError(f"{path}: no gaze rows")
    return rows


class CsvGazeReplay:
    """Replays (t, x, y, confidence) rows in real time from ``start()``.

    t is in seconds on any origin (the first row plays at start). After the last
    row the replay starts again when ``loop`` is set; otherwise the last sample
    simply ages until the node's timeout declares gaze lost.
    """

    def __init__(
        self, path: str | Path, loop: bool = True, clock: Callable[[], float] = time.monotonic
    ):
        self.rows = read_gaze_csv(path)
        self.loop, self.clock = loop, clock
        self._times = [r[0] - self.rows[0][0] for r in self.rows]
        gaps = [self._times[i + 1] - self._times[i] for i in range(len(self._times) - 1)] or [0.0]
        self._cycle_s = self._times[-1] + (sorted(gaps)[len(gaps) // 2] or 1e-3)
        self._t0: float | None = None

    def start(self) -> None:
        self._t0 = self.clock()

    def latest(self) -> GazeSample | None:
        if self._t0 is None:
            return None
        elapsed = self.clock() - self._t0
        base = 0.0
        if self.loop and elapsed >= self._cycle_s:
            base = math.floor(elapsed / self._cycle_s) * self._cycle_s
        i = bisect.bisect_right(self._times, elapsed - base) - 1
        if i < 0:
            return None
        _, x, y, conf = self.rows[i]
        return GazeSample(t_s=self._t0 + base + self._times[i], x=x, y=y, confidence=conf)

    def close(self) -> None:
        self._t0 = None


def parse_surface_message(
    payload: bytes | dict, surface_name: str, received_s: float
) -> GazeSample | None:
    """The newest gaze of a Pupil ``surfaces.<name>`` message, or None if it has none.

    Pupil's surface tracker sends ``gaze_on_surfaces``: a list of dicts with
    ``norm_pos`` (origin bottom-left of the surface), ``confidence`` and
    ``on_surf``. The sample is stamped with the local receive time.
    """
    msg = (
        msgpack.unpackb(payload, raw=False) if isinstance(payload, (bytes, bytearray)) else payload
    )
    if not isinstance(msg, dict) or msg.get("name", surface_name) != surface_name:
        return None
    gazes = msg.get("gaze_on_surfaces") or []
    for gaze in reversed(gazes):
        try:
            x, y = (float(v) for v in gaze["norm_pos"])
            conf = float(gaze.get("confidence", 0.0))
        except (KeyError, TypeError, ValueError):
            continue
        return GazeSample(
            t_s=received_s, x=x, y=y, confidence=conf, on_surface=bool(gaze.get("on_surf", True))
        )
    return None


def _import_zmq():
    try:
        import zmq
    except ImportError:
        raise GazeSourceError(PUPIL_MISSING) from None
    return zmq


class PupilSurfaceGaze:
    """Gaze on a named surface from Pupil Capture's Network API (needs pyzmq)."""

    def __init__(
        self,
        address: str = "127.0.0.1",
        port: int = 50020,
        surface_name: str = "screen",
        timeout_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.zmq = _import_zmq()
        self.address, self.port, self.surface_name = address, port, surface_name
        self.timeout_s, self.clock = timeout_s, clock
        self._latest: GazeSample | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ctx = None
        self.bad_messages = 0

    def _sub_port(self) -> str:
        req = self._ctx.socket(self.zmq.REQ)
        req.setsockopt(self.zmq.LINGER, 0)
        req.setsockopt(self.zmq.RCVTIMEO, int(self.timeout_s * 1000))
        try:
            req.connect(f"tcp://{self.address}:{self.port}")
            req.send_string("SUB_PORT")
            return req.recv_string()
        except self.zmq.ZMQError as exc:
            raise GazeSourceError(
                f"no answer from Pupil Remote at {self.address}:{self.port} "
                f"in {self.timeout_s} s ({exc}); is Pupil Capture running "
                "with the Network API plugin?"
            ) from None
        finally:
            req.close()

    def start(self) -> None:
        self._ctx = self.zmq.Context()
        port = self._sub_port()
        sub = self._ctx.socket(self.zmq.SUB)
        sub.setsockopt(self.zmq.LINGER, 0)
        sub.setsockopt(self.zmq.RCVTIMEO, 100)
        sub.connect(f"tcp://{self.address}:{port}")
        sub.setsockopt_string(self.zmq.SUBSCRIBE, f"surfaces.{self.surface_name}")
        self._thread = threading.Thread(
            target=self._run, args=(sub,), daemon=True, name="eyetracker:pupil"
        )
        self._thread.start()
        log.info("subscribed to surfaces.%s at %s:%s", self.surface_name, self.address, port)

    def _run(self, sub) -> None:
        try:
            while not self._stop.is_set():
                try:
                    parts = sub.recv_multipart()
                except self.zmq.Again:
                    continue
                try:
                    sample = parse_surface_message(parts[1], self.surface_name, self.clock())
                except Exception:
                    self.bad_messages += 1
                    continue
                if sample is not None:
                    with self._lock:
                        self._latest = sample
        finally:
            sub.close()

    def latest(self) -> GazeSample | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._ctx is not None:
            self._ctx.term()
            self._ctx = None


class StreamedGaze:
    """Gaze that arrives as messages (the simulated operator's ``operator/gaze``): the
    node feeds each one to :meth:`put`; samples are stamped with the local receive time,
    as the Pupil source stamps its own, so one timeout rule covers all sources. A
    blink sends nothing, so the last sample ages until the timeout declares gaze lost."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self._latest: GazeSample | None = None
        self._lock = threading.Lock()
        self.received = 0

    def start(self) -> None:
        pass

    def put(self, x: float, y: float, confidence: float, on_surface: bool = True) -> None:
        sample = GazeSample(
            t_s=self.clock(),
            x=float(x),
            y=float(y),
            confidence=float(confidence),
            on_surface=bool(on_surface),
        )
        with self._lock:
            self._latest = sample
            self.received += 1

    def latest(self) -> GazeSample | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        with self._lock:
            self._latest = None


def make_source(cfg, clock: Callable[[], float] = time.monotonic):
    """The source an ``EyetrackerConfig`` names; GazeSourceError if it cannot be built."""
    if cfg.source == "sim":
        return SimulatedGaze(
            rate_hz=cfg.sim_rate_hz,
            period_s=cfg.sim_period_s,
            blink_every_s=cfg.sim_blink_every_s,
            blink_s=cfg.sim_blink_s,
            clock=clock,
        )
    if cfg.source == "csv":
        return CsvGazeReplay(cfg.csv_path, loop=cfg.csv_loop, clock=clock)
    if cfg.source == "pupil":
        return PupilSurfaceGaze(cfg.pupil_address, cfg.pupil_port, cfg.surface_name, clock=clock)
    if cfg.source == "operator":
        return StreamedGaze(clock=clock)
    raise GazeSourceError(f"unknown gaze source {cfg.source!r}")
