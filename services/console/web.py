"""The console's HTTP side: stdlib http.server, JSON polling (no extra dependency).

Routes
  GET  /                 the page (static/index.html, console.js, console.css)
  GET  /api/state        everything the page shows, as JSON (polled ~10 Hz)
  GET  /camera.jpg       newest camera frame as JPEG; ``?overlay=1`` blends the saliency (on the
                         frame it was computed from); ``?after=SEQ`` waits up to 1 s for a frame
                         other than SEQ (204 if none); headers X-Frame-Seq, X-Frame-Age-Ms
                         (arrival -> served), X-Wait-Ms; 503 before any frame
  GET  /map.png          top-down occupancy + attentiveness + robot + force, PNG
  POST /api/input        {"x": -1..1, "y": -1..1, "source": "keyboard"|"gamepad"} or
                         {"release": true}; the browser device backend (drive: true only)
  POST /api/mode         {"mode": "amgpf"|"gpf"|"lh"}  -> haptics/mode
  POST /api/sim          {"command": "reset"|"start"|"stop"} -> sim/control
  GET  /login            the login page (off loopback)
  POST /api/login        {"token": "..."} -> sets the token cookie

Under load and bad input: a listen backlog of ``BACKLOG`` (the standard library's is 5), at
most ``MAX_CONNECTIONS`` connections served at once (more wait in the backlog), a request's
line, headers and body must arrive within ``REQUEST_TIMEOUT_S`` (else the connection is
closed), a body that is not a small JSON object gets 400 with the reason (``Content-Length``
not a number, numbers longer than ``MAX_INT_DIGITS`` digits, nesting deeper than Python
parses), a client whose token was wrong ``AuthThrottle.burst`` times gets 429 until its
allowance refills, and a client that goes away early is counted (``http_disconnects``) and
logged at debug level, not as a traceback.

A request whose Host header is not this server (DNS rebinding) gets 403; a POST must be
``application/json`` (so another web site cannot post a plain form) and, when the browser
sends an Origin, come from this server.

Off loopback (``host`` not 127.x / ::1 / localhost) every request needs the console's token,
as the header ``X-AME-Token``, as ``Authorization: Bearer ...`` or as the cookie that the login
page sets; without it everything except the login page gets 401 and nothing is published.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import math
import queue
import socket
import sys
import threading
import time
from collections import OrderedDict
from http import HTTPStatus
from http.cookies import CookieError, SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

STATIC_DIR = Path(__file__).with_name("static")
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/console.js": ("console.js", "text/javascript; charset=utf-8"),
    "/console.css": ("console.css", "text/css; charset=utf-8"),
    "/session.js": ("session.js", "text/javascript; charset=utf-8"),
}
MAX_BODY = 4096
BACKLOG = 1024  # listen queue; the kernel caps it at net.core.somaxconn
MAX_CONNECTIONS = 512  # connections served at once (a thread each); more wait in the backlog
REQUEST_TIMEOUT_S = 10.0  # a request's line, headers and body must arrive within this
MAX_INT_DIGITS = 40  # a JSON integer longer than this is refused (no input needs one)
TOKEN_HEADER = "X-AME-Token"
TOKEN_COOKIE = "ame_console_token"
LOGIN_PAGE = "login.html"

log = logging.getLogger("ame.console.http")
UNCHANGED = "unchanged"  # camera_jpeg: no newer frame within the wait (a 204 reply)


class RequestError(ValueError):
    """A bad request from the page; the message goes back as a 400."""


class AuthThrottle:
    """Failed token checks per client address, as a leaky allowance.

    A client starts with ``burst`` wrong tokens it may send; each one uses one up and one comes
    back every ``refill_s``. While it has none left, every request of its that carries a token
    (or a login) gets 429 with ``Retry-After`` and its token is not even compared, so guessing
    runs at one try per ``refill_s`` at most. ``clock`` is injectable (tests). At most
    ``max_clients`` addresses are remembered (the oldest is forgotten first).
    """

    def __init__(
        self, burst: int = 5, refill_s: float = 1.0, clock=time.monotonic, max_clients=4096
    ):
        self.burst = burst
        self.refill_s = refill_s
        self.clock = clock
        self.max_clients = max_clients
        self._lock = threading.Lock()
        self._left: OrderedDict[str, tuple[float, float]] = OrderedDict()  # client: (left, at)

    def _allowance(self, client: str, now: float) -> float:
        left, at = self._left.get(client, (float(self.burst), now))
        return min(float(self.burst), left + (now - at) / self.refill_s)

    def retry_after_s(self, client: str) -> float | None:
        """None when ``client`` may try a token now, else the seconds until it may."""
        with self._lock:
            left = self._allowance(client, self.clock())
        return None if left >= 1.0 else (1.0 - left) * self.refill_s

    def failed(self, client: str) -> None:
        """``client`` sent a wrong token."""
        with self._lock:
            now = self.clock()
            self._left[client] = (self._allowance(client, now) - 1.0, now)
            self._left.move_to_end(client)
            while len(self._left) > self.max_clients:
                self._left.popitem(last=False)


class ConsoleServer(ThreadingHTTPServer):
    """ThreadingHTTPServer with a real backlog, a pool of at most ``max_connections`` threads
    (grown on demand, kept) and a deadline for each request's head and body (a watchdog
    thread shuts a late one down).

    The pool matters under a crowd: starting a thread per connection makes the accept loop
    wait until the new thread runs, which with a few hundred busy threads in one interpreter
    can take long; handing the connection to a waiting pool thread is a queue put.
    ``max_connections=None`` is the standard library's way (a new thread per connection,
    no bound), kept for the benchmark's old configuration.
    """

    daemon_threads = True
    block_on_close = False  # closing does not wait for a slow client's thread
    allow_reuse_address = True

    def __init__(
        self,
        node,
        host: str,
        port: int,
        token: str | None = None,
        *,
        backlog: int = BACKLOG,
        max_connections: int | None = MAX_CONNECTIONS,
        request_timeout_s: float | None = REQUEST_TIMEOUT_S,
    ):
        self.request_queue_size = backlog  # read by server_activate (listen)
        self.request_timeout_s = request_timeout_s  # None: wait for ever (the old behaviour)
        self.max_connections = max_connections
        self._slots = (
            None if max_connections is None else threading.BoundedSemaphore(max_connections)
        )
        self._queue: queue.SimpleQueue = queue.SimpleQueue()  # accepted, for the pool
        self._pool_lock = threading.Lock()
        self._workers = 0
        self._idle = 0
        self._reading: dict = {}  # connection -> deadline of the request being read
        self._expired: set = set()
        self._watch_lock = threading.Lock()
        self._closed = threading.Event()
        super().__init__((host, port), ConsoleHandler)
        self.node = node
        self.token = token  # None: no token needed (bound to loopback)
        self.allowed_hosts = allowed_hosts(host, self.server_address[1], node.cfg.allowed_hosts)
        self.throttle = AuthThrottle()
        self._watchdog = threading.Thread(
            target=self._watch_deadlines, name="console:http-deadlines", daemon=True
        )
        self._watchdog.start()

    # -- connections at once
    def process_request(self, request, client_address):
        if self._slots is not None and not self._slots.acquire(timeout=1.0):
            self.node.count("http_busy")  # every slot held for a second: let this one go
            self.shutdown_request(request)
            return
        if self.max_connections is None:
            return super().process_request(request, client_address)  # a thread of its own
        self._queue.put((request, client_address))
        with self._pool_lock:
            grow = self._idle < self._queue.qsize() and self._workers < self.max_connections
            if grow:
                self._workers += 1
        if grow:
            name = f"console:http:{self.server_address[1]}"
            threading.Thread(target=self._work, name=name, daemon=True).start()
        return None

    def _work(self) -> None:
        while True:
            with self._pool_lock:
                self._idle += 1
            item = self._queue.get()
            with self._pool_lock:
                self._idle -= 1
            if item is None:  # server_close
                return
            self.process_request_thread(*item)

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._watch_lock:
                self._reading.pop(request, None)
                self._expired.discard(request)
            if self._slots is not None:
                self._slots.release()

    # -- request deadlines
    def reading(self, conn) -> None:
        """``conn`` starts sending a request: it has ``request_timeout_s`` to finish it."""
        if self.request_timeout_s is not None:
            with self._watch_lock:
                self._reading[conn] = time.monotonic() + self.request_timeout_s

    def received(self, conn) -> bool:
        """The request on ``conn`` is read; False if its deadline had passed (it was cut)."""
        with self._watch_lock:
            self._reading.pop(conn, None)
            return conn not in self._expired

    def _watch_deadlines(self) -> None:
        while not self._closed.wait(0.05 if (self.request_timeout_s or 1) < 1 else 0.25):
            now = time.monotonic()
            with self._watch_lock:
                late = [c for c, t in self._reading.items() if now > t]
                for c in late:
                    del self._reading[c]
                    self._expired.add(c)
            for c in late:
                self.node.count("http_timeouts")
                log.debug("dropped a request not sent within %s s", self.request_timeout_s)
                try:
                    c.shutdown(socket.SHUT_RDWR)  # the handler's blocked read returns at once
                except OSError:
                    pass

    def serve_until(self, stop: threading.Event, poll_s: float = 0.2) -> None:
        """Accept and serve until ``stop`` is set (checked every ``poll_s``)."""
        self.timeout = poll_s
        while not stop.is_set():
            self.handle_request()

    def server_close(self) -> None:
        self._closed.set()
        super().server_close()
        for _ in range(self._workers):
            self._queue.put(None)

    # -- errors outside the handlers' own
    def handle_error(self, request, client_address):
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            self.node.count("http_disconnects")  # the client went away: routine
            log.debug("client %s went away: %r", client_address[0], exc)
            return
        self.node.count("http_errors")
        self.node.rlog.warning(
            "http-error",
            f"request from {client_address[0]} failed: {exc.__class__.__name__}: {exc}",
        )
        log.debug("request traceback", exc_info=True)


def is_loopback(host: str) -> bool:
    """True for a bind address only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    if host.lower() in ("localhost", "localhost.", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a name: it may resolve to anything


def _own_names() -> set[str]:
    """This machine's host name and addresses: what a browser elsewhere puts in ``Host``."""
    names: set[str] = set()
    try:
        hostname = socket.gethostname()
        names |= {hostname, socket.getfqdn()}
        names |= set(socket.gethostbyname_ex(hostname)[2])
    except OSError:
        pass
    return {n for n in names if n}


def allowed_hosts(host: str, port: int, extra) -> set[str]:
    names = {"127.0.0.1", "localhost", "[::1]", *extra}
    if host not in ("0.0.0.0", "::", ""):
        names.add(f"[{host}]" if ":" in host else host)
    else:  # every interface: the names this machine goes by
        names |= {f"[{n}]" if ":" in n else n for n in _own_names()}
    return {f"{n}:{port}" for n in names} | ({"*"} if "*" in extra else set())


def presented_token(headers) -> str | None:
    """The token a request carries: X-AME-Token, Authorization: Bearer, or the cookie."""
    value = headers.get(TOKEN_HEADER)
    if value:
        return value.strip()
    auth = headers.get("Authorization", "")
    if auth[:7].lower() == "bearer ":
        return auth[7:].strip()
    for raw in headers.get_all("Cookie") or []:
        try:
            jar = SimpleCookie(raw)
        except CookieError:
            continue
        if TOKEN_COOKIE in jar:
            return jar[TOKEN_COOKIE].value
    return None


def token_matches(presented: str | None, token: str) -> bool:
    return presented is not None and hmac.compare_digest(presented.encode(), token.encode())


def make_server(node, host: str, port: int, token: str | None = None, **limits) -> ConsoleServer:
    """The console's server; ``limits`` override ConsoleServer's backlog, max_connections
    and request_timeout_s (the benchmark's old configuration, tests)."""
    return ConsoleServer(node, host, port, token, **limits)


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise RequestError(f"a number longer than {MAX_INT_DIGITS} digits")
    return int(text)


def parse_body(raw: bytes) -> dict:
    """A POST body: a JSON object, or RequestError saying why not."""
    try:
        body = json.loads(raw or b"{}", parse_int=_parse_int)
    except RequestError:
        raise
    except RecursionError:
        raise RequestError("body is nested too deeply") from None
    except ValueError:
        raise RequestError("body is not JSON") from None
    if not isinstance(body, dict):
        raise RequestError("body must be a JSON object")
    return body


def content_length(value: str | None) -> int:
    """The Content-Length header as a byte count (0 when absent), or RequestError."""
    if value is None:
        return 0
    text = value.strip()
    if not (text.isascii() and text.isdigit()) or len(text) > 12:
        raise RequestError(f"Content-Length: must be a byte count (got {text[:20]!r})")
    return int(text)


class ConsoleHandler(BaseHTTPRequestHandler):
    server: ConsoleServer
    protocol_version = "HTTP/1.1"
    _retry_after: float | None = None  # set by _throttled: this client must wait so long

    def setup(self):
        super().setup()
        limit = self.server.request_timeout_s
        if limit is not None:  # each read and write, as a backstop to the deadline
            self.connection.settimeout(2 * limit)

    def log_message(self, fmt, *args):  # http.server prints to stderr otherwise
        log.debug("%s " + fmt, self.address_string(), *args)

    def handle_one_request(self):
        self.server.reading(self.connection)  # the deadline for this request's head and body
        super().handle_one_request()

    def _received(self) -> bool:
        """The request is read; False (and the connection is closed) if it came too late."""
        if self.server.received(self.connection):
            return True
        self.close_connection = True
        return False

    # ------------------------------------------------------------------ checks
    def _host_ok(self) -> bool:
        allowed = self.server.allowed_hosts
        return "*" in allowed or self.headers.get("Host", "") in allowed

    def _origin_ok(self) -> bool:
        origin = self.headers.get("Origin")
        if origin is None:
            return True
        allowed = self.server.allowed_hosts
        return "*" in allowed or urlsplit(origin).netloc in allowed

    def _authorized(self) -> bool:
        self._retry_after = None
        token = self.server.token
        if token is None:
            return True
        presented = presented_token(self.headers)
        if presented is None:
            return False
        if self._throttled():
            return False
        if token_matches(presented, token):
            return True
        self.server.throttle.failed(self.client_address[0])
        return False

    def _throttled(self) -> bool:
        """True when this client used up its wrong tokens (AuthThrottle); then it is told
        so with a 429 and ``_unauthorized`` answers with that."""
        self._retry_after = self.server.throttle.retry_after_s(self.client_address[0])
        return self._retry_after is not None

    def _too_many(self):
        node = self.server.node
        node.count("http_throttled")
        node.rlog.warning(
            "throttle", f"throttled {self.client_address[0]}: too many wrong console tokens"
        )
        self.close_connection = True
        return self._send(
            HTTPStatus.TOO_MANY_REQUESTS,
            json.dumps({"error": "too many wrong tokens; wait and try again"}).encode(),
            "application/json",
            {"Retry-After": str(max(1, math.ceil(self._retry_after or 1)))},
        )

    def _unauthorized(self):
        if self._retry_after is not None:
            return self._too_many()
        node = self.server.node
        node.count("http_unauthorized")
        node.rlog.warning(
            "auth",
            f"refused a request without the console token from "
            f"{self.client_address[0]} ({self.command} {self.path[:80]})",
        )
        if self.command == "POST":
            self.close_connection = True  # the body was not read
        if "text/html" in self.headers.get("Accept", "") and self.command != "POST":
            return self._login_page(HTTPStatus.UNAUTHORIZED)
        return self._send(
            HTTPStatus.UNAUTHORIZED,
            json.dumps(
                {"error": f"this console needs its token: log in at /login, or send {TOKEN_HEADER}"}
            ).encode(),
            "application/json",
            {"WWW-Authenticate": 'Bearer realm="ame-console"'},
        )

    def _login_page(self, status: int):
        return self._send(
            status, (STATIC_DIR / LOGIN_PAGE).read_bytes(), "text/html; charset=utf-8"
        )

    def _login(self, body: dict) -> None:
        token = self.server.token
        if token is None:
            return self._json(HTTPStatus.OK, {"ok": True, "token_required": False})
        given = body.get("token")
        if not isinstance(given, str):
            raise RequestError("token: must be a string")
        if self._throttled():
            return self._too_many()
        if not token_matches(given.strip(), token):
            self.server.throttle.failed(self.client_address[0])
            node = self.server.node
            node.count("http_bad_logins")
            node.rlog.warning("login", f"wrong console token from {self.client_address[0]}")
            return self._error(HTTPStatus.UNAUTHORIZED, "wrong token")
        cookie = f"{TOKEN_COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict"
        self._send(HTTPStatus.OK, b'{"ok": true}', "application/json", {"Set-Cookie": cookie})

    # ------------------------------------------------------------------ replies
    def _send(self, status: int, body: bytes, ctype: str, headers: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj) -> None:
        self._send(
            status, json.dumps(obj, default=str, allow_nan=False).encode(), "application/json"
        )

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    # ------------------------------------------------------------------ GET
    def do_GET(self):  # noqa: N802 - http.server's naming
        if not self._received():
            return None
        if not self._host_ok():
            return self._error(HTTPStatus.FORBIDDEN, "unexpected Host header")
        url = urlsplit(self.path)
        node = self.server.node
        if url.path == "/login":
            if self.server.token is None:  # nothing to log in to
                return self._send(HTTPStatus.SEE_OTHER, b"", "text/plain", {"Location": "/"})
            return self._login_page(HTTPStatus.OK)
        if not self._authorized():
            return self._unauthorized()
        try:
            if url.path in STATIC:
                name, ctype = STATIC[url.path]
                return self._send(HTTPStatus.OK, (STATIC_DIR / name).read_bytes(), ctype)
            if url.path == "/api/state":
                return self._json(HTTPStatus.OK, node.state())
            if url.path == "/camera.jpg":
                return self._camera(node, parse_qs(url.query))
            if url.path == "/map.png":
                return self._send(HTTPStatus.OK, node.map_png(), "image/png")
        except (ConnectionError, TimeoutError):
            raise  # the client went away: ConsoleServer.handle_error notes it quietly
        except Exception as exc:  # a page request must never take the console down
            node.count("http_errors")
            node.rlog.warning("http", f"GET {url.path} failed: {exc.__class__.__name__}: {exc}")
            return self._error(HTTPStatus.INTERNAL_SERVER_ERROR, exc.__class__.__name__)
        return self._error(HTTPStatus.NOT_FOUND, f"no such page {url.path}")

    do_HEAD = do_GET

    def _camera(self, node, query: dict):
        overlay = query.get("overlay", ["0"])[0] in ("1", "true")
        after = query.get("after", [None])[0]
        try:
            after = None if after is None else int(after)
        except ValueError:
            return self._error(HTTPStatus.BAD_REQUEST, "after: must be a frame seq")
        got = node.camera_jpeg(overlay, after)
        if got is None:
            return self._error(HTTPStatus.SERVICE_UNAVAILABLE, "no camera frame yet")
        if got == UNCHANGED:
            return self._send(HTTPStatus.NO_CONTENT, b"", "image/jpeg")
        jpeg, seq, age_ms, waited_ms = got
        return self._send(
            HTTPStatus.OK,
            jpeg,
            "image/jpeg",
            {
                "X-Frame-Seq": str(seq),
                "X-Frame-Age-Ms": f"{age_ms:.1f}",
                "X-Wait-Ms": f"{waited_ms:.1f}",
            },
        )

    # ------------------------------------------------------------------ POST
    def _body(self) -> dict:
        try:
            length = content_length(self.headers.get("Content-Length"))
        except RequestError:
            self.close_connection = True  # where the body ends is unknown
            raise
        if length > MAX_BODY:
            self.close_connection = True
            raise RequestError(f"body larger than {MAX_BODY} bytes")
        raw = self.rfile.read(length) if length > 0 else b""
        if not self._received() or len(raw) < length:
            raise ConnectionAbortedError("the body did not arrive in time")
        return parse_body(raw)

    def do_POST(self):  # noqa: N802
        if not self._host_ok() or not self._origin_ok():
            self.close_connection = True  # the body was not read
            return self._error(HTTPStatus.FORBIDDEN, "cross-site request refused")
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            self.close_connection = True
            return self._error(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "POST application/json")
        node = self.server.node
        path = urlsplit(self.path).path
        if path == "/api/login":
            try:
                return self._login(self._body())
            except RequestError as exc:
                node.count("http_bad_requests")
                return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        if not self._authorized():
            return self._unauthorized()  # driving, modes, trial: refused
        routes = {
            "/api/input": node.browser_input,
            "/api/mode": lambda b: node.set_mode(b.get("mode")),
            "/api/sim": lambda b: node.sim_command(b.get("command")),
            "/api/session": node.session_act,  # the people session: ready, tlx, abort
        }
        if path not in routes:
            self.close_connection = True
            return self._error(HTTPStatus.NOT_FOUND, f"no such endpoint {path}")
        try:
            return self._json(HTTPStatus.OK, routes[path](self._body()))
        except RequestError as exc:
            node.count("http_bad_requests")
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except (ConnectionError, TimeoutError):
            raise  # the client went away: ConsoleServer.handle_error notes it quietly
        except Exception as exc:
            node.count("http_errors")
            node.rlog.warning("http", f"POST {path} failed: {exc.__class__.__name__}: {exc}")
            return self._error(HTTPStatus.INTERNAL_SERVER_ERROR, exc.__class__.__name__)
