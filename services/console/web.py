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

A request whose Host header is not this server (DNS rebinding) gets 403; a POST must be
``application/json`` (so another web site cannot post a plain form) and, when the browser
sends an Origin, come from this server.
"""

from __future__ import annotations

import json
import logging
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

STATIC_DIR = Path(__file__).with_name("static")
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/console.js": ("console.js", "text/javascript; charset=utf-8"),
          "/console.css": ("console.css", "text/css; charset=utf-8")}
MAX_BODY = 4096

log = logging.getLogger("ame.console.http")


class ConsoleServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, node, host: str, port: int):
        super().__init__((host, port), ConsoleHandler)
        self.node = node
        self.allowed_hosts = allowed_hosts(host, self.server_address[1],
                                           node.cfg.allowed_hosts)


def allowed_hosts(host: str, port: int, extra) -> set[str]:
    names = {"127.0.0.1", "localhost", "[::1]", *extra}
    if host not in ("0.0.0.0", "::", ""):
        names.add(f"[{host}]" if ":" in host else host)
    return {f"{n}:{port}" for n in names} | ({"*"} if "*" in extra else set())


def make_server(node, host: str, port: int) -> ConsoleServer:
    return ConsoleServer(node, host, port)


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
        self._send(status, json.dumps(obj, default=str, allow_nan=False).encode(),
                   "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    # ------------------------------------------------------------------ GET
    def do_GET(self):  # noqa: N802 - http.server's naming
        if not self._host_ok():
            return self._error(HTTPStatus.FORBIDDEN, "unexpected Host header")
        url = urlsplit(self.path)
        node = self.server.node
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
        from services.console.node import UNCHANGED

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
        return self._send(HTTPStatus.OK, jpeg, "image/jpeg",
                          {"X-Frame-Seq": str(seq), "X-Frame-Age-Ms": f"{age_ms:.1f}",
                           "X-Wait-Ms": f"{waited_ms:.1f}"})

    # ------------------------------------------------------------------ POST
    def _body(self) -> dict:
        from services.console.node import RequestError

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
        from services.console.node import RequestError

        if not self._host_ok() or not self._origin_ok():
            self.close_connection = True  # the body was not read
            return self._error(HTTPStatus.FORBIDDEN, "cross-site request refused")
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            self.close_connection = True
            return self._error(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "POST application/json")
        node = self.server.node
        routes = {"/api/input": node.browser_input,
                  "/api/mode": lambda b: node.set_mode(b.get("mode")),
                  "/api/sim": lambda b: node.sim_command(b.get("command"))}
        path = urlsplit(self.path).path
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
