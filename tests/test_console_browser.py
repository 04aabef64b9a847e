"""The console in a real browser: headless Chromium driven through chromedriver's WebDriver
HTTP protocol (plain urllib JSON calls, no selenium).

While the simulator runs (``python -m services.sim``; a small fake camera/odometry publisher
when the sim node is not there) the page loads, the camera view updates, holding ArrowUp
drives the robot (cmd_vel forward, odometry moves) and letting go stops it; a scripted
standard gamepad drives too, rumbles with the force and resets the trial with Start; the LH
button publishes haptics/mode; stopping the sim shows the camera as down; the page logs no
script errors. Screenshots are kept under the test's tmp dir and copied to reports/
(console-screenshot.png while driving, console-sim-down.png after the sim stopped).

Bound to 0.0.0.0 (off loopback) the console asks for the token it printed at start: the
browser gets the login page, the page's API calls are refused (401) and publish nothing, a
wrong token is refused, the right one logs in (an HttpOnly cookie) and the page works. On
loopback (the test above) the page works without one.
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from common.keys import Keys
from common.schema import (
    HapticForce,
    HapticModeCommand,
    Odometry,
    RgbdFrame,
    SimCommand,
    VelocityCommand,
)
from tests.kit import free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]
K = Keys()
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
SIM_NODE = ROOT / "services" / "sim" / "node.py"
CHROME_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1500,1250",
]
ARROW_UP = "\ue013"

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None,
    reason="chromium / chromedriver not installed (Debian: apt-get install chromium "
    "chromium-driver; deploy/install.sh does it)",
)


# --------------------------------------------------------------------------- webdriver


class WebDriverError(RuntimeError):
    pass


class WebDriver:
    """The few W3C WebDriver commands the test needs, as JSON over HTTP."""

    def __init__(self, port: int):
        self.base = f"http://127.0.0.1:{port}"
        self.sid: str | None = None

    def call(self, method: str, path: str, body=None, timeout_s: float = 60.0):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            self.base + path, data=data, method=method, headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(req, timeout=timeout_s) as r:
                return json.loads(r.read() or b"{}").get("value")
        except urllib.error.HTTPError as exc:
            raise WebDriverError(f"{method} {path}: {exc.code} {exc.read()[:500]!r}") from None

    def ready(self) -> bool:
        try:
            return bool(self.call("GET", "/status", timeout_s=2.0).get("ready"))
        except (OSError, WebDriverError):
            return False

    def start(self, binary: str, args: list[str]) -> None:
        caps = {
            "capabilities": {
                "alwaysMatch": {
                    "browserName": "chrome",
                    "goog:loggingPrefs": {"browser": "ALL"},
                    "goog:chromeOptions": {"binary": binary, "args": args},
                }
            }
        }
        self.sid = self.call("POST", "/session", caps, timeout_s=120.0)["sessionId"]

    def s(self, path: str) -> str:
        return f"/session/{self.sid}{path}"

    def get(self, url: str) -> None:
        self.call("POST", self.s("/url"), {"url": url})

    def js(self, script: str, *args):
        return self.call("POST", self.s("/execute/sync"), {"script": script, "args": list(args)})

    def js_async(self, script: str, *args):
        """``script`` calls ``arguments[arguments.length - 1](value)`` when it is done."""
        return self.call("POST", self.s("/execute/async"), {"script": script, "args": list(args)})

    def keys(self, *actions) -> None:
        self.call(
            "POST",
            self.s("/actions"),
            {"actions": [{"type": "key", "id": "keyboard", "actions": list(actions)}]},
        )

    def browser_log(self) -> list[dict]:
        """The page's console messages and uncaught errors so far (chromedriver extension)."""
        return self.call("POST", self.s("/se/log"), {"type": "browser"}) or []

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("GET", self.s("/screenshot")))

    def quit(self) -> None:
        if self.sid:
            try:
                self.call("DELETE", f"/session/{self.sid}", timeout_s=20.0)
            except (OSError, WebDriverError):
                pass
            self.sid = None


# --------------------------------------------------------------------------- processes


def spawn(args: list[str], log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONPATH": str(ROOT)}
    log = open(log_path, "wb")  # noqa: SIM115 - closed with the process
    return subprocess.Popen(
        args, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 10.0) -> int | None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
            return None
    return proc.returncode


class FakeRobot:
    """Camera frames and odometry that integrates cmd_vel, when the sim node is absent."""

    def __init__(self, session):
        self.s = session
        self.x = self.y = self.yaw = 0.0
        self.cmd = (0.0, 0.0, 0.0)
        self._stop = threading.Event()
        session.declare_subscriber(K.cmd_vel, self._on_cmd)
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _on_cmd(self, sample):
        c = VelocityCommand.decode(sample.payload.to_bytes())
        self.cmd = (c.linear, c.angular, time.monotonic())

    def _run(self):
        seq, dt = 0, 0.02
        while not self._stop.wait(dt):
            seq += 1
            v, w, t = self.cmd
            if time.monotonic() - t > 0.3:
                v = w = 0.0
            self.yaw += w * dt
            self.x += v * dt * math.cos(self.yaw)
            self.y += v * dt * math.sin(self.yaw)
            q = (math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2))
            self.s.put(
                K.odom,
                Odometry(
                    stamp=seq * dt,
                    seq=seq,
                    position=(self.x, self.y, 0.0),
                    orientation=q,
                    linear_velocity=(v, 0.0, 0.0),
                    angular_velocity=(0.0, 0.0, w),
                ).encode(),
            )
            if seq % 5 == 0:
                rgb = np.zeros((120, 160, 3), np.uint8)
                rgb[:, :, 1] = (seq * 7) % 255
                self.s.put(
                    K.camera_rgbd,
                    RgbdFrame(
                        stamp=seq * dt,
                        seq=seq // 5,
                        width=160,
                        height=120,
                        K=(100, 100, 80, 60),
                        rgb=rgb,
                        depth=np.full((120, 160), 2.0, np.float32),
                    ).encode(),
                )

    def close(self):
        self._stop.set()
        self._t.join(2.0)


# --------------------------------------------------------------------------- the test


class Latest:
    def __init__(self, session, key, cls):
        self.msg, self.history = None, []
        self._cls = cls
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        self.msg = self._cls.decode(sample.payload.to_bytes())
        self.history.append(self.msg)


def test_console_in_headless_chromium(zenoh_router, zsession, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    session = zsession()
    odom = Latest(session, K.odom, Odometry)
    cmd = Latest(session, K.cmd_vel, VelocityCommand)
    control = Latest(session, K.sim_control, SimCommand)
    procs: list[subprocess.Popen] = []
    fake = None
    if SIM_NODE.exists():
        procs.append(
            spawn(
                [
                    sys.executable,
                    "-m",
                    "services.sim",
                    "--connect",
                    zenoh_router,
                    "--set",
                    "width_px=320",
                    "--set",
                    "height_px=240",
                    "--set",
                    "camera_rate_hz=10",
                ],
                logs / "sim.log",
            )
        )
    else:
        fake = FakeRobot(session)
    port = free_port()
    console = spawn(
        [
            sys.executable,
            "-m",
            "services.console",
            "--connect",
            zenoh_router,
            "--port",
            str(port),
            "--drive",
            "--set",
            'device={"require_force": false}',
        ],
        logs / "console.log",
    )
    procs.append(console)
    driver_port = free_port()
    chromedriver = subprocess.Popen(
        [CHROMEDRIVER, f"--port={driver_port}"],
        stdout=open(logs / "chromedriver.log", "wb"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    wd = WebDriver(driver_port)
    profile = tempfile.mkdtemp(prefix="ame-chromium-", dir=tmp_path)
    try:
        wait_for(wd.ready, 30.0, 0.2, "chromedriver")
        wd.start(CHROMIUM, CHROME_FLAGS + [f"--user-data-dir={profile}"])
        url = f"http://127.0.0.1:{port}/"
        wait_for(lambda: _reachable(url), 60.0, 0.2, "the console's HTTP server")
        wait_for(lambda: odom.msg is not None, 120.0, 0.2, "odometry from the sim")
        wd.get(url)
        assert "AME console" in wd.js("return document.title")
        assert wd.js("return !document.getElementById('login-form')")  # loopback: no token

        # the camera view updates
        seq = lambda: int(wd.js("return document.getElementById('camera').dataset.seq"))  # noqa: E731
        first = wait_for(lambda: seq() > 0 and seq(), 90.0, 0.2, "a first camera frame on the page")
        wait_for(lambda: seq() > first, 30.0, 0.2, "the camera view to update")
        wait_for(
            lambda: wd.js("return document.getElementById('camera').naturalWidth") > 0,
            10.0,
            0.1,
            "a decoded camera image",
        )
        wait_for(
            lambda: wd.js("return !document.getElementById('camera').classList.contains('stale')"),
            10.0,
            0.2,
            "camera shown as up",
        )

        # holding ArrowUp drives forward; letting go stops
        p0 = odom.msg.position
        wd.keys({"type": "keyDown", "value": ARROW_UP})
        wait_for(
            lambda: cmd.msg is not None and cmd.msg.linear > 0.1,
            20.0,
            0.05,
            "cmd_vel forward while ArrowUp is held",
        )
        wait_for(
            lambda: math.dist(odom.msg.position[:2], p0[:2]) > 0.05, 30.0, 0.1, "the robot to move"
        )
        shot = wd.screenshot()
        wd.keys({"type": "keyUp", "value": ARROW_UP})
        wait_for(lambda: cmd.msg.linear == 0.0, 10.0, 0.05, "cmd_vel zero after key release")
        moved = math.dist(odom.msg.position[:2], p0[:2])
        assert moved > 0.05

        # the page shows what it drove
        text = wd.js("return document.body.innerText")
        assert "collisions" in text and "cmd_vel" in text
        _keep_screenshot(shot, tmp_path)

        _gamepad_drives_and_rumbles(wd, session, cmd, port)
        wd.js("window.__pad.buttons[9] = {pressed: true, touched: true, value: 1};")  # Start
        wait_for(
            lambda: control.msg is not None and control.msg.command == "reset",
            10.0,
            0.05,
            "a trial reset from the gamepad's Start button",
        )
        wd.js("window.__pad.buttons[9] = {pressed: false, touched: false, value: 0};")
        wd.js(
            "Object.defineProperty(navigator, 'getGamepads', {value: () => [], "
            "configurable: true});"
        )
        _mode_button_publishes(wd, session)

        # a service that stops is shown as down, not as a frozen picture
        if fake:
            fake.close()
        else:
            stop(procs[0])
        wait_for(
            lambda: wd.js("return document.getElementById('camera').classList.contains('stale')"),
            20.0,
            0.2,
            "camera shown as down",
        )
        reason = wd.js("return document.getElementById('camera-down').innerText")
        assert "down" in reason or "no data" in reason, reason
        _keep_screenshot(wd.screenshot(), tmp_path, "console-sim-down.png")
        # no uncaught script errors (network replies such as a 503 before the first frame are
        # logged too, with source "network": those are expected)
        errors = [
            e
            for e in wd.browser_log()
            if e.get("level") == "SEVERE" and e.get("source") in ("javascript", "console-api")
        ]
        assert errors == [], errors
    finally:
        wd.quit()
        stop(chromedriver, signal.SIGTERM)
        shutil.rmtree(profile, ignore_errors=True)
        if fake:
            fake.close()
        codes = {p.args[2]: stop(p) for p in reversed(procs)}
    assert codes.get("services.console") == 0, (logs / "console.log").read_text()[-3000:]


FAKE_PAD = """
const pad = {id: "test pad (standard)", index: 0, connected: true, mapping: "standard",
             timestamp: 0, axes: [0, -1, 0, 0],
             buttons: Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0})),
             vibrationActuator: {type: "dual-rumble", playEffect: (type, p) => {
               window.__rumble.push(p.strongMagnitude); return Promise.resolve("complete"); }}};
window.__rumble = [];
window.__pad = pad;
Object.defineProperty(navigator, "getGamepads", {value: () => [pad], configurable: true});
"""


def _gamepad_drives_and_rumbles(wd: WebDriver, session, cmd: Latest, port: int) -> None:
    """A (scripted) standard gamepad: stick forward drives at full deflection, and the rumble
    follows the repulsive force, |F| / max_force_n."""
    wd.js(FAKE_PAD)
    wait_for(lambda: cmd.msg.linear > 0.55, 20.0, 0.05, "cmd_vel from the gamepad stick")
    state = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5))
    assert state["drive"]["source"] == "gamepad"
    stop_force = threading.Event()

    def force_stream():
        k = 0
        while not stop_force.wait(0.01):
            k += 1
            session.put(
                K.haptics_force,
                HapticForce(stamp=k * 0.01, seq=k, mode="amgpf", force=(-4.5, 0.0)).encode(),
            )

    t = threading.Thread(target=force_stream, daemon=True)
    t.start()
    try:
        wait_for(
            lambda: wd.js("return window.__rumble.length") > 2,
            20.0,
            0.1,
            "gamepad rumble while a force is rendered",
        )
        assert wd.js("return window.__rumble[window.__rumble.length - 1]") == pytest.approx(
            4.5 / 9.0, abs=0.01
        )
    finally:
        stop_force.set()
        t.join(2.0)
    wd.js("window.__pad.axes = [0, 0, 0, 0];")
    wait_for(lambda: cmd.msg.linear == 0.0, 10.0, 0.05, "cmd_vel zero with the stick centred")


def _mode_button_publishes(wd: WebDriver, session) -> None:
    got = []
    sub = session.declare_subscriber(
        K.haptics_mode, lambda s: got.append(HapticModeCommand.decode(s.payload.to_bytes()).mode)
    )

    def click():  # again until seen: a new subscriber takes a moment to reach the router
        wd.js("document.querySelector('#mode-buttons button[data-mode=\"lh\"]').click();")
        return wait_for_quietly(lambda: "lh" in got, 0.5)

    wait_for(click, 10.0, 0.05, "haptics/mode from the LH button")
    sub.undeclare()


def wait_for_quietly(predicate, timeout_s: float) -> bool:
    try:
        return bool(wait_for(predicate, timeout_s, 0.02))
    except TimeoutError:
        return False


def _reachable(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2.0) as r:
            return r.status == 200
    except OSError:
        return False


def _keep_screenshot(png: bytes, tmp_path: Path, name: str = "console-screenshot.png") -> Path:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    out = tmp_path / name
    out.write_bytes(png)
    reports = ROOT / "reports"
    reports.mkdir(exist_ok=True)
    shutil.copy(out, reports / name)
    return out


FETCH_STATUS = """
const [path, body, done] = [arguments[0], arguments[1], arguments[arguments.length - 1]];
const opts = body === null ? {cache: "no-store"} : {method: "POST", body: JSON.stringify(body),
                                                   headers: {"Content-Type": "application/json"}};
fetch(path, opts).then((r) => done(r.status)).catch((e) => done(String(e)));
"""


def test_console_off_loopback_asks_for_its_token_in_chromium(zenoh_router, zsession, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    session = zsession()
    modes: list[str] = []
    session.declare_subscriber(
        K.haptics_mode, lambda s: modes.append(HapticModeCommand.decode(s.payload.to_bytes()).mode)
    )
    port = free_port()
    log_path = logs / "console.log"
    console = spawn(
        [
            sys.executable,
            "-m",
            "services.console",
            "--connect",
            zenoh_router,
            "--host",
            "0.0.0.0",
            "--port",
            str(port),
        ],
        log_path,
    )
    driver_port = free_port()
    chromedriver = subprocess.Popen(
        [CHROMEDRIVER, f"--port={driver_port}"],
        stdout=open(logs / "chromedriver.log", "wb"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    wd = WebDriver(driver_port)
    profile = tempfile.mkdtemp(prefix="ame-chromium-", dir=tmp_path)
    try:
        line = wait_for(
            lambda: next(
                (ln for ln in log_path.read_text().splitlines() if "with the token " in ln), None
            ),
            60.0,
            0.2,
            "the console to print its token",
        )
        token = line.split("with the token ", 1)[1].split()[0]
        wait_for(wd.ready, 30.0, 0.2, "chromedriver")
        wd.start(CHROMIUM, CHROME_FLAGS + [f"--user-data-dir={profile}"])
        wd.get(f"http://127.0.0.1:{port}/")
        wait_for(
            lambda: wd.js("return !!document.getElementById('login-form')"),
            20.0,
            0.2,
            "the login page instead of the console",
        )
        # without the token the page's requests are refused and nothing is published
        assert wd.js_async(FETCH_STATUS, "/api/state", None) == 401
        assert wd.js_async(FETCH_STATUS, "/camera.jpg", None) == 401
        assert wd.js_async(FETCH_STATUS, "/api/mode", {"mode": "gpf"}) == 401
        assert wd.js_async(FETCH_STATUS, "/api/input", {"x": 1.0, "y": 0.0}) == 401
        login = (
            "document.getElementById('token').value = arguments[0];"
            "document.getElementById('login').click();"
        )
        wd.js(login, "not-the-token-1234")
        wait_for(
            lambda: (
                wd.js("return document.getElementById('login-error').textContent") == "wrong token"
            ),
            10.0,
            0.1,
            "a wrong token refused",
        )
        wd.js(login, token)
        wait_for(
            lambda: wd.js(
                "return location.pathname === '/' && !!document.getElementById('camera')"
            ),
            20.0,
            0.2,
            "the console page after logging in",
        )
        wait_for(
            lambda: "round trip" in wd.js("return document.getElementById('link').textContent"),
            20.0,
            0.2,
            "the page polling its state with the cookie",
        )
        assert "ame_console_token" not in wd.js("return document.cookie")  # HttpOnly
        assert wd.js_async(FETCH_STATUS, "/api/state", None) == 200
        _mode_button_publishes(wd, session)
        assert "gpf" not in modes, modes  # the refused request sent nothing
        errors = [
            e
            for e in wd.browser_log()
            if e.get("level") == "SEVERE" and e.get("source") in ("javascript", "console-api")
        ]
        assert errors == [], errors
    finally:
        wd.quit()
        stop(chromedriver, signal.SIGTERM)
        shutil.rmtree(profile, ignore_errors=True)
        code = stop(console)
    assert code == 0, log_path.read_text()[-3000:]
