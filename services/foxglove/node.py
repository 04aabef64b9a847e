"""Foxglove bridge: the AME keys served live to Foxglove in its well-known schemas.

Reads (robot namespace ``ame/{robot}/``)
  camera/rgbd         RgbdFrame         -> /camera/image, /camera/depth, /camera/calibration,
                                           /tf (base_link -> camera)      <= camera_max_hz
  saliency            SaliencyMap       -> /saliency, /saliency/heat, /saliency/overlay
                                           (with its frame, which may come after it)
                                                                          <= saliency_max_hz
  map/occupancy       OccupancyGrid     -> /map/occupancy (Grid, world)   <= map_max_hz
  map/attentiveness   AttentivenessMap  -> /map/attentiveness (Grid)      <= map_max_hz
  odom                Odometry          -> /tf (world -> base_link)       <= tf_max_hz
  haptics/force       HapticForce       -> /haptics/force (arrows), /haptics/stats (JSON)
                                                                          <= force_max_hz
  sim/events          SimEvent          -> /sim/events (Log), every event
  alive/*             liveliness        -> /ame/health ``services``
  config/mapper       get (on start, every 5 s, when the mapper appears): its
                      ``base_T_camera``, the camera's mount for frames without a pose
                      (a real camera): /tf base_link -> camera with every frame
Writes
  alive/foxglove      liveliness token; config/foxglove answers get (port, streams, rates)
Serves
  ws://{host}:{port} (default ws://127.0.0.1:8765), the Foxglove WebSocket protocol
  (subprotocol ``foxglove.sdk.v1``, the SDK's name for foxglove.websocket.v1), and
  /ame/health (JSON) every health_period_s.

Rates: each input keeps only its newest message until its channel may send again
(core.Pacer), so a slow browser tab or a fast publisher never queues; the SDK drops a
slow client's oldest data beyond ``message_backlog``. Nothing is converted for a topic no
client subscribes to. Quiet inputs: when a stream that was heard stops for longer than its
``*_stale_s``, the bridge shows a warning in Foxglove's problems list, marks it "quiet" in
/ame/health, writes "camera quiet" on the last picture (/camera/annotations) and removes
the force arrows rather than leave them frozen.
Bad input: every payload is decoded and validated first (common.schema); a bad one is
counted and dropped, so only the SDK's own serialisation of valid messages reaches a client.
The SDK's own log lines (one per unknown channel id in a subscribe, ...) go through
sdklog.RepeatFilter: the first of a kind, then one line with the count per second.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import foxglove
import zenoh

from common.mount import MountWatcher
from common.runtime import Service
from common.schema import Message
from services.foxglove import convert as cv
from services.foxglove import sdklog
from services.foxglove.channels import ChannelSet, topic_types
from services.foxglove.config import FoxgloveConfig
from services.foxglove.core import Pacer, StreamHealth

MAX_PENDING_EVENTS = 256


class FoxgloveUnavailable(RuntimeError):
    """The WebSocket server cannot start (port in use, address not here)."""


@dataclass
class _Input:
    name: str
    key: str  # a registry key: its type decodes the payload
    pacer: Pacer | None  # None: every message goes out (events)
    group: str  # which sender thread
    events: list = field(default_factory=list)


class FoxgloveNode(Service):
    name = "foxglove"

    def __init__(self, cfg: FoxgloveConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.converter = cv.Converter(cv.ConvertParams.from_config(cfg))
        self.health = StreamHealth(
            {
                "camera": cfg.camera_stale_s,
                "saliency": cfg.saliency_stale_s,
                "occupancy": cfg.occupancy_stale_s,
                "attentiveness": cfg.attentiveness_stale_s,
                "odom": cfg.odom_stale_s,
                "force": cfg.force_stale_s,
            }
        )
        self._lock = threading.Lock()
        self._wake = {g: threading.Event() for g in ("images", "maps", "fast")}
        self._services: set[str] = set()
        self.server = None
        self.port: int | None = None
        self.chans: ChannelSet | None = None

    def _inputs(self) -> list[_Input]:
        k, c = self.keys, self.cfg
        return [
            _Input("camera", k.camera_rgbd, Pacer.for_rate(c.camera_max_hz), "images"),
            _Input("saliency", k.saliency, Pacer.for_rate(c.saliency_max_hz), "images"),
            _Input("occupancy", k.map_occupancy, Pacer.for_rate(c.map_max_hz), "maps"),
            _Input("attentiveness", k.map_attentiveness, Pacer.for_rate(c.map_max_hz), "maps"),
            _Input("odom", k.odom, Pacer.for_rate(c.tf_max_hz), "fast"),
            _Input("force", k.haptics_force, Pacer.for_rate(c.force_max_hz), "fast"),
            _Input("events", k.sim_events, None, "fast"),
        ]

    # ------------------------------------------------------------------ lifecycle
    def setup(self) -> None:
        ctx = foxglove.Context()
        self.chans = ChannelSet(ctx)
        self.chans.declare(topic_types(self.cfg.camera_format))
        self.sdk_log = sdklog.install()  # one line per kind of SDK complaint, with a count
        try:
            self.server = foxglove.start_server(
                name=f"ame {self.keys.robot}",
                host=self.cfg.host,
                port=self.cfg.port,
                context=ctx,
                message_backlog_size=self.cfg.message_backlog,
            )
        except RuntimeError as exc:
            sdklog.uninstall()
            raise FoxgloveUnavailable(
                f"cannot serve on ws://{self.cfg.host}:{self.cfg.port}: "
                f"{exc} (another bridge? try --set port=N)"
            ) from None
        self.port = self.server.port
        self.mount = MountWatcher(
            self._live_session, self.keys, self.converter.set_camera_mount, self.stop_event
        )
        self.inputs = self._inputs()
        for inp in self.inputs:
            # every message: the pacer keeps the newest per channel (newest_only would
            # add a second hand-off thread per input for nothing)
            self.subscribe(inp.key, self._on_message(inp), newest_only=False)
        self._entities.append(
            self.session.liveliness().declare_subscriber(
                self.keys.alive_all, self._on_alive, history=True
            )
        )
        self.thread(self.mount.run, "foxglove:mount")
        for group in self._wake:
            self.thread(lambda g=group: self._sender(g), f"foxglove:{group}")
        self.every(self.cfg.health_period_s, self.publish_health, "foxglove:health")
        self.log.info(
            "Foxglove bridge on ws://%s:%d (open it in Foxglove: Open connection)",
            self.cfg.host,
            self.port,
        )

    def teardown(self) -> None:
        if self.server is not None:
            self.server.stop()
        if self.chans is not None:
            self.chans.close()
        if self.server is not None:
            sdklog.uninstall()

    def extra_status(self) -> dict:
        now = time.monotonic()
        mount = self.converter.camera_mount
        with self._lock:
            streams = self.health.summary(now)
            rates = {
                i.name: {"sent": i.pacer.sent, "replaced": i.pacer.replaced}
                for i in getattr(self, "inputs", [])
                if i.pacer is not None
            }
        return {
            "url": f"ws://{self.cfg.host}:{self.port}",
            "port": self.port,
            "streams": streams,
            "rates": rates,
            "logged": dict(self.chans.logged) if self.chans else {},
            "camera_mount": None if mount is None else mount.ravel().tolist(),
            "saliency_unpaired": self.converter.unpaired,
        }

    # ------------------------------------------------------------------ inputs
    def _on_message(self, inp: _Input):
        def handler(msg: Message, _sample) -> None:
            log_ns, now = time.time_ns(), time.monotonic()
            self.converter.observe(msg)
            if self.converter.has_joined():  # a frame came for a saliency map waiting on it
                self._wake["images"].set()
            with self._lock:
                if inp.name in self.health.streams:
                    self.health.rx(inp.name, now)
                if inp.pacer is None:
                    if len(inp.events) >= MAX_PENDING_EVENTS:
                        inp.events.pop(0)
                        self.count(f"dropped:{inp.name}")
                    inp.events.append((msg, log_ns))
                    wake = True
                else:
                    # the sender already sleeps until a pending item is due: wake it only
                    # for a new pending item, not for each one that replaces it (1 kHz force)
                    wake = inp.pacer.wait_s(now) is None
                    inp.pacer.put((msg, log_ns))
            if wake:
                self._wake[inp.group].set()

        return handler

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = self.keys.service_of(str(sample.key_expr))
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._services.add(name)
            else:
                self._services.discard(name)
        if name == "mapper" and sample.kind == zenoh.SampleKind.PUT:
            self.mount.poke()  # a mapper came: ask it where the camera is
        if self.server is not None and name != self.name:
            if sample.kind == zenoh.SampleKind.PUT:
                self.server.remove_status([f"left:{name}"])
            else:
                self.server.publish_status(
                    f"service {name} left", foxglove.StatusLevel.Warning, id=f"left:{name}"
                )

    # ------------------------------------------------------------------ output
    def _take_due(self, group: str) -> tuple[list, float]:
        """Items whose channel may send now, and how long until the next one is due."""
        now = time.monotonic()
        due, wait = [], 0.2
        with self._lock:
            for inp in self.inputs:
                if inp.group != group:
                    continue
                if inp.pacer is None:
                    due.extend(inp.events)
                    inp.events.clear()
                    continue
                item = inp.pacer.pop_due(now)
                if item is not None:
                    due.append(item)
                w = inp.pacer.wait_s(now)
                if w is not None:
                    wait = min(wait, w)
        return due, max(wait, 0.001)

    def _sender(self, group: str) -> None:
        wake = self._wake[group]
        while not self.stop_event.is_set():
            due, wait = self._take_due(group)
            for msg, log_ns in due:
                self.emit(msg, log_ns)
            joined = self.converter.take_joined() if group == "images" else []
            for topic, fmsg, log_ns in joined:
                self.chans.log(topic, fmsg, log_ns)
                self.counters.tx(topic)
            if not (due or joined):
                wake.wait(wait)
                wake.clear()

    def emit(self, msg: Message, log_ns: int) -> None:
        try:
            outs = self.converter.convert(msg, log_ns, wanted=self.chans.has_sinks)
        except Exception as exc:  # a message that decodes but cannot be drawn: skip it
            self.count("convert_errors")
            self.rlog.warning(
                f"convert:{type(msg).__name__}", f"cannot convert a {type(msg).__name__}: {exc}"
            )
            return
        for topic, fmsg in outs:
            self.chans.log(topic, fmsg, log_ns)
            self.counters.tx(topic)

    def _camera_notice(self, text: str | None) -> None:
        ns = time.time_ns()
        self.chans.log(cv.T_NOTICE, cv.camera_notice(cv.timestamp(ns), text), ns)

    def publish_health(self) -> None:
        now = time.monotonic()
        with self._lock:
            changes = self.health.changes(now)
            summary = self.health.summary(now)
            services = sorted(self._services)
        for name, quiet in changes:
            sid = f"quiet:{name}"
            if quiet:
                limit = self.health.streams[name].stale_after_s
                self.server.publish_status(
                    f"{name} is quiet: no message for more than {limit:g} s",
                    foxglove.StatusLevel.Warning,
                    id=sid,
                )
                self.log.warning("%s went quiet", name)
                if name == "force":
                    self.chans.log(cv.T_FORCE, cv.forces_cleared(), time.time_ns())
                elif name == "camera":
                    self._camera_notice(f"camera quiet: no frame for more than {limit:g} s")
            else:
                self.server.remove_status([sid])
                self.log.info("%s is back", name)
                if name == "camera":
                    self._camera_notice(None)
        self.chans.log(cv.T_HEALTH, {"streams": summary, "services": services}, time.time_ns())
        self.sdk_log.flush()
