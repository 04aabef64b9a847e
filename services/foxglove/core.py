"""The Foxglove bridge's pure parts: rate bounds, stream health, frames and forces.

No Zenoh, no msgpack, no Foxglove SDK: numpy and OpenCV only, so every decision the bridge makes
(what to send when, what counts as quiet, where the camera sits on the robot, which way
an arrow points) is tested on tiny hand-written inputs.

Conventions (the AME contract, docs/contract.md):
* quaternions are ``(w, x, y, z)``; Foxglove writes them ``x, y, z, w`` (convert.py swaps);
* ``T_world_camera`` is a 4x4 in optical axes (x right, y down, z forward), which is also
  the camera frame Foxglove's 3-D panel expects for images;
* grids: ``data[row, col]``, column along world x, row along world y, ``origin`` the world
  position of the corner of cell (0, 0);
* haptic forces are in the robot frame (x forward, y left), newtons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from common.geometry import quat_to_matrix

# --------------------------------------------------------------------------- rate bounds


class Pacer:
    """Newest-wins rate bound for one output channel.

    ``put`` keeps only the newest item (the ones it replaces are counted); ``pop_due``
    hands it out when at least ``min_period_s`` has passed since the last one, so a burst
    is thinned to the bound and the last item of a burst still goes out, a period later.
    Not thread-safe: the caller holds a lock.
    """

    def __init__(self, min_period_s: float):
        if not (math.isfinite(min_period_s) and min_period_s >= 0):
            raise ValueError(f"min_period_s must be finite and >= 0 (got {min_period_s!r})")
        self.min_period_s = float(min_period_s)
        self._pending = None
        self._has = False
        self._last_out: float | None = None
        self.replaced = 0
        self.sent = 0

    @classmethod
    def for_rate(cls, max_hz: float) -> "Pacer":
        if not (math.isfinite(max_hz) and max_hz > 0):
            raise ValueError(f"max_hz must be finite and > 0 (got {max_hz!r})")
        return cls(1.0 / max_hz)

    def put(self, item) -> None:
        if self._has:
            self.replaced += 1
        self._pending, self._has = item, True

    def wait_s(self, now: float) -> float | None:
        """Seconds until the pending item is due (0 = now); None when nothing is pending."""
        if not self._has:
            return None
        if self._last_out is None:
            return 0.0
        return max(0.0, self._last_out + self.min_period_s - now)

    def pop_due(self, now: float):
        """The pending item if it may go out at ``now``, else None."""
        wait = self.wait_s(now)
        if wait is None or wait > 0:
            return None
        item, self._pending, self._has = self._pending, None, False
        self._last_out = now
        self.sent += 1
        return item


# --------------------------------------------------------------------------- health


@dataclass
class StreamState:
    stale_after_s: float
    last_rx: float | None = None
    received: int = 0
    quiet: bool = False  # reported quiet (after having been heard at least once)


class StreamHealth:
    """Which inputs are live, which went quiet, and when that changed."""

    def __init__(self, stale_after_s: dict[str, float]):
        self.streams = {name: StreamState(float(s)) for name, s in stale_after_s.items()}

    def rx(self, name: str, now: float) -> None:
        st = self.streams[name]
        st.last_rx, st.received = now, st.received + 1

    def age_s(self, name: str, now: float) -> float | None:
        last = self.streams[name].last_rx
        return None if last is None else max(0.0, now - last)

    def up(self, name: str, now: float) -> bool:
        age = self.age_s(name, now)
        return age is not None and age <= self.streams[name].stale_after_s

    def changes(self, now: float) -> list[tuple[str, bool]]:
        """``(name, quiet)`` for every stream whose state flipped since the last call.

        A stream never heard is "waiting", not quiet: it is reported only once it has been
        heard and then stops.
        """
        out = []
        for name, st in self.streams.items():
            if st.last_rx is None:
                continue
            quiet = not self.up(name, now)
            if quiet != st.quiet:
                st.quiet = quiet
                out.append((name, quiet))
        return out

    def summary(self, now: float) -> dict:
        out = {}
        for name, st in self.streams.items():
            age = self.age_s(name, now)
            state = "waiting" if age is None else ("up" if self.up(name, now) else "quiet")
            out[name] = {
                "state": state,
                "up": state == "up",
                "age_s": None if age is None else round(age, 3),
                "received": st.received,
            }
        return out


# --------------------------------------------------------------------------- frames


def matrix_to_quat_wxyz(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w >= 0) of a 3x3 rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=np.float64)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    qa = np.array(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[0] < 0:
        qa = -qa
    w, x, y, z = (float(v) for v in qa)
    return w, x, y, z


def pose_matrix(position, orientation_wxyz) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(orientation_wxyz)
    t[:3, 3] = [float(v) for v in position]
    return t


def relative_transform(t_world_parent: np.ndarray, t_world_child: np.ndarray) -> np.ndarray:
    """``T_parent_child`` from two world poses (rigid inverse, no general inversion)."""
    r, p = t_world_parent[:3, :3], t_world_parent[:3, 3]
    inv = np.eye(4)
    inv[:3, :3] = r.T
    inv[:3, 3] = -r.T @ p
    return inv @ np.asarray(t_world_child, dtype=np.float64)


def camera_in_base(
    t_world_camera: np.ndarray | None, t_world_base: np.ndarray | None, mount: np.ndarray | None
) -> np.ndarray | None:
    """Where the camera sits under ``base_link``, from the best source there is.

    A frame that carries its own pose (the sim) gives it relative to the robot pose at its
    stamp; a frame without one (a real camera, the ROS 2 bridge) hangs at the mount the
    mapper is configured with (``base_T_camera``), the same one the mapper maps with.
    None when neither is known.
    """
    if t_world_camera is not None and t_world_base is not None:
        return relative_transform(t_world_base, t_world_camera)
    return mount


# --------------------------------------------------------------------------- maps, forces


def cell_value(data: np.ndarray, origin_xy, resolution_m: float, x: float, y: float):
    """The grid value in the cell holding world point (x, y), or None outside the grid."""
    h, w = data.shape
    col = math.floor((x - float(origin_xy[0])) / resolution_m)
    row = math.floor((y - float(origin_xy[1])) / resolution_m)
    if 0 <= row < h and 0 <= col < w:
        return float(data[row, col])
    return None


def force_arrow(force_xy, arrow_m_per_n: float, min_force_n: float = 1e-6):
    """``(length_m, yaw_rad)`` of the arrow drawing a planar force, None for no force."""
    fx, fy = float(force_xy[0]), float(force_xy[1])
    mag = math.hypot(fx, fy)
    if not math.isfinite(mag) or mag < min_force_n:
        return None
    return mag * arrow_m_per_n, math.atan2(fy, fx)


def _saliency_u8(saliency: np.ndarray, height: int, width: int):
    """Saliency resized to the frame, as float32 in [0, 1] and as uint8 0..255."""
    s: np.ndarray = np.clip(np.nan_to_num(np.asarray(saliency, dtype=np.float32)), 0.0, 1.0)
    if s.shape != (height, width):
        s = cv2.resize(s, (width, height), interpolation=cv2.INTER_LINEAR)
    return s, cv2.convertScaleAbs(s, alpha=255.0)


def _jet_rgb(s8: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(cv2.applyColorMap(s8, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)


def saliency_heat_rgba(saliency: np.ndarray, height: int, width: int) -> np.ndarray:
    """Saliency in [0, 1] as an RGBA heat image of the frame's size: JET colours, alpha = s.

    Meant to be composited over the camera image (Foxglove's Image panel overlays), so a
    salient region is coloured and the rest stays the camera's own picture.
    """
    _s, s8 = _saliency_u8(saliency, height, width)
    out = np.empty((height, width, 4), np.uint8)
    out[:, :, :3] = _jet_rgb(s8)
    out[:, :, 3] = s8
    return out


def saliency_blend(rgb: np.ndarray, saliency: np.ndarray, alpha: float) -> np.ndarray:
    """The frame with the saliency heat blended in, weight ``alpha * s`` per pixel."""
    h, w = rgb.shape[:2]
    s, s8 = _saliency_u8(saliency, h, w)
    w_heat = (np.float32(alpha) * s).astype(np.float32)
    return cv2.blendLinear(np.ascontiguousarray(rgb), _jet_rgb(s8), 1.0 - w_heat, w_heat)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, int(quality)],
    )
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()
