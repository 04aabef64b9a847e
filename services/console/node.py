"""Operator console: a local web page with the robot's view, the maps and browser driving.

Reads
  ame/{robot}/camera/rgbd         RgbdFrame         first-person view (newest only)
  ame/{robot}/saliency            SaliencyMap       optional overlay (newest only)
  ame/{robot}/map/occupancy       OccupancyGrid     top-down view (newest only)
  ame/{robot}/map/attentiveness   AttentivenessMap  top-down tint (newest only)
  ame/{robot}/odom                Odometry          robot pose and heading
  ame/{robot}/haptics/force       HapticForce       force arrow, haptic mode, gamepad rumble
  ame/{robot}/haptics/mode        HapticModeCommand (or plain text) last commanded mode
  ame/{robot}/device/state        DeviceState       the device that drives
  ame/{robot}/cmd_vel             VelocityCommand   what the robot is told
  ame/{robot}/sim/events          SimEvent          trial progress, collisions, geometry
  ame/{robot}/alive/*             liveliness        which services are up
  ame/{robot}/config/sim          (get)             geometry and progress, until known
Writes
  ame/{robot}/haptics/mode        HapticModeCommand page buttons
  ame/{robot}/sim/control         SimCommand        reset / start / stop buttons
  ame/{robot}/alive/console       liveliness token; config/console answers get
With a people session (``ame people``, ame/people_live.py) the page also shows
the session (the next system's letter, the participant's go, the NASA-TLX) through
``session.view()`` and ``session.act(body)``, and never a system's name: the haptic mode
is left out of the state and the mode and trial buttons are refused (the session sets
them). With ``drive: true`` it also runs the browser device (drive.py, service ``device-browser``):
the device's own DeviceStep on the page's input, publishing ame/{robot}/cmd_vel and
ame/{robot}/device/state under the device service's safety rules

HTTP (web.py), bound to console.host:console.port (default 127.0.0.1:8080): the page, its
state as JSON, the camera as JPEG and the top-down view as PNG, and the input endpoints.
Bound off loopback, every request needs a token (console.token, or one generated at start
and printed in the log); the config reply shows only whether one is set.
"""

from __future__ import annotations

import math
import secrets
import threading
import time

import msgpack
import zenoh

from common.geometry import yaw_from_quaternion
from common.runtime import Service
from common.schema import (
    HAPTIC_MODES,
    AttentivenessMap,
    DeviceState,
    HapticForce,
    HapticModeCommand,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SaliencyMap,
    SimEvent,
    VelocityCommand,
)
from services.console import core
from services.console.config import ConsoleConfig
from services.console.drive import BrowserDevice
from services.console.web import UNCHANGED, RequestError, is_loopback, make_server
from services.device.browser import BrowserBackend, BrowserInputError

EXPECTED_SERVICES = ("sim", "saliency", "mapper", "memory", "haptics", "device")
SIM_COMMANDS = ("reset", "start", "stop")
RECENT_FRAMES = 16  # frames kept to pair a late saliency map with its own frame


class ConsoleUnavailable(RuntimeError):
    """The HTTP server cannot start (port in use, address not here)."""


class ConsoleNode(Service):
    name = "console"

    def __init__(self, cfg: ConsoleConfig, runtime=None, session=None):
        super().__init__(cfg, runtime)
        self.people = session  # view() -> dict, act(body) -> dict; None: no session
        self._lock = threading.Lock()
        self._img_lock = threading.Lock()
        c = cfg
        self.streams = {
            "camera": core.StreamStats(c.camera_stale_s),
            "saliency": core.StreamStats(c.saliency_stale_s),
            "odom": core.StreamStats(c.odom_stale_s),
            "occupancy": core.StreamStats(c.occupancy_stale_s),
            "attentiveness": core.StreamStats(c.attentiveness_stale_s),
            "force": core.StreamStats(c.force_stale_s),
            "device": core.StreamStats(c.device_stale_s),
            "cmd_vel": core.StreamStats(c.cmd_vel_stale_s),
        }
        self.saliency_latency = core.SeqLatency()
        self.trial = core.TrialView()
        self.services: dict[str, dict] = {}
        self._frame: RgbdFrame | None = None
        self._saliency: SaliencyMap | None = None
        self._recent: tuple = ()  # (frame, arrival) by age, newest last; replaced whole
        self._waiters_lock = threading.Lock()
        self._waiters: list[threading.Event] = []  # long-polls waiting for the next image
        self._occupancy: OccupancyGrid | None = None
        self._attentiveness: AttentivenessMap | None = None
        self._odom: dict | None = None
        self._force: HapticForce | None = None
        self._device: DeviceState | None = None
        self._cmd: VelocityCommand | None = None
        self._mode_commanded: str | None = None
        self._att_summary: dict | None = None
        self._jpeg_cache: dict = {}
        self._map_cache: tuple[float, bytes] | None = None
        self.browser: BrowserBackend | None = None
        self.device: BrowserDevice | None = None
        self.httpd = None
        self.http_port: int | None = None
        self.http_token: str | None = None  # None: bound to loopback, no token needed
        self.http_token_generated = False

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        if not is_loopback(self.cfg.host):
            self.http_token = self.cfg.token or secrets.token_urlsafe(24)
            self.http_token_generated = not self.cfg.token
        k = self.keys
        for key, handler in (
            (k.camera_rgbd, self.on_camera),
            (k.saliency, self.on_saliency),
            (k.map_occupancy, self.on_occupancy),
            (k.map_attentiveness, self.on_attentiveness),
            (k.odom, self.on_odom),
            (k.haptics_force, self.on_force),
            (k.haptics_mode, self.on_mode),
            (k.device_state, self.on_device),
            (k.cmd_vel, self.on_cmd),
            (k.sim_events, self.on_sim_event),
        ):
            self.subscribe(key, handler)  # frames and maps: newest only (the registry)
        self._entities.append(
            self.session.liveliness().declare_subscriber(k.alive_all, self.on_alive, history=True)
        )
        self.pub_mode = self.publisher(k.haptics_mode)
        self.pub_control = self.publisher(k.sim_control)
        self.every(self.cfg.sim_query_period_s, self.query_sim, "console:sim-query")
        try:
            self.httpd = make_server(self, self.cfg.host, self.cfg.port, self.http_token)
        except OSError as exc:
            raise ConsoleUnavailable(
                f"cannot serve on http://{self.cfg.host}:{self.cfg.port}: "
                f"{exc.strerror or exc} (another console? try --port)"
            ) from None
        self.http_port = self.httpd.server_address[1]
        if self.cfg.drive:
            self._start_device()
        self.thread(self._serve, "console:http")
        self.log.info("console on http://%s:%d/", self.cfg.host, self.http_port)
        if self.http_token is not None:
            self.log.warning(
                "console is reachable beyond this machine (host %s): every request needs the "
                "token; log in at http://%s:%d/login%s",
                self.cfg.host,
                self.cfg.host,
                self.http_port,
                f" with the token {self.http_token} (made for this run; set "
                "console.token in the config for a fixed one)"
                if self.http_token_generated
                else " with console.token from the config",
            )

    def _start_device(self) -> None:
        d = self.cfg.device
        self.browser = BrowserBackend(d.workspace_m, self.cfg.input_stale_s, d.max_force_n)
        self.device = BrowserDevice(d, self.browser, self.runtime)
        self.device.start()

    def _serve(self) -> None:
        self.httpd.serve_until(self.stop_event)

    def teardown(self) -> None:
        if self.device is not None:
            self.device.close()  # zero cmd_vel, release the session
        if self.httpd is not None:
            self.httpd.server_close()
        self._wake_waiters()  # long-polls still waiting return now

    # ------------------------------------------------------------------ inputs
    def _rx(self, name: str, msg) -> float:
        now = time.monotonic()
        with self._lock:
            self.streams[name].rx(now, msg.seq, msg.stamp)
        return now

    def on_camera(self, msg: RgbdFrame, _sample) -> None:
        now = self._rx("camera", msg)
        self.saliency_latency.source(msg.seq, now)
        self._frame = msg
        self._recent = (*self._recent[1 - RECENT_FRAMES :], (msg, now))
        self._wake_waiters()

    def on_saliency(self, msg: SaliencyMap, _sample) -> None:
        now = self._rx("saliency", msg)
        self.saliency_latency.derived(msg.seq, now)
        self._saliency = msg
        self._wake_waiters()

    def _wake_waiters(self) -> None:
        """Wake the long-polls waiting now (after the new image is in place). Each waits on
        an Event of its own, so a crowd of them woken at once does not queue for one lock."""
        with self._waiters_lock:
            waiters, self._waiters = self._waiters, []
        for ev in waiters:
            ev.set()

    def on_occupancy(self, msg: OccupancyGrid, _sample) -> None:
        self._rx("occupancy", msg)
        with self._lock:
            self._occupancy = msg

    def on_attentiveness(self, msg: AttentivenessMap, _sample) -> None:
        self._rx("attentiveness", msg)
        d = msg.data
        summary = {
            "max": round(float(d.max()), 3) if d.size else 0.0,
            "cells_above_half": int((d > 0.5).sum()),
            "shape": list(d.shape),
        }
        with self._lock:
            self._attentiveness, self._att_summary = msg, summary

    def on_odom(self, msg: Odometry, _sample) -> None:
        self._rx("odom", msg)
        vx, vy = msg.linear_velocity[0], msg.linear_velocity[1]
        yaw = yaw_from_quaternion(msg.orientation)
        pose = {
            "x": msg.position[0],
            "y": msg.position[1],
            "yaw": yaw,
            "v": vx * math.cos(yaw) + vy * math.sin(yaw),
            "w": msg.angular_velocity[2],
        }
        with self._lock:
            self._odom = pose

    def on_force(self, msg: HapticForce, _sample) -> None:
        self._rx("force", msg)
        self._force = msg

    def on_mode(self, msg: HapticModeCommand, _sample) -> None:
        self._mode_commanded = msg.mode  # the message or the plain text (common.keys)

    def on_device(self, msg: DeviceState, _sample) -> None:
        self._rx("device", msg)
        self._device = msg

    def on_cmd(self, msg: VelocityCommand, _sample) -> None:
        self._rx("cmd_vel", msg)
        self._cmd = msg

    def on_sim_event(self, msg: SimEvent, _sample) -> None:
        with self._lock:
            self.trial.on_event(msg.kind, msg.data, msg.stamp)

    def on_alive(self, sample: zenoh.Sample) -> None:
        name = self.keys.service_of(str(sample.key_expr))
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self.services[name] = {"alive": alive, "since": time.monotonic()}

    def query_sim(self) -> None:
        """Geometry (and progress) from the sim's config reply, while no env_loaded was seen."""
        with self._lock:
            if self.trial.env is not None or not self.services.get("sim", {}).get("alive"):
                return
        for reply in self.session.get(self.keys.config("sim"), timeout=1.0):
            if reply.ok is None:
                continue
            body = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
            sim = body.get("sim") if isinstance(body, dict) else None
            if isinstance(sim, dict):
                with self._lock:
                    self.trial.set_env(sim.get("env"))
                    if self.trial.progress is None and isinstance(sim.get("progress"), dict):
                        self.trial.progress = sim["progress"]

    # ------------------------------------------------------------------ page actions
    def browser_input(self, body: dict) -> dict:
        if self.browser is None:
            return {"drive": False}
        if body.get("release"):
            self.browser.release()
        else:
            try:
                self.browser.set_input(body.get("x"), body.get("y"), body.get("source", "keyboard"))
            except BrowserInputError as exc:
                raise RequestError(str(exc)) from None
        return {"drive": True, "safety": self._safety()}

    def _safety(self) -> str:
        return "off" if self.device is None else self.device.safety

    def session_act(self, body: dict) -> dict:
        if self.people is None:
            raise RequestError("no people session on this console (start it with ame people)")
        try:
            return self.people.act(body)
        except ValueError as exc:  # an answer out of range, a step not open: said, not kept
            raise RequestError(str(exc)) from None

    def _blind(self) -> None:
        if self.people is not None:
            raise RequestError("a people session sets the haptic mode and the trials")

    def set_mode(self, mode) -> dict:
        self._blind()
        if mode not in HAPTIC_MODES:
            raise RequestError(f"mode: must be one of {list(HAPTIC_MODES)} (got {mode!r})")
        self.pub_mode.publish(mode=mode)
        self._mode_commanded = mode
        return {"mode": mode}

    def sim_command(self, command) -> dict:
        self._blind()
        if command not in SIM_COMMANDS:
            raise RequestError(f"command: must be one of {list(SIM_COMMANDS)} (got {command!r})")
        self.pub_control.publish(command=command)
        return {"command": command}

    # ------------------------------------------------------------------ page data
    def state(self) -> dict:
        now, wall = time.monotonic(), time.time()
        with self._lock:
            streams = {n: s.summary(now, wall) for n, s in self.streams.items()}
            services = {
                n: {"alive": v["alive"], "for_s": round(now - v["since"], 1)}
                for n, v in self.services.items()
            }
            trial = self.trial.to_dict()
            odom = self._odom
        frame, sal = self._frame, self._saliency
        expected = [
            n if n != "device" or self.device is None else self.device.name
            for n in EXPECTED_SERVICES
        ]
        for name in expected:
            services.setdefault(name, {"alive": False, "for_s": None, "never_seen": True})
        streams["saliency"]["after_camera_ms"] = self.saliency_latency.last_ms
        out = {
            "robot": self.runtime.robot,
            "wall_time": wall,
            "streams": streams,
            "services": services,
            "camera": None
            if frame is None
            else {"seq": frame.seq, "width": frame.width, "height": frame.height},
            "saliency": None if sal is None else {"seq": sal.seq, "source": sal.source},
            "odom": None if odom is None else {k: round(v, 4) for k, v in odom.items()},
            "force": self._force_state(streams["force"]["ok"]),
            "mode": {
                "commanded": self._mode_commanded,
                "active": None if self._force is None else self._force.mode,
            },
            "device": self._device_state(),
            "cmd_vel": None
            if self._cmd is None
            else {"linear": round(self._cmd.linear, 4), "angular": round(self._cmd.angular, 4)},
            "drive": self._drive_state(services),
            "trial": trial,
            "attentiveness": self._att_summary,
            "view": self._view().to_dict(),
        }
        if self.people is not None:  # the participant never sees a system's name
            out["session"] = self.people.view()
            out["mode"] = {"commanded": None, "active": None}
            if out["force"] is not None:
                out["force"]["mode"] = None
        return out

    def _force_state(self, ok: bool) -> dict | None:
        f = self._force
        if f is None:
            return None
        mag = math.hypot(*f.force)
        max_n = self.cfg.device.max_force_n
        rumble = round(min(1.0, mag / max_n), 3) if ok else 0.0
        return {
            "mode": f.mode,
            "force": [round(v, 3) for v in f.force],
            "magnitude_n": round(mag, 3),
            "status": f.status,
            "ok": ok,
            "rumble": rumble,
        }

    def _device_state(self) -> dict | None:
        d = self._device
        if d is None:
            return None
        return {
            "backend": d.backend,
            "ok": d.ok,
            "position": [round(v, 4) for v in d.position],
            "buttons": d.buttons,
        }

    def _drive_state(self, services: dict) -> dict:
        out = {
            "enabled": self.browser is not None,
            "keyboard_deflection": self.cfg.keyboard_deflection,
            "input_stale_s": self.cfg.input_stale_s,
        }
        if self.browser is None:
            return out
        age = self.browser.input_age_s()
        out.update(
            {
                "safety": self._safety(),
                "source": self.browser.source,
                "input_age_s": None if age is None else round(age, 3),
                "position": [round(v, 4) for v in self.browser.position()],
                "conflict": bool(services.get("device", {}).get("alive")),
            }
        )
        return out

    def _view(self) -> core.View:
        odom, att = self._odom, self._attentiveness
        if odom is not None:
            cx, cy = odom["x"], odom["y"]
        elif att is not None:
            h, w = att.data.shape
            cx = att.origin[0] + w * att.resolution_m / 2
            cy = att.origin[1] + h * att.resolution_m / 2
        else:
            cx = cy = 0.0
        return core.View(round(cx, 3), round(cy, 3), self.cfg.map_view_m, self.cfg.map_px)

    def _pick_frame(self, overlay: bool):
        """(frame, arrival, saliency or None) to show. With the overlay, the frame the newest
        saliency map was computed from (same seq), so the heat map sits on its own image."""
        recent = self._recent  # one snapshot: the tuple is replaced, never changed
        if not recent:
            return None, None, None
        frame, rx = recent[-1]
        sal = self._saliency
        if not overlay or sal is None or not self.streams["saliency"].ok(time.monotonic()):
            return frame, rx, None
        for f, t in reversed(recent):
            if f.seq == sal.seq:
                return f, t, sal
        return frame, rx, sal

    def camera_jpeg(self, overlay: bool, after: int | None = None, wait_s: float = 1.0):
        """(JPEG, seq, frame age in ms, waited ms) of the frame to show; None before the first
        frame. With ``after`` (the seq the page shows) it waits up to ``wait_s`` for another
        one and returns UNCHANGED if none came (long polling: frames reach the page as they
        arrive, without a request per state poll)."""
        t0 = time.monotonic()
        waiting = False
        while True:
            frame, rx, sal = self._pick_frame(overlay)
            if frame is not None and (after is None or frame.seq != after):
                break
            left = t0 + wait_s - time.monotonic()
            if after is None or left <= 0 or self.stop_event.is_set():
                return None if frame is None else UNCHANGED
            if not waiting:
                waiting = True
                self.count("camera_long_polls")  # requests that had to wait
            woken = threading.Event()
            with self._waiters_lock:
                self._waiters.append(woken)
            frame, rx, sal = self._pick_frame(overlay)  # in before it was listed: not woken
            if frame is not None and frame.seq != after:
                break
            if not woken.wait(left):  # woken by a frame, a saliency map or the teardown
                self._unlist(woken)  # timed out: a camera that is down must not grow the list
        waited_ms = 1000.0 * (time.monotonic() - t0)
        return self._jpeg(frame, sal), frame.seq, 1000.0 * (time.monotonic() - rx), waited_ms

    def _unlist(self, woken: threading.Event) -> None:
        with self._waiters_lock:
            if woken in self._waiters:
                self._waiters.remove(woken)

    def _jpeg(self, frame: RgbdFrame, sal: SaliencyMap | None) -> bytes:
        """The frame (with the overlay) as JPEG, encoded once: a crowd of long-polls woken by
        the same frame reads the cache without a lock (the dict is replaced whole), and only a
        miss takes the lock to encode."""
        key = (frame.seq, id(frame), None if sal is None else sal.seq)
        jpeg = self._jpeg_cache.get(key)
        if jpeg is not None:
            return jpeg
        with self._img_lock:
            jpeg = self._jpeg_cache.get(key)  # encoded while this one waited for the lock
            if jpeg is None:
                rgb = core.camera_image(
                    frame.rgb, None if sal is None else sal.saliency, self.cfg.overlay_alpha
                )
                jpeg = core.encode_jpeg(rgb, self.cfg.jpeg_quality)
                self._jpeg_cache = {key: jpeg, **dict(list(self._jpeg_cache.items())[:3])}
                self.count("jpeg_encoded")
        return jpeg

    def map_png(self) -> bytes:
        now = time.monotonic()
        with self._img_lock:
            if self._map_cache is not None and now - self._map_cache[0] < 0.1:
                return self._map_cache[1]
        with self._lock:
            ok = {n: s.ok(now) for n, s in self.streams.items()}
            occ, att, odom = self._occupancy, self._attentiveness, self._odom
            env, progress = self.trial.env, self.trial.progress
            view = self._view()
        img = core.topdown_image(
            view,
            occupancy=_grid(occ) if ok["occupancy"] else None,
            attentiveness=_grid(att) if ok["attentiveness"] else None,
            robot=None if odom is None else {**odom, "ok": ok["odom"]},
            force_xy=self._force.force if ok["force"] and self._force else None,
            areas=_areas(env, progress),
            goal=(env or {}).get("goal"),
            footprint_m=0.25,
        )
        png = core.encode_png(img)
        with self._img_lock:
            self._map_cache = (now, png)
        self.count("map_rendered")
        return png

    def extra_status(self) -> dict:
        return {
            "http": {
                "host": self.cfg.host,
                "port": self.http_port,
                "token_required": self.http_token is not None,
            },
            "drive": self.browser is not None,
        }

    def status(self) -> dict:
        body = super().status()
        section = body["config"][self.cfg.SECTION]
        if section.get("token"):
            section["token"] = "(set)"  # the config reply is open to anyone on Zenoh
        return body


def _grid(msg) -> core.Grid | None:
    return None if msg is None else core.Grid(msg.data, msg.origin, msg.resolution_m)


def _areas(env: dict | None, progress: dict | None) -> list[dict]:
    areas = [dict(a) for a in (env or {}).get("working_areas", []) if isinstance(a, dict)]
    states = (progress or {}).get("areas", [])
    for area, st in zip(areas, states, strict=False):
        if isinstance(st, dict):
            area["done"], area["inside"] = st.get("done"), st.get("inside")
    return areas
