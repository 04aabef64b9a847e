"""Perception shared by the saliency service and the eye tracker: the depth saliency
S_d of the paper's eq. (1) and the fusion S = k_m * S_m + k_d * S_d.

The saliency service fuses Itti's image saliency with S_d; the eye tracker fuses its
foveal gaze map with the same S_d by the same rule, so both look down to this module
rather than one service importing the other's core. ``FusionParams`` is the part of
both services' sections that these functions read (same names in both files).

Both functions use OpenCV (its SIMD arithmetic is what the saliency service's timing
and its maps were measured with); it is imported on first use, so importing
``common`` loads no OpenCV (``tests/test_layers.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from common.params import POSITIVE, UNIT, Params, check_sum_to_one, param


def depth_saliency(
    depth: np.ndarray, depth_min_m: float = 0.25, depth_max_m: float = 9.0, min_span_m: float = 0.2
) -> np.ndarray:
    """S_d by the paper's eq. (1): (z_n / Z) * (z_f - Z) / (z_f - z_n), float32 in [0, 1].

    z_n and z_f are the nearest and farthest valid depth in the frame. Invalid
    depth (0, NaN, inf, outside [depth_min_m, depth_max_m]) gives 0. The
    denominator is held at ``min_span_m`` when the valid span is smaller, so a
    flat frame (z_n = z_f, including a single valid pixel) gives 0 everywhere
    and sensor noise on a flat wall is not stretched into [0, 1].
    """
    import cv2  # on first use: importing common loads no OpenCV

    z = np.ascontiguousarray(depth, dtype=np.float32)
    valid = cv2.inRange(z, float(np.float32(depth_min_m)), float(np.float32(depth_max_m)))
    if not cv2.countNonZero(valid):  # (NaN is never in range)
        return np.zeros(z.shape, np.float32)
    z_near, z_far = cv2.minMaxLoc(z, mask=valid)[:2]
    span = max(z_far - z_near, float(min_span_m))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = cv2.divide(np.float32(z_far) - z, z, scale=z_near / span)
    out = cv2.bitwise_and(ratio, ratio, mask=valid)  # invalid depth -> 0
    return np.clip(out, 0.0, 1.0, out=out)


def fuse(s_m: np.ndarray, s_d: np.ndarray, k_m: float = 0.5, k_d: float = 0.5) -> np.ndarray:
    """S = k_m * S_m + k_d * S_d (float32, clipped to [0, 1]); k_m + k_d must be 1."""
    if abs(k_m + k_d - 1.0) > 1e-6 or k_m < 0 or k_d < 0:
        raise ValueError(f"k_m and k_d must be >= 0 and sum to 1 (got {k_m}, {k_d})")
    if s_m.shape != s_d.shape:
        raise ValueError(f"saliency shapes differ: {s_m.shape} vs {s_d.shape}")
    import cv2  # on first use (as above)

    out = cv2.addWeighted(
        s_m.astype(np.float32, copy=False), k_m, s_d.astype(np.float32, copy=False), k_d, 0.0
    )
    return np.clip(out, 0.0, 1.0, out=out)


@dataclass(frozen=True)
class FusionParams(Params):
    """Depth saliency and fusion parameters (paper: k_m = k_d = 0.5)."""

    SECTION: ClassVar[str] = "saliency"
    k_m: float = param(0.5, UNIT)  # image-saliency weight (paper: 0.5)
    k_d: float = param(0.5, UNIT)  # depth-saliency weight (paper: 0.5)
    depth_min_m: float = param(0.25, POSITIVE)  # valid depth range (L515)
    depth_max_m: float = param(9.0, POSITIVE)
    depth_min_span_m: float = param(0.2, POSITIVE)  # eq. 1 denominator floor: flat -> S_d = 0

    def validate(self) -> None:
        check_sum_to_one(self)
        self.require(self.depth_max_m > self.depth_min_m, "depth_max_m", "must exceed depth_min_m")

    def depth(self, depth: np.ndarray) -> np.ndarray:
        return depth_saliency(depth, self.depth_min_m, self.depth_max_m, self.depth_min_span_m)


def to_8bit(x: np.ndarray) -> np.ndarray:
    """The 8-bit form of a [0, 1] map, round(255 x) as uint8 (x clipped to [0, 1] first):
    what the saliency service publishes and ``common.schema.UnitArr`` carries as ``|u1``.
    The one home of the rule; :func:`from_8bit` undoes it to within 1/510."""
    return np.rint(np.clip(x, 0.0, 1.0) * np.float32(255.0)).astype(np.uint8)


def from_8bit(q: np.ndarray) -> np.ndarray:
    """q / 255 as float32: an 8-bit map as a subscriber decodes it."""
    return np.divide(q, np.float32(255.0), dtype=np.float32)
