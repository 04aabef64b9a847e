"""Console core: stream statistics, trial bookkeeping and the pictures (numpy/OpenCV only).

No Zenoh and no HTTP here; node.py feeds decoded messages in and web.py serves what comes out.

* :class:`StreamStats` - arrival rate over a sliding window, age, "down" when stale.
* :class:`TrialView` - working areas, dwell timers, collisions and outcome from SimEvents.
* :func:`camera_image` - the first-person RGB, optionally with the saliency blended over it.
* :func:`topdown_image` - occupancy + attentiveness around the robot, with the working areas,
  the robot (footprint, heading) and the repulsive force as an arrow.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

# --------------------------------------------------------------------------- streams


class StreamStats:
    """Arrivals of one stream, on the console's monotonic clock."""

    def __init__(self, stale_after_s: float, window_s: float = 2.0):
        self.stale_after_s = stale_after_s
        self.window_s = window_s
        self._times: deque[float] = deque()
        self.count = 0
        self.last_rx: float | None = None
        self.last_seq: int | None = None
        self.last_stamp: float | None = None

    def rx(self, now: float, seq: int | None = None, stamp: float | None = None) -> None:
        self.count += 1
        self.last_rx, self.last_seq, self.last_stamp = now, seq, stamp
        self._times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()

    def rate_hz(self, now: float) -> float:
        self._trim(now)
        return len(self._times) / self.window_s

    def age_s(self, now: float) -> float | None:
        return None if self.last_rx is None else now - self.last_rx

    def ok(self, now: float) -> bool:
        age = self.age_s(now)
        return age is not None and age <= self.stale_after_s

    def summary(self, now: float, wall_now: float | None = None) -> dict:
        age = self.age_s(now)
        out = {
            "ok": self.ok(now),
            "rate_hz": round(self.rate_hz(now), 1),
            "age_s": None if age is None else round(age, 3),
            "count": self.count,
            "seq": self.last_seq,
            "source_latency_ms": None,
        }
        # Hardware drivers stamp with Unix time; then source -> console latency is meaningful.
        # The simulator stamps with sim time, which says nothing about transport delay.
        if wall_now is not None and self.last_stamp is not None and age is not None:
            lag = wall_now - age - self.last_stamp
            if -1.0 < lag < 5.0:
                out["source_latency_ms"] = round(1000.0 * lag, 1)
        return out


class SeqLatency:
    """Time from a frame's arrival to the arrival of something derived from it (same seq)."""

    def __init__(self, keep: int = 64):
        self._arrivals: dict[int, float] = {}
        self._keep = keep
        self.last_ms: float | None = None

    def source(self, seq: int, now: float) -> None:
        self._arrivals[seq] = now
        if len(self._arrivals) > self._keep:
            for old in sorted(self._arrivals)[: len(self._arrivals) - self._keep]:
                del self._arrivals[old]

    def derived(self, seq: int, now: float) -> float | None:
        t = self._arrivals.get(seq)
        if t is not None:
            self.last_ms = round(1000.0 * (now - t), 1)
        return self.last_ms


# --------------------------------------------------------------------------- trial


class TrialView:
    """What the page shows of the trial, built from SimEvent (kind, data) pairs."""

    def __init__(self, keep_events: int = 12):
        self.env: dict | None = None
        self.progress: dict | None = None
        self.collisions = 0
        self.outcome: str | None = None
        self.summary: dict | None = None
        self.events: deque[dict] = deque(maxlen=keep_events)

    def on_event(self, kind: str, data: dict, stamp: float) -> None:
        if kind == "env_loaded":
            self.env = data
        elif kind == "progress":
            self.progress = data
            self.collisions = int(data.get("collisions", self.collisions))
            return  # periodic: not worth a line in the event list
        elif kind in ("reset", "trial_started"):
            self.outcome, self.summary, self.collisions = None, None, 0
        elif kind == "collision":
            self.collisions = int(data.get("count", self.collisions + 1))
        elif kind == "trial_summary":
            self.summary = data
            self.outcome = str(data.get("outcome", "finished"))
        elif kind == "fall":
            self.outcome = "fall"
        self.events.appendleft({"kind": kind, "stamp": stamp, "data": _short(data)})

    def set_env(self, env: dict) -> None:
        """Geometry learnt from the sim's config reply (when env_loaded was missed)."""
        if self.env is None and isinstance(env, dict):
            self.env = env

    def to_dict(self) -> dict:
        return {
            "env": self.env,
            "progress": self.progress,
            "collisions": self.collisions,
            "outcome": self.outcome,
            "summary": self.summary,
            "events": list(self.events),
        }


def _short(data: dict) -> dict:
    """An event's data without the bulky parts (geometry), for the event list."""
    return {k: v for k, v in data.items() if k not in ("obstacles", "working_areas", "goal")}


# --------------------------------------------------------------------------- camera


def camera_image(
    rgb: np.ndarray, saliency: np.ndarray | None = None, alpha: float = 0.5
) -> np.ndarray:
    """RGB (H x W x 3, uint8), with the saliency (any size, [0, 1]) blended as a heat map."""
    if saliency is None or alpha <= 0:
        return rgb
    h, w = rgb.shape[:2]
    sal: np.ndarray = np.clip(np.nan_to_num(saliency.astype(np.float32)), 0.0, 1.0)
    if sal.shape != (h, w):
        sal = cv2.resize(sal, (w, h), interpolation=cv2.INTER_LINEAR)
    heat = cv2.applyColorMap((sal * 255).astype(np.uint8), cv2.COLORMAP_JET)[:, :, ::-1]
    a = (alpha * sal)[:, :, None]
    return (rgb.astype(np.float32) * (1.0 - a) + heat.astype(np.float32) * a).astype(np.uint8)


def encode_jpeg(rgb: np.ndarray, quality: int = 80) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def encode_png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(
        ".png", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


# --------------------------------------------------------------------------- top-down


@dataclass(frozen=True)
class Grid:
    """A map as the contract sends it: rows along y, columns along x."""

    data: np.ndarray
    origin: tuple
    resolution_m: float


@dataclass(frozen=True)
class View:
    """A square window of the world drawn into ``px`` x ``px`` pixels, +y up."""

    cx: float
    cy: float
    side_m: float
    px: int

    @property
    def m_per_px(self) -> float:
        return self.side_m / self.px

    def to_px(self, x: float, y: float) -> tuple[int, int]:
        s = self.m_per_px
        u = (x - (self.cx - self.side_m / 2)) / s
        v = ((self.cy + self.side_m / 2) - y) / s
        return int(round(u)), int(round(v))

    def to_dict(self) -> dict:
        return {"cx": self.cx, "cy": self.cy, "side_m": self.side_m, "px": self.px}


def sample_grid(grid: Grid, view: View, fill: float, dtype) -> np.ndarray:
    """``grid`` resampled (nearest cell) onto the view's pixels; outside the grid = ``fill``."""
    s, r = view.m_per_px, grid.resolution_m
    x0, y1 = view.cx - view.side_m / 2, view.cy + view.side_m / 2
    ox, oy = float(grid.origin[0]), float(grid.origin[1])
    # inverse map: output pixel (u, v) centre -> source (column, row) of cell centres
    m = np.array(
        [[s / r, 0.0, (x0 + 0.5 * s - ox) / r - 0.5], [0.0, -s / r, (y1 - 0.5 * s - oy) / r - 0.5]]
    )
    src = np.ascontiguousarray(grid.data, dtype=dtype)
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(
        src, m, (view.px, view.px), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=fill
    )


def occupancy_gray(data: np.ndarray) -> np.ndarray:
    """uint8 shades: unknown mid grey, free light, occupied black (as ROS map viewers)."""
    d = data.astype(np.int16)
    gray = 235 - (np.clip(d, 0, 100) * 235) // 100
    return np.where(d < 0, 110, gray).astype(np.uint8)


ATT_COLOUR = np.array([255.0, 140.0, 0.0])  # attentiveness tint (orange)


def tint_attentiveness(img: np.ndarray, att: np.ndarray, floor: float = 0.02) -> np.ndarray:
    """Orange over the cells the operator attends to: opacity 0.3 at ``floor`` up to 1 at 1.

    Attentiveness lives on obstacle cells, often one cell thin; a 3 x 3 dilation keeps such
    walls visible when the view is about one cell per pixel.
    """
    a = cv2.dilate(
        np.clip(np.nan_to_num(att), 0.0, 1.0).astype(np.float32), np.ones((3, 3), np.uint8)
    )
    alpha = np.where(a > floor, 0.3 + 0.7 * a, 0.0)[:, :, None]
    return (img * (1.0 - alpha) + ATT_COLOUR * alpha).astype(np.uint8)


def topdown_image(
    view: View,
    occupancy: Grid | None = None,
    attentiveness: Grid | None = None,
    robot: dict | None = None,
    force_xy=None,
    areas=(),
    goal: dict | None = None,
    footprint_m: float = 0.25,
    m_per_n: float = 0.1,
) -> np.ndarray:
    """RGB picture of the maps around the robot.

    ``robot``: {x, y, yaw, ok}; ``force_xy``: robot-frame force (N), drawn from the robot
    centre at ``m_per_n`` metres per newton; ``areas``: the sim's working areas, each with
    center, half_size, yaw_deg and optional done / inside flags.
    """
    img = np.full((view.px, view.px, 3), 70, np.uint8)
    if occupancy is not None:
        g = sample_grid(
            Grid(occupancy_gray(occupancy.data), occupancy.origin, occupancy.resolution_m),
            view,
            70,
            np.uint8,
        )
        img[:] = g[:, :, None]
    if attentiveness is not None:
        img[:] = tint_attentiveness(img, sample_grid(attentiveness, view, 0.0, np.float32))
    _grid_lines(img, view)
    for area in areas:
        colour = (
            (60, 200, 60)
            if area.get("done")
            else (255, 220, 0)
            if area.get("inside")
            else (0, 190, 255)
        )
        _rect(img, view, area, colour, 2)
    if goal:
        _rect(img, view, goal, (230, 60, 230), 1)
    if robot is not None:
        _robot(img, view, robot, force_xy, footprint_m, m_per_n)
    return img


def _grid_lines(img: np.ndarray, view: View, step_m: float = 1.0) -> None:
    x0, y0 = view.cx - view.side_m / 2, view.cy - view.side_m / 2
    for k in range(math.ceil(x0 / step_m), math.floor((x0 + view.side_m) / step_m) + 1):
        u, _ = view.to_px(k * step_m, 0.0)
        img[:, max(0, min(view.px - 1, u))] //= 2
        img[:, max(0, min(view.px - 1, u))] += 40
    for k in range(math.ceil(y0 / step_m), math.floor((y0 + view.side_m) / step_m) + 1):
        _, v = view.to_px(0.0, k * step_m)
        img[max(0, min(view.px - 1, v)), :] //= 2
        img[max(0, min(view.px - 1, v)), :] += 40


def _rect(img, view: View, rect: dict, colour, thickness: int) -> None:
    try:
        cx, cy = (float(v) for v in rect["center"])
        hx, hy = (float(v) for v in rect["half_size"])
        yaw = math.radians(float(rect.get("yaw_deg", 0.0)))
    except (KeyError, TypeError, ValueError):
        return
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [
        view.to_px(cx + c * dx - s * dy, cy + s * dx + c * dy)
        for dx, dy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))
    ]
    cv2.polylines(img, [np.array(pts, np.int32)], True, colour, thickness, cv2.LINE_AA)


def _robot(img, view: View, robot: dict, force_xy, footprint_m: float, m_per_n: float) -> None:
    x, y, yaw = float(robot["x"]), float(robot["y"]), float(robot["yaw"])
    ok = robot.get("ok", True)
    colour = (30, 120, 255) if ok else (150, 150, 150)
    centre = view.to_px(x, y)
    radius = max(3, int(round(footprint_m / view.m_per_px)))
    cv2.circle(img, centre, radius, colour, 2 if ok else 1, cv2.LINE_AA)
    nose = view.to_px(x + 1.5 * footprint_m * math.cos(yaw), y + 1.5 * footprint_m * math.sin(yaw))
    cv2.line(img, centre, nose, colour, 3, cv2.LINE_AA)
    if force_xy is None:
        return
    fx, fy = float(force_xy[0]), float(force_xy[1])
    if math.hypot(fx, fy) < 1e-3:
        return
    wx = math.cos(yaw) * fx - math.sin(yaw) * fy  # robot frame -> world
    wy = math.sin(yaw) * fx + math.cos(yaw) * fy
    tip = view.to_px(x + m_per_n * wx, y + m_per_n * wy)
    cv2.arrowedLine(img, centre, tip, (230, 30, 30), 3, cv2.LINE_AA, tipLength=0.25)
