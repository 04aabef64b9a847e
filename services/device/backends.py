"""Haptic device backends behind one interface (no middleware here).

Every backend speaks the device frame of services/device/mapping.py (x forward, y left, z up,
metres, newtons) and is driven by the node's 1 kHz loop::

    backend.open()
    while running:
        backend.write_force(f)       # applied on the next I/O cycle
        fresh = backend.update(t)    # one I/O cycle; False when the device did not answer
        p, b = backend.position(), backend.buttons()
    backend.close()                  # zero force, release the device

Backends: ``sim-falcon`` (FalconSim + scripted or replayed hand), ``nifalcon`` (a real Falcon
through libnifalcon), ``keyboard`` (no force; shows the force it would render).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import select
import sys
import threading
from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

import numpy as np

from services.device.falcon_sim import (
    FalconParams,
    FalconSim,
    HandParams,
    HandTarget,
    TrajectoryOperator,
    clamp_magnitude,
    scripted_operator,
)


class DeviceUnavailable(RuntimeError):
    """The backend cannot run here; the message says what is missing and how to fix it."""


class DeviceBackend(ABC):
    name = "device"
    max_force_n = 9.0

    def open(self) -> None:  # noqa: B027 - optional hook, most backends need nothing
        """Acquire the device (may raise DeviceUnavailable)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Zero the force and release the device."""

    @abstractmethod
    def update(self, now_s: float) -> bool:
        """One I/O cycle: send the last written force, read position and buttons."""

    @abstractmethod
    def position(self) -> tuple: ...

    def buttons(self) -> int:
        return 0

    @abstractmethod
    def write_force(self, force_xyz) -> None: ...

    def rendered_force(self) -> tuple:
        """The force the device is rendering now (N, device frame)."""
        return (0.0, 0.0, 0.0)


# ---------------------------------------------------------------- sim-falcon


class SimFalconBackend(DeviceBackend):
    """FalconSim stepped by wall time, the hand following a scripted or replayed target."""

    name = "sim-falcon"

    def __init__(
        self,
        operator: HandTarget,
        falcon: FalconParams | None = None,
        hand: HandParams | None = None,
    ):
        self.sim = FalconSim(falcon, hand)
        self.max_force_n = self.sim.falcon.max_force_n
        self.operator = operator
        self._force = np.zeros(3)
        self._t0: float | None = None
        self._last: float | None = None

    def update(self, now_s: float) -> bool:
        if self._t0 is None or self._last is None:
            self._t0 = self._last = now_s
            return True
        dt = min(now_s - self._last, FalconSim.MAX_STEP_S)
        self._last = now_s
        if dt > 0:
            target = self.operator.target(now_s - self._t0)
            # an operator model may stiffen its hand (co-contraction); scripts do not
            k = getattr(self.operator, "hand_stiffness_npm", None)
            self.sim.step(dt, target, self._force, hand_stiffness_npm=k)
        return True

    def position(self) -> tuple:
        return tuple(float(v) for v in self.sim.position)

    def write_force(self, force_xyz) -> None:
        self._force = np.array(force_xyz, dtype=np.float64)

    def rendered_force(self) -> tuple:
        return tuple(float(v) for v in self.sim.rendered_force)


def make_operator(script: str = "idle", replay_path: str = "", loop: bool = False):
    if replay_path:
        return TrajectoryOperator.from_csv(replay_path, loop=loop)
    return scripted_operator(script)


# ---------------------------------------------------------------- keyboard


class KeyboardBackend(DeviceBackend):
    """No force output. w/s move the virtual handle forward/back, a/d left/right,
    space recentres. The force it would render is shown by ``readout()``.

    Keys come from ``feed(char)`` (tests) or, with ``read_stdin=True`` on a terminal, from a
    reader thread with the terminal in cbreak mode (restored at close).
    """

    name = "keyboard"
    max_force_n = 9.0
    KEYS: ClassVar[dict] = {"w": (0, +1), "s": (0, -1), "a": (1, +1), "d": (1, -1)}

    def __init__(
        self, step_m: float = 0.005, workspace_half_m: float = 0.05, read_stdin: bool = False
    ):
        self.step_m, self.lim = step_m, workspace_half_m
        self._pos = [0.0, 0.0, 0.0]
        self._would = (0.0, 0.0, 0.0)
        self._lock = threading.Lock()
        self._read_stdin = read_stdin
        self._stop = threading.Event()
        self._term: tuple[int, list] | None = None

    def feed(self, ch: str) -> None:
        with self._lock:
            if ch == " ":
                self._pos = [0.0, 0.0, 0.0]
            elif ch.lower() in self.KEYS:
                axis, sign = self.KEYS[ch.lower()]
                v = self._pos[axis] + sign * self.step_m
                self._pos[axis] = max(-self.lim, min(self.lim, v))

    def open(self) -> None:
        if self._read_stdin and sys.stdin.isatty():
            import termios
            import tty

            fd = sys.stdin.fileno()
            self._term = (fd, termios.tcgetattr(fd))
            tty.setcbreak(fd)
            threading.Thread(target=self._reader, daemon=True, name="keyboard").start()

    def _reader(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([sys.stdin], [], [], 0.1)
            if ready:
                self.feed(sys.stdin.read(1))

    def close(self) -> None:
        self._stop.set()
        if self._term:
            import termios

            termios.tcsetattr(self._term[0], termios.TCSADRAIN, self._term[1])
            self._term = None

    def update(self, now_s: float) -> bool:
        return True

    def position(self) -> tuple:
        with self._lock:
            return tuple(self._pos)

    def write_force(self, force_xyz) -> None:
        f = clamp_magnitude(np.array(force_xyz, dtype=np.float64), self.max_force_n)
        self._would = (float(f[0]), float(f[1]), float(f[2]))

    def would_render(self) -> tuple:
        return self._would

    def readout(self) -> str:
        x, y, _ = self.position()
        fx, fy, fz = self._would
        return (
            f"handle x={x * 100:+5.1f} cm y={y * 100:+5.1f} cm | would render "
            f"fx={fx:+5.2f} fy={fy:+5.2f} fz={fz:+5.2f} N"
        )


# ---------------------------------------------------------------- nifalcon

SHIM_NAME = "libame_falcon.so"
SHIM_DIR = Path(__file__).with_name("nifalcon")
BUILD_HINT = (
    f"build the C shim with `make -C {SHIM_DIR}` (needs libnifalcon headers and "
    "library, e.g. from https://github.com/libnifalcon/libnifalcon), or set "
    "device.nifalcon_library to its path"
)


def find_shim(explicit: str = "") -> str | None:
    for cand in (explicit, os.environ.get("AME_FALCON_SHIM", ""), str(SHIM_DIR / SHIM_NAME)):
        if cand and Path(cand).is_file():
            return cand
    return ctypes.util.find_library("ame_falcon")


def load_shim(explicit: str = ""):
    """The ctypes handle of the shim, or DeviceUnavailable with a clear message."""
    path = find_shim(explicit)
    if path is None:
        has_lib = ctypes.util.find_library("nifalcon")
        what = (
            "libnifalcon is installed but the AME C shim is not built"
            if has_lib
            else "libnifalcon is not installed"
        )
        raise DeviceUnavailable(f"nifalcon backend: {what}; {BUILD_HINT}")
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        raise DeviceUnavailable(
            f"nifalcon backend: cannot load {path}: {exc}; {BUILD_HINT}"
        ) from None
    dp = ctypes.POINTER(ctypes.c_double)
    lib.ame_falcon_count.restype = ctypes.c_int
    lib.ame_falcon_open.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.ame_falcon_open.restype = ctypes.c_void_p
    lib.ame_falcon_error.argtypes = [ctypes.c_void_p]
    lib.ame_falcon_error.restype = ctypes.c_int
    lib.ame_falcon_io.argtypes = [ctypes.c_void_p, dp, dp, ctypes.POINTER(ctypes.c_uint)]
    lib.ame_falcon_io.restype = ctypes.c_int
    lib.ame_falcon_close.argtypes = [ctypes.c_void_p]
    lib.ame_falcon_close.restype = None
    return lib


class NiFalconBackend(DeviceBackend):
    """A real Novint Falcon through libnifalcon (ctypes on the small C shim in ./nifalcon).

    ``open`` opens device ``index``, loads ``firmware_path`` if the firmware is not loaded yet
    (the Falcon forgets it at power-off) and homes the device. ``update`` runs one libnifalcon
    I/O cycle (firmware + kinematics + grip): send force, read position and buttons.

    Frame: libnifalcon's kinematics give (x right?, y up, z depth) around (0, 0, z_center_m);
    ``axis_signs`` maps them onto the device frame as x = sx (z - z_center), y = sy x_f,
    z = sz y_f. Check the signs once with the keyboard-free readout (device/state) before
    closing the loop: pushing the grip away must give +x, moving it left +y.
    """

    name = "nifalcon"
    max_force_n = 9.0

    def __init__(
        self,
        index: int = 0,
        firmware_path: str = "",
        library: str = "",
        z_center_m: float = 0.11,
        axis_signs=(-1.0, -1.0, 1.0),
    ):
        self.index, self.firmware_path, self.library = index, firmware_path, library
        self.z_center_m = z_center_m
        self.signs = tuple(float(s) for s in axis_signs)
        self._lib = None
        self._h = None
        self._force = (ctypes.c_double * 3)()
        self._pos = (ctypes.c_double * 3)()
        self._btn = ctypes.c_uint(0)
        self._last_force = (0.0, 0.0, 0.0)

    def open(self) -> None:
        lib = self._lib = load_shim(self.library)
        count = lib.ame_falcon_count()
        if count <= self.index:
            raise DeviceUnavailable(
                f"nifalcon backend: {count} Falcon(s) found, need index "
                f"{self.index}; check USB and udev permissions"
            )
        fw = self.firmware_path.encode() if self.firmware_path else None
        h = lib.ame_falcon_open(self.index, fw, 10)
        if not h:
            raise DeviceUnavailable(
                "nifalcon backend: could not open the Falcon or load its "
                "firmware (set device.nifalcon_firmware to novint.bin)"
            )
        self._h = h

    def close(self) -> None:
        if self._h:
            self.write_force((0.0, 0.0, 0.0))
            self._lib.ame_falcon_io(self._h, self._force, self._pos, ctypes.byref(self._btn))
            self._lib.ame_falcon_close(self._h)
            self._h = None

    def update(self, now_s: float) -> bool:
        if not self._h:
            return False
        return (
            self._lib.ame_falcon_io(self._h, self._force, self._pos, ctypes.byref(self._btn)) == 0
        )

    def position(self) -> tuple:
        sx, sy, sz = self.signs
        xf, yf, zf = self._pos[0], self._pos[1], self._pos[2]
        return (sx * (zf - self.z_center_m), sy * xf, sz * yf)

    def buttons(self) -> int:
        return int(self._btn.value)

    def write_force(self, force_xyz) -> None:
        f = clamp_magnitude(np.array(force_xyz, dtype=np.float64), self.max_force_n)
        sx, sy, sz = self.signs
        # inverse of position(): device x -> falcon z, device y -> falcon x, device z -> falcon y
        self._force[0], self._force[1], self._force[2] = sy * f[1], sz * f[2], sx * f[0]
        self._last_force = (float(f[0]), float(f[1]), float(f[2]))

    def rendered_force(self) -> tuple:
        return self._last_force
