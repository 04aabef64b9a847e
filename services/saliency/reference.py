"""A straightforward, unoptimised implementation of the same Itti-Koch-Niebur model.

Written for clarity, not speed: float64 throughout, every channel (I, RG, BY)
gets its own full-resolution Gaussian pyramid built by a 2-D
5x5 convolution followed by decimation, orientation uses full 2-D Gabor kernels,
and N(.) finds local maxima by comparing shifted copies. It follows the same
choices as :mod:`services.saliency.core` (see docs/saliency.md), so the two
agree to float precision: the tests use it as an oracle and
``bench/bench_saliency.py`` as the baseline the fast core is timed against.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .core import (
    CENTRE_LEVELS,
    DELTAS,
    N_LEVELS,
    ORIENTATIONS_DEG,
    OUTPUT_LEVEL,
    PEAK_THRESHOLD,
    IttiParams,
    check_rgb,
    level_sizes,
    upsample_exponent,
)

_BINOMIAL = np.outer([1, 4, 6, 4, 1], [1, 4, 6, 4, 1]) / 256.0


def _reduce(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """One pyramid step: 5x5 Gaussian blur, keep even rows and columns."""
    blurred = cv2.filter2D(img, cv2.CV_64F, _BINOMIAL, borderType=cv2.BORDER_REFLECT_101)
    return blurred[::2, ::2][: size[1], : size[0]].copy()


def _pyramid(img: np.ndarray, sizes: list[tuple[int, int]], start: int) -> dict[int, np.ndarray]:
    pyr = {start: img}
    for lev in range(start + 1, N_LEVELS):
        pyr[lev] = _reduce(pyr[lev - 1], sizes[lev])
    return pyr


def _gabor_2d(theta_deg: float, wavelength: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    half = int(math.ceil(2.5 * sigma))
    y, x = np.mgrid[-half : half + 1, -half : half + 1].astype(np.float64)
    env1 = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    env1 *= math.sqrt(2.0) / env1.sum()
    env = np.outer(env1, env1)
    phi = math.radians(theta_deg + 90.0)
    k = 2.0 * math.pi / wavelength
    phase = k * (math.cos(phi) * x + math.sin(phi) * y)
    return env * np.cos(phase), env * np.sin(phase)


def _local_maxima(x: np.ndarray) -> np.ndarray:
    """Values of the 3x3 local maxima of x (a plateau counted once)."""
    h, w = x.shape
    padded = np.pad(x, 1, constant_values=-np.inf)
    is_max = np.ones_like(x, dtype=bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            nb = padded[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            earlier = dy < 0 or (dy == 0 and dx < 0)
            is_max &= (x > nb) if earlier else (x >= nb)
    return x[is_max]


def normalise(x: np.ndarray) -> np.ndarray:
    peak = x.max()
    if not peak > 1e-12:
        return np.zeros_like(x)
    maxima = _local_maxima(x)
    maxima = maxima[maxima >= PEAK_THRESHOLD * peak]
    if maxima.size <= 1:
        return x.copy()
    mean_others = (maxima.sum() - peak) / (maxima.size - 1)
    return x * (1.0 - mean_others / peak) ** 2


def _up(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (img.shape[1], img.shape[0]) == size:
        return img
    return cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)


def _down(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (img.shape[1], img.shape[0]) == size:
        return img
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def _base_image(rgb: np.ndarray, params: IttiParams) -> tuple[np.ndarray, list]:
    h, w = rgb.shape[:2]
    k = upsample_exponent(w, h, params.min_map_side_px)
    sizes = level_sizes(w << k, h << k)
    size = sizes[params.start_level]
    if size != (w, h):
        shrink = size[0] <= w
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return rgb.astype(np.float64), sizes


def raw_map(rgb: np.ndarray, params: IttiParams | None = None) -> np.ndarray:
    """S at scale 4 in the model's own units, computed the slow and obvious way."""
    params = params or IttiParams()
    f, sizes = _base_image(rgb, params)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    total = r + g + b
    intensity = total / 765.0
    keep = intensity > 0.1 * intensity.max()
    peak = np.where(keep, np.maximum(np.maximum(r, g), b), 1.0)
    channels = {
        "I": intensity,
        "RG": np.where(keep, (r - g) / peak, 0.0),  # Walther & Koch (2006)
        "BY": np.where(keep, (b - np.minimum(r, g)) / peak, 0.0),
    }
    start = params.start_level
    pyr = {name: _pyramid(ch, sizes, start) for name, ch in channels.items()}
    gabors = [
        _gabor_2d(t, params.gabor_wavelength_px, params.gabor_sigma_px) for t in ORIENTATIONS_DEG
    ]
    orient = []
    for even, odd in gabors:
        levels = {}
        for lev in range(min(CENTRE_LEVELS), N_LEVELS):
            img = pyr["I"][lev]
            re = cv2.filter2D(img, cv2.CV_64F, even, borderType=cv2.BORDER_REFLECT)
            im = cv2.filter2D(img, cv2.CV_64F, odd, borderType=cv2.BORDER_REFLECT)
            levels[lev] = np.sqrt(re**2 + im**2)
        orient.append(levels)

    size4 = (pyr["I"][OUTPUT_LEVEL].shape[1], pyr["I"][OUTPUT_LEVEL].shape[0])
    i_bar = np.zeros(size4[::-1])
    c_bar = np.zeros(size4[::-1])
    o_parts = [np.zeros(size4[::-1]) for _ in ORIENTATIONS_DEG]
    pairs = [(c, c + d) for c in CENTRE_LEVELS for d in DELTAS]
    for c, s in pairs:
        size_c = (pyr["I"][c].shape[1], pyr["I"][c].shape[0])
        i_cs = np.abs(pyr["I"][c] - _up(pyr["I"][s], size_c))
        rg = pyr["RG"][c] - _up(pyr["RG"][s], size_c)
        by = pyr["BY"][c] - _up(pyr["BY"][s], size_c)
        pairs4 = (np.maximum(rg, 0), np.maximum(-rg, 0), np.maximum(by, 0), np.maximum(-by, 0))
        i_bar += _down(normalise(i_cs), size4)
        c_bar += _down(sum(normalise(m) for m in pairs4), size4)  # R/G, G/R, B/Y, Y/B
        for j, levels in enumerate(orient):
            o_cs = np.abs(levels[c] - _up(levels[s], size_c))
            o_parts[j] += _down(normalise(o_cs), size4)
    n = len(pairs)
    o_bar = sum(normalise(p / n) for p in o_parts) / len(o_parts) * params.orientation_gain
    return (normalise(i_bar / n) + normalise(c_bar / (2 * n)) + normalise(o_bar)) / 3.0


def saliency(rgb: np.ndarray, params: IttiParams | None = None) -> np.ndarray:
    """S_m in [0, 1] at the frame's size (the reference twin of ``IttiModel.__call__``)."""
    params = params or IttiParams()
    check_rgb(rgb)
    raw = raw_map(rgb, params)
    scaled = raw / max(raw.max(), params.peak_floor)
    h, w = rgb.shape[:2]
    return np.clip(cv2.resize(scaled, (w, h), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
