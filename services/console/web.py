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
import socket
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
}
MAX_BODY = 4096
TOKEN_HEADER = "X-AME-Token"
TOKEN_COOKIE = "ame_console_token"
LOGIN_PAGE = "login.html"

log = logging.getLogger("ame.console.http")
UNCHANGED = "unchanged"  # camera_jpeg: no newer frame within the wait (a 204 reply)


class RequestError(ValueError):
    """A bad request from the page; the message goes back as a 400."""


class ConsoleServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, node, host: str, port: int, token: str | None = None):
        super().__init__((host, port), ConsoleHandler)
        self.node = node
        self.token = token  # None: no token needed (bound to loopback)
        self.allowed_hosts = allowed_hosts(host, self.server_address[1], node.cfg.allowed_hosts)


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


def make_server(node, host: str, port: int, token: str | None = None) -> ConsoleServer:
    return ConsoleServer(node, host, port, token)


class ConsoleHandler(BaseHTTPRequestHandler):
    server: ConsoleServer
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):  # http.server prints to stderr otherwise
        log.debug("%s " + fmt, self.address_string(), *args)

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
        token = self.server.token
        return token is None or token_matches(presented_token(self.headers), token)

    def _unauthorized(self):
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
        if not token_matches(given.strip(), token):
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
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY:
            self.close_connection = True
            raise RequestError(f"body larger than {MAX_BODY} bytes")
        raw = self.rfile.read(length) if length > 0 else b""
        try:
            body = json.loads(raw or b"{}")
        except ValueError:
            raise RequestError("body is not JSON") from None
        if not isinstance(body, dict):
            raise RequestError("body must be a JSON object")
        return body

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
                return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        if not self._authorized():
            return self._unauthorized()  # driving, modes, trial: refused
        routes = {
            "/api/input": node.browser_input,
            "/api/mode": lambda b: node.set_mode(b.get("mode")),
            "/api/sim": lambda b: node.sim_command(b.get("command")),
        }
        if path not in routes:
            self.close_connection = True
            return self._error(HTTPStatus.NOT_FOUND, f"no such endpoint {path}")
        try:
            return self._json(HTTPStatus.OK, routes[path](self._body()))
        except RequestError as exc:
            node.count("http_bad_requests")
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except Exception as exc:
            node.count("http_errors")
            node.rlog.warning("http", f"POST {path} failed: {exc.__class__.__name__}: {exc}")
            return self._error(HTTPStatus.INTERNAL_SERVER_ERROR, exc.__class__.__name__)
