"""Gaze-based saliency: a foveal Gaussian around the measured gaze point.

Pure numpy; no middleware. The map replaces the Itti saliency S_m of the
saliency service, so it is optionally fused with the same depth saliency by
the same rule (``common.perception.fuse``).

Conventions
  * Gaze arrives as Pupil's ``norm_pos`` on the operator's screen, which shows
    the camera image: x, y in [0, 1], origin at the bottom-left corner.
  * Pixel coordinates follow OpenCV (pixel (0, 0)'s centre is at u = v = 0), so
    norm_pos (x, y) is the pixel point (x W - 0.5, (1 - y) H - 0.5).
  * The fovea's width is an angle: the map is exp(-a^2 / (2 sigma^2)) with ``a``
    the angle between the camera ray through each pixel and the ray through the
    gaze point, computed from the frame's intrinsics (fx, fy, cx, cy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from common.params import POSITIVE, UNIT, Num, param
from common.perception import FusionParams, fuse


@dataclass(frozen=True)
class GazeSample:
    """One gaze estimate. ``t_s`` is on the local monotonic clock (time.monotonic)."""

    t_s: float
    x: float  # norm_pos x, 0 = left edge of the screen, 1 = right edge
    y: float  # norm_pos y, 0 = bottom edge, 1 = top edge
    confidence: float  # 0..1 (Pupil's pupil-detection confidence)
    on_surface: bool = True


LOST_NO_GAZE = "no_gaze"
LOST_TIMEOUT = "timeout"
LOST_LOW_CONFIDENCE = "low_confidence"
LOST_OFF_SCREEN = "off_screen"


def gaze_lost_reason(
    sample: GazeSample | None, now_s: float, confidence_min: float, timeout_s: float
) -> str | None:
    """Why ``sample`` cannot be used for a frame at ``now_s`` (None if it can).

    A blink shows up as low confidence. Gaze off the screen (the surface tracker's
    ``on_surf`` false, or outside [0, 1]) says nothing about the camera image.
    """
    if sample is None:
        return LOST_NO_GAZE
    if not (
        math.isfinite(sample.x)
        and math.isfinite(sample.y)
        and math.isfinite(sample.confidence)
        and math.isfinite(sample.t_s)
    ):
        return LOST_LOW_CONFIDENCE
    if now_s - sample.t_s > timeout_s:
        return LOST_TIMEOUT
    if sample.confidence < confidence_min:
        return LOST_LOW_CONFIDENCE
    if not sample.on_surface or not (0.0 <= sample.x <= 1.0 and 0.0 <= sample.y <= 1.0):
        return LOST_OFF_SCREEN
    return None


def gaze_pixel(x: float, y: float, width: int, height: int) -> tuple[float, float]:
    """norm_pos (origin bottom-left) -> pixel (u, v) with OpenCV's pixel-centre convention."""
    return x * width - 0.5, (1.0 - y) * height - 0.5


def foveal_map(
    width: int, height: int, K: tuple, gaze_uv: tuple[float, float], sigma_deg: float
) -> np.ndarray:
    """exp(-a^2 / (2 sigma^2)) over the frame, a = angle to the gaze ray; float32 HxW."""
    if width < 1 or height < 1:
        raise ValueError(f"frame size must be positive (got {width}x{height})")
    fx, fy, cx, cy = (float(k) for k in K)
    if not (fx > 0 and fy > 0):
        raise ValueError(f"focal lengths must be positive (got fx={fx}, fy={fy})")
    if not sigma_deg > 0:
        raise ValueError(f"sigma_deg must be positive (got {sigma_deg})")
    gx, gy = (gaze_uv[0] - cx) / fx, (gaze_uv[1] - cy) / fy
    xs = ((np.arange(width, dtype=np.float32) - np.float32(cx)) / np.float32(fx))[None, :]
    ys = ((np.arange(height, dtype=np.float32) - np.float32(cy)) / np.float32(fy))[:, None]
    dot = xs * np.float32(gx) + ys * np.float32(gy) + np.float32(1.0)
    dot /= np.sqrt(xs * xs + ys * ys + np.float32(1.0))
    dot *= np.float32(1.0 / math.sqrt(gx * gx + gy * gy + 1.0))
    angle = np.arccos(np.clip(dot, -1.0, 1.0, out=dot), out=dot)
    angle *= np.float32(1.0 / math.radians(sigma_deg))
    np.square(angle, out=angle)
    angle *= np.float32(-0.5)
    return np.exp(angle, out=angle)


def sigma_px_at_centre(K: tuple, sigma_deg: float) -> tuple[float, float]:
    """The fovea's sigma in pixels (x, y) for gaze at the principal point."""
    t = math.tan(math.radians(sigma_deg))
    return float(K[0]) * t, float(K[1]) * t


# ---------------------------------------------------------------- the step


@dataclass(frozen=True)
class GazeParams(FusionParams):
    """The gaze map's parameters, and the saliency core's fusion ones (same names)."""

    SECTION: ClassVar[str] = "eyetracker"
    confidence_min: float = param(0.6, UNIT)  # gaze below this confidence counts as lost
    fovea_sigma_deg: float = param(2.0, Num(1e-3, 90.0))  # foveal sigma, degrees of visual angle
    gaze_timeout_s: float = param(0.2, POSITIVE)  # no gaze sample newer than this -> lost
    fuse_depth: bool = False  # S = k_m fovea + k_d S_d


@dataclass(frozen=True)
class GazeOutcome:
    """One frame: the saliency map, or None and why the gaze was lost."""

    saliency: np.ndarray | None
    lost: str | None = None


class EyetrackerStep:
    """The eye tracker's behaviour, transport-free: the newest gaze sample and a frame's
    geometry (and depth) -> a foveal saliency map, or the reason gaze was lost (then no
    map: the memory decays, the conservative outcome)."""

    source = "gaze"

    def __init__(self, params: GazeParams | None = None):
        self.p = params or GazeParams()

    def frame(
        self,
        sample: GazeSample | None,
        now_s: float,
        width: int,
        height: int,
        K,
        depth: np.ndarray | None = None,
    ) -> GazeOutcome:
        p = self.p
        reason = gaze_lost_reason(sample, now_s, p.confidence_min, p.gaze_timeout_s)
        if reason is not None or sample is None:
            return GazeOutcome(None, reason or LOST_NO_GAZE)
        uv = gaze_pixel(sample.x, sample.y, width, height)
        saliency = foveal_map(width, height, K, uv, p.fovea_sigma_deg)
        if p.fuse_depth and depth is not None:
            saliency = fuse(saliency, p.depth(depth), p.k_m, p.k_d)
        return GazeOutcome(np.ascontiguousarray(saliency))
