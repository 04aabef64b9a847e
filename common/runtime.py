"""The Zenoh service runtime every AME node stands on.

A node subclasses :class:`Service`, declares its inputs and outputs in
``setup()`` and lets the runtime do the rest: open the session, declare the
liveliness token ``ame/{robot}/alive/{name}``, answer ``get`` on
``ame/{robot}/config/{name}`` with the effective configuration and counters,
decode and validate every input (a bad payload is dropped, counted and logged at
a limited rate; it never kills the service), drop stale frames, and stop cleanly
on SIGINT or SIGTERM. Publishers and subscribers are typed by the key registry
(``common.keys.REGISTRY``): a node names a key, the registry gives the message type,
the QoS and whether only the newest message matters.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import re
import signal
import socket
import sys
import threading
import time
from collections import defaultdict
from typing import Callable

import msgpack
import zenoh

from common.args import field_overrides
from common.config import ConfigError, RuntimeConfig, Section, load_service_config, read_json5
from common.keys import Keys, KeySpec
from common.mapquery import MapQueryError, answer_map_query
from common.realtime import run_fixed_rate
from common.schema import (
    ENCODING,
    AttentivenessMap,
    Message,
    OccupancyGrid,
    SchemaError,
    now_s,
)

log = logging.getLogger("ame")

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

# --------------------------------------------------------------------------- zenoh config


def add_runtime_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The flags every service and ``ame`` itself take."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--config", "-c", help="json5 config file (see deploy/config/)")
    g.add_argument(
        "--connect",
        "-e",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER})",
    )
    g.add_argument(
        "--listen",
        "-l",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:0)",
    )
    g.add_argument(
        "--mode", "-m", choices=("peer", "client", "router"), help="Zenoh mode (default peer)"
    )
    g.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="a Zenoh config file (TLS, auth, ...); flags still win",
    )
    g.add_argument("--robot", "-r", help="robot id every key is built from (default satyrr)")
    g.add_argument("--log-level", help="DEBUG, INFO, WARNING or ERROR")
    return parser


def runtime_overrides(args: argparse.Namespace) -> dict:
    over = {
        "connect": args.connect,
        "listen": args.listen,
        "mode": args.mode,
        "robot": args.robot,
        "log_level": args.log_level,
    }
    if getattr(args, "zenoh_config", None):
        over["zenoh"] = read_json5(args.zenoh_config)
    return over


def zenoh_config(rt: RuntimeConfig) -> zenoh.Config:
    """A Zenoh config: the file's raw ``zenoh`` object, then the runtime fields on top.

    Multicast scouting is always off: AME sessions find each other through the
    explicit endpoints only (see ZENOH-NOTES). Every Zenoh config in AME is made here:
    the services', the tools' (:func:`open_client`), the launcher's and the tests'
    (:func:`client_config`).
    """
    conf = zenoh.Config.from_json5(json.dumps(rt.zenoh or {}))
    conf.insert_json5("mode", json.dumps(rt.mode))
    conf.insert_json5("connect/endpoints", json.dumps(rt.connect))
    conf.insert_json5("listen/endpoints", json.dumps(rt.listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def client_config(endpoint: str, mode: str = "client", raw: dict | None = None) -> zenoh.Config:
    """A session that joins ``endpoint``: a client, or a peer that also listens on a free
    loopback port; ``raw`` is a Zenoh config object (TLS, user) beneath. Built by
    :func:`zenoh_config`, the one place a Zenoh config is made."""
    listen = ["tcp/127.0.0.1:0"] if mode == "peer" else []
    rt = RuntimeConfig(mode=mode, connect=[endpoint], listen=listen, zenoh=dict(raw or {}))
    return zenoh_config(rt)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for a router of our own)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_client(args) -> tuple[zenoh.Session, Keys]:
    """A client session from the standard flags (default: the local router)."""
    over = {k: v for k, v in runtime_overrides(args).items() if v is not None}
    over.setdefault("mode", "client")
    if over["mode"] == "client":
        over.setdefault("listen", [])
    try:
        rt = RuntimeConfig(**over)  # --robot a/b: ConfigError, `ame` prints it and exits 2
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    try:
        return zenoh.open(zenoh_config(rt)), Keys(rt.robot)
    except zenoh.ZError as exc:
        raise SystemExit(
            f"ame: cannot reach Zenoh at {', '.join(rt.connect)} "
            f"(is `ame up` or `ame router` running there?): "
            f"{zenoh_error_text(exc)}"
        ) from None


_RS_SOURCE = re.compile(r"\s*\(?\s*at\s+\S+\.rs:\d+\)?\.?\s*$")
_SINGLE = re.compile(r"Single\(([^()]*)\)")


def zenoh_error_text(exc: BaseException) -> str:
    """A Zenoh error as a user should read it: without the library's Rust source location
    (``... at /root/.cargo/.../orchestrator.rs:447.``) and its ``Single(...)`` wrappers."""
    text = _RS_SOURCE.sub("", str(exc).strip())
    return _SINGLE.sub(r"\1", text).rstrip(" !") or exc.__class__.__name__


# --------------------------------------------------------------------------- helpers


class RateLimitedLog:
    """Logs a message kind at most once per ``period_s``, with a count of the rest."""

    def __init__(self, logger: logging.Logger, period_s: float = 2.0):
        self._log, self._period = logger, period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def warning(self, kind: str, msg: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(kind, -1e9) < self._period:
                self._suppressed[kind] += 1
                return
            extra = self._suppressed.pop(kind, 0)
            self._last[kind] = now
        self._log.warning("%s%s", msg, f" (+{extra} more like it)" if extra else "")


class LatestSlot:
    """Holds only the newest item; ``take`` waits for one. Replaced items are counted."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._has = False
        self.replaced = 0

    def put(self, item) -> None:
        with self._cond:
            if self._has:
                self.replaced += 1
            self._item, self._has = item, True
            self._cond.notify()

    def take(self, timeout_s: float):
        with self._cond:
            if not self._has and not self._cond.wait(timeout_s):
                return None
            if not self._has:
                return None
            item, self._item, self._has = self._item, None, False
            return item


class Counters:
    """Thread-safe counters by input/output key, shown on the config key."""

    def __init__(self):
        self._lock = threading.Lock()
        self.inputs: dict[str, dict] = defaultdict(
            lambda: {
                "received": 0,
                "decode_errors": 0,
                "handler_errors": 0,
                "dropped_stale": 0,
                "last_rx_monotonic": None,
            }
        )
        self.outputs: dict[str, int] = defaultdict(int)
        self.custom: dict[str, int] = defaultdict(int)

    def rx(self, key: str, field: str = "received", n: int = 1) -> None:
        with self._lock:
            entry = self.inputs[key]
            entry[field] += n
            if field == "received":
                entry["last_rx_monotonic"] = time.monotonic()

    def tx(self, key: str) -> None:
        with self._lock:
            self.outputs[key] += 1

    def bump(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.custom[name] += n

    def snapshot(self) -> dict:
        now = time.monotonic()
        with self._lock:
            ins = {}
            for key, e in self.inputs.items():
                e = dict(e)
                last = e.pop("last_rx_monotonic")
                e["age_s"] = None if last is None else round(now - last, 4)
                ins[key] = e
            return {"inputs": ins, "outputs": dict(self.outputs), "custom": dict(self.custom)}


# --------------------------------------------------------------------------- service


class Service:
    """Base of every AME node. Subclasses set ``name`` and implement ``setup``."""

    name = "service"

    def __init__(self, cfg: Section, runtime: RuntimeConfig | None = None):
        self.cfg = cfg
        self.runtime = runtime or RuntimeConfig()
        self.keys = Keys(self.runtime.robot)
        self.log = logging.getLogger(f"ame.{self.name}")
        self.rlog = RateLimitedLog(self.log)
        self.counters = Counters()
        self.stop_event = threading.Event()
        self.session: zenoh.Session | None = None
        self._threads: list[threading.Thread] = []
        self._entities: list = []
        self.started_monotonic = time.monotonic()

    # -- to override
    def setup(self) -> None:
        """Declare publishers, subscribers, queryables and timers."""

    def teardown(self) -> None:
        """Called once after the threads stopped and before the session closes."""

    def extra_status(self) -> dict:
        """Service-specific state added to the config reply."""
        return {}

    # -- declarations
    def publisher(self, key: str | KeySpec) -> Publisher:
        """A typed publisher on a registry key (full key, bare name or spec).

        Message type, encoding schema and QoS come from :data:`common.keys.REGISTRY`.
        """
        spec = self._spec(key)
        enc = zenoh.Encoding(ENCODING).with_schema(spec.message.SCHEMA)
        q = spec.qos
        pub = self._live_session.declare_publisher(
            self.keys.of(spec),
            encoding=enc,
            priority=getattr(zenoh.Priority, q.priority.upper()),
            congestion_control=getattr(zenoh.CongestionControl, q.congestion.upper()),
            express=q.express,
        )
        self._entities.append(pub)
        return Publisher(pub, spec, self.keys.of(spec), self.counters)

    @property
    def _live_session(self) -> zenoh.Session:
        """The open session; declarations need one (made in :meth:`start`)."""
        session = self.session
        if session is None:
            raise RuntimeError(f"{self.name}: no Zenoh session; declare from setup() after start()")
        return session

    def _spec(self, key: str | KeySpec) -> KeySpec:
        spec = key if isinstance(key, KeySpec) else self.keys.spec(key)
        if spec is None:
            raise KeyError(f"{key!r} is not a key of common.keys.REGISTRY")
        return spec

    def _decode(self, key: str, spec: KeySpec, sample: zenoh.Sample):
        try:
            return spec.decode(sample.payload.to_bytes())
        except SchemaError as exc:
            self.counters.rx(key, "decode_errors")
            self.rlog.warning(f"decode:{key}", f"dropped a bad payload on {key}: {exc}")
            return None

    def _handle(self, key: str, handler: Callable, msg, sample) -> None:
        try:
            handler(msg, sample)
        except Exception as exc:  # a bad message must never kill the service
            self.counters.rx(key, "handler_errors")
            self.rlog.warning(
                f"handler:{key}", f"error handling {key}: {exc.__class__.__name__}: {exc}"
            )
            self.log.debug("handler traceback", exc_info=True)

    def subscribe(
        self,
        key: str | KeySpec,
        handler: Callable | type[Message],
        *more: Callable,
        newest_only: bool | None = None,
    ) -> None:
        """``handler(msg, sample)`` for every valid message on a registry key.

        ``subscribe(key, handler)``; the form ``subscribe(key, MessageType, handler)``
        is accepted too and checks that the type is the registry's for the key.

        The payload is decoded as the registry's message type for the key; a bad one is
        counted (``decode_errors``), logged at a limited rate and dropped. On a frame
        stream (or with ``newest_only=True``) a worker thread handles only the newest
        message: messages that arrive while the handler is busy replace each other and
        the replaced ones are counted ``dropped_stale``; decoding happens on the worker,
        so a flood of frames costs no decode time. Otherwise the handler runs on the
        Zenoh thread for every message.
        """
        spec = self._spec(key)
        full = self.keys.of(spec)
        if isinstance(handler, type):
            if handler is not spec.message or len(more) != 1:
                raise TypeError(
                    f"{full} carries {spec.message.__name__}: subscribe(key, "
                    f"handler) or subscribe(key, {spec.message.__name__}, handler)"
                )
            handler = more[0]
        elif more:
            raise TypeError("subscribe(key, handler): one handler")
        if newest_only is None:
            newest_only = spec.frame_stream
        if not newest_only:

            def on_sample(sample: zenoh.Sample) -> None:
                self.counters.rx(full)
                msg = self._decode(full, spec, sample)
                if msg is not None:
                    self._handle(full, handler, msg, sample)

            self._entities.append(self._live_session.declare_subscriber(full, on_sample))
            return
        slot = LatestSlot()

        def on_latest(sample: zenoh.Sample) -> None:
            self.counters.rx(full)
            before = slot.replaced
            slot.put(sample)
            if slot.replaced != before:
                self.counters.rx(full, "dropped_stale")

        def worker() -> None:
            while not self.stop_event.is_set():
                sample = slot.take(0.1)
                if sample is None:
                    continue
                msg = self._decode(full, spec, sample)
                if msg is not None:
                    self._handle(full, handler, msg, sample)

        self._entities.append(self._live_session.declare_subscriber(full, on_latest))
        self.thread(worker, f"{self.name}:{spec.name}")

    def subscribe_raw(self, key_expr: str, handler: Callable) -> None:
        """``handler(payload_bytes, sample)`` for every sample on any key expression
        (wildcards included), undecoded: for tools that store or forward payloads."""

        def on_sample(sample: zenoh.Sample) -> None:
            self.counters.rx(key_expr)
            self._handle(key_expr, handler, sample.payload.to_bytes(), sample)

        self._entities.append(self._live_session.declare_subscriber(key_expr, on_sample))

    def queryable(self, key: str, handler: Callable) -> None:
        """``handler(query)`` must reply; an exception becomes an error reply."""

        def on_query(query: zenoh.Query) -> None:
            try:
                handler(query)
            except Exception as exc:
                self.counters.bump("query_errors")
                self.rlog.warning(f"query:{key}", f"query on {key} failed: {exc}")
                try:
                    query.reply_err(f"{exc.__class__.__name__}: {exc}")
                except Exception:
                    pass

        self._entities.append(self._live_session.declare_queryable(key, on_query))

    def map_queryable(
        self,
        key: str | KeySpec,
        resolution_m: float,
        max_cells: int,
        lock: threading.Lock,
        bounds: Callable,
        render: Callable,
    ) -> None:
        """Answer ``get`` on a map key with the map-query protocol (common/mapquery.py).

        ``bounds(query) -> (i0, j0, i1, j1)`` and ``render(i0, j0, i1, j1) -> (data,
        stamp or None)`` run under ``lock`` (the encoding after it). Malformed or oversized
        queries get an error reply and count ``query_rejected``; answered ones count
        ``queries``.
        """
        spec = self._spec(key)
        message = spec.message
        if not issubclass(message, (OccupancyGrid, AttentivenessMap)):
            raise TypeError(f"{key!r} carries {message.__name__}, not a map")

        def on_query(query: zenoh.Query) -> None:
            try:
                payload, encoding = answer_map_query(
                    str(query.parameters),
                    message,
                    resolution_m,
                    max_cells,
                    bounds,
                    render,
                    lock,
                )
            except MapQueryError as exc:
                self.count("query_rejected")
                query.reply_err(str(exc))
                return
            query.reply(query.key_expr, payload, encoding=zenoh.Encoding(encoding))
            self.count("queries")

        self.queryable(self.keys.of(spec), on_query)

    def thread(self, target: Callable, name: str) -> threading.Thread:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        if self.session is not None:
            t.start()
        return t

    def every(self, period_s: float, fn: Callable[[], None], name: str | None = None) -> None:
        """Call ``fn`` every ``period_s`` at absolute deadlines (no drift)."""

        def failed(exc: Exception) -> None:
            self.counters.bump("timer_errors")
            self.rlog.warning(
                f"timer:{fn.__name__}",
                f"periodic {fn.__name__} failed: {exc.__class__.__name__}: {exc}",
            )

        def loop() -> None:
            # behind by more than a period: skip, don't burst; stop_event.wait stops at once
            run_fixed_rate(
                period_s,
                lambda _now: fn(),
                self.stop_event,
                on_error=failed,
                max_lag_periods=1.0,
                wait=self.stop_event.wait,
            )

        self.thread(loop, name or f"{self.name}:every")

    def count(self, name: str, n: int = 1) -> None:
        self.counters.bump(name, n)

    def reject(self, reason: str, key: str | KeySpec = "input") -> None:
        """Count and log (rate-limited) an input that decoded but makes no sense.

        The counter is ``rejected:<key>``, spelt as the registry spells the key (the full
        key expression) whether ``key`` is the full key, a bare name or a spec.
        """
        name = self.keys.counter_name(key)
        self.counters.bump(f"rejected:{name}")
        self.rlog.warning(f"reject:{name}", f"rejected input on {name}: {reason}")

    # -- status
    def status(self) -> dict:
        return {
            "service": self.name,
            "robot": self.runtime.robot,
            "uptime_s": round(time.monotonic() - self.started_monotonic, 3),
            "config": {self.cfg.SECTION: self.cfg.to_dict()},
            "runtime": {
                "mode": self.runtime.mode,
                "connect": self.runtime.connect,
                "listen": self.runtime.listen,
            },
            "counters": self.counters.snapshot(),
            **self.extra_status(),
        }

    def _on_config_query(self, query: zenoh.Query) -> None:
        fmt = query.parameters.get("format")
        body = self.status()
        if fmt == "json":
            query.reply(
                query.key_expr,
                json.dumps(body, default=str),
                encoding=zenoh.Encoding("application/json"),
            )
        else:
            query.reply(
                query.key_expr,
                msgpack.packb(body, use_bin_type=True, default=str),
                encoding=zenoh.Encoding(ENCODING),
            )

    # -- lifecycle
    def start(self) -> None:
        """Open the session and declare everything; returns at once."""
        self.session = zenoh.open(zenoh_config(self.runtime))
        try:
            self.token = self.session.liveliness().declare_token(self.keys.alive(self.name))
            self.queryable(self.keys.config(self.name), self._on_config_query)
            self.setup()
            for t in self._threads:
                if t.ident is None:
                    t.start()
        except BaseException:
            self.close()
            raise
        self.log.info("%s up as %s on robot %r", self.name, self.runtime.mode, self.runtime.robot)

    def close(self) -> None:
        """Stop threads, run teardown, close the session. Safe to call twice."""
        self.stop_event.set()
        for t in self._threads:
            if t.ident is not None and t is not threading.current_thread():
                t.join(timeout=1.0)
        if self.session is None:
            return
        try:
            self.teardown()
        except Exception:
            self.log.exception("teardown failed")
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:
                pass
        self._entities.clear()
        try:
            self.session.close()
        except Exception:
            pass
        self.session = None
        self.log.info("%s stopped", self.name)

    def run_forever(self) -> None:
        self.start()
        try:
            while not self.stop_event.wait(0.2):
                pass
        finally:
            self.close()


class Publisher:
    """A declared publisher of one registry key; ``publish`` fills in stamp and seq.

    ``publish(**fields)`` builds the key's message with ``stamp`` (default: now, wall
    clock) and ``seq`` (default: this publisher's own counter, 1, 2, ...; give it to
    repeat a source's seq, as derived messages do), encodes it once and puts it.
    ``make(**fields)`` builds it the same way without putting it; ``send(msg)`` puts a
    message built elsewhere. ``publish`` and ``send`` count on ``outputs``.
    """

    __slots__ = ("pub", "spec", "key", "_cls", "_put", "_tx", "_seq")

    def __init__(self, pub, spec: KeySpec, key: str, counters: Counters):
        self.pub, self.spec, self.key = pub, spec, key
        # bound once: the 1 kHz force goes through here (no per-message lookups)
        self._cls, self._put, self._tx = spec.message, pub.put, counters.tx
        self._seq = itertools.count(1)  # next() is atomic: several threads may publish

    def make(self, *, stamp: float | None = None, seq: int | None = None, **fields) -> Message:
        """The message ``publish`` would put, stamped and numbered, not yet put: for a
        caller that must note what it sends before its own subscriber can see it."""
        return self._cls(
            stamp=now_s() if stamp is None else stamp,
            seq=next(self._seq) if seq is None else seq,
            **fields,
        )

    def publish(self, *, stamp: float | None = None, seq: int | None = None, **fields) -> Message:
        msg = self.make(stamp=stamp, seq=seq, **fields)
        self._put(msg.encode())
        self._tx(self.key)
        return msg

    def send(self, msg: Message) -> None:
        if type(msg) is not self._cls:
            raise TypeError(f"{self.key} carries {self._cls.__name__}, not {type(msg).__name__}")
        self._put(msg.encode())
        self._tx(self.key)


# --------------------------------------------------------------------------- entry point


def setup_logging(level: str, name: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format=f"%(asctime)s %(levelname).1s [{name}] %(name)s: %(message)s",
        stream=sys.stderr,
    )


def install_stop_signals(stop: threading.Event) -> None:
    def handler(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def parse_service_args(
    description: str,
    config_cls,
    argv=None,
    extra: Callable[[argparse.ArgumentParser], None] | None = None,
    prog: str | None = None,
):
    """Flags and config of a service; errors exit 2 naming ``prog`` (the service)."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_runtime_args(parser)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=JSON",
        help="override one config field, e.g. --set gamma=0.5",
    )
    if extra:
        extra(parser)
    args = parser.parse_args(argv)
    try:
        overrides = field_overrides(args.set)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        cfg, rt = load_service_config(config_cls, args.config, overrides, runtime_overrides(args))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: config error: {exc}\n")
    return args, cfg, rt


def run_service(
    node_cls: type[Service],
    config_cls,
    argv=None,
    description: str | None = None,
    extra_args: Callable | None = None,
    make_node: Callable | None = None,
) -> int:
    """``python -m services.<name>``: parse flags, load config, run until a signal."""
    args, cfg, rt = parse_service_args(
        description or node_cls.__doc__ or node_cls.name,
        config_cls,
        argv,
        extra_args,
        prog=node_cls.name,
    )
    setup_logging(rt.log_level, node_cls.name)
    try:
        node = make_node(cfg, rt, args) if make_node else node_cls(cfg, rt)
    except ConfigError as exc:  # a flag that changes the config after it was loaded
        sys.stderr.write(f"{node_cls.name}: config error: {exc}\n")
        return 2
    install_stop_signals(node.stop_event)
    try:
        node.run_forever()
    except zenoh.ZError as exc:
        logging.getLogger(f"ame.{node.name}").error(
            "%s: Zenoh failed (connect: %s): %s",
            node.name,
            ", ".join(rt.connect) or "none",
            zenoh_error_text(exc),
        )
        return 1
    return 0
