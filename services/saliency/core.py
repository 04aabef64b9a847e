"""Bottom-up saliency for AME: Itti, Koch and Niebur (1998), depth saliency and fusion.

Pure numpy/OpenCV; no middleware. Everything here is stateless: the same frame
always gives the same map, and no array is shared between calls.

* :class:`IttiModel` -- the image saliency S_m of the paper's Saliency Module,
  the model of Itti, Koch and Niebur, "A model of saliency-based visual attention
  for rapid scene analysis", IEEE PAMI 20(11), 1998: 9-level dyadic Gaussian
  pyramids, intensity, broadly tuned colour channels, Gabor orientation pyramids,
  centre-surround differences at c in {2, 3, 4}, s = c + {3, 4}, the map
  normalisation operator N(.), conspicuity maps at scale 4 and
  S = (N(I) + N(C) + N(O)) / 3, upsampled to the frame size.
* :func:`depth_saliency` -- the paper's eq. (1).
* :func:`fuse` -- S = k_m * S_m + k_d * S_d.

Where the 1998 paper leaves a choice open, the choice is made here and explained
in ``docs/saliency.md`` (amplitude-preserving N(.), the floor that keeps blank
frames low, the colour double-opponent sign, small frames, ``start_level``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

from common.params import POSITIVE, UNIT, Int, OneOf, Params, check_sum_to_one, param

N_LEVELS = 9
CENTRE_LEVELS = (2, 3, 4)
DELTAS = (3, 4)
OUTPUT_LEVEL = 4
ORIENTATIONS_DEG = (0.0, 45.0, 90.0, 135.0)
MIN_FRAME_SIDE_PX = 16
MAX_WORK_PIXELS = 1 << 22       # upsampling of small frames stops here (~4 Mpx)
PEAK_THRESHOLD = 0.1           # local maxima below this fraction of M are not "peaks"

# 3x3 neighbourhoods for the local-maximum test of N(.): all 8 neighbours, and
# the 4 already-scanned ones (so a plateau of equal maxima counts once).
_NB8 = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.uint8)
_NB_PREV = np.array([[1, 1, 1], [1, 0, 0], [0, 0, 0]], np.uint8)
# (I, RG, BY) centre-surround differences -> (RG, BY, -RG, -BY); rectified, these are
# the R/G, B/Y, G/R and Y/B double-opponent maps.
_SPLIT_OPPONENTS = np.array([[0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], np.float32)


@dataclass(frozen=True)
class IttiParams(Params):
    """Free parameters of the model (the defaults are the ones documented)."""

    SECTION: ClassVar[str] = "saliency"
    start_level: int = param(0, OneOf((0, 1, 2)))
    """Pyramid level the frame is first area-resized to (0 = the faithful model).

    Levels 0 and 1 are never centres or surrounds; with 1 or 2 they are skipped
    and the colour features are computed on the smaller image. Benchmarked in
    ``bench/bench_saliency.py``."""
    min_map_side_px: int = param(24, Int(1, 256))
    """Frames whose scale-4 map would have a shorter side below this are
    upsampled by a power of two first, so that small frames keep their detail
    (24: 320x240 and 160x120 run at 640x480, the size the model was made for)."""
    peak_floor: float = param(0.01, POSITIVE)
    """Raw saliency that counts as "fully salient": S is divided by
    max(max(S), peak_floor), so a blank frame stays near 0 instead of being
    stretched to [0, 1]."""
    orientation_gain: float = param(20.0, POSITIVE)
    """Fixed gain on the orientation conspicuity map, calibrated once so that
    canonical intensity, colour and orientation singleton displays give equal
    conspicuity (the job Itti's per-map rescaling does, without rescaling noise)."""
    gabor_wavelength_px: float = param(4.0, POSITIVE)
    gabor_sigma_px: float = param(2.0, POSITIVE)


# --------------------------------------------------------------------- input checks

def check_rgb(rgb: np.ndarray) -> None:
    """Raise ValueError unless ``rgb`` is a usable uint8 HxWx3 image."""
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be a uint8 array (got {getattr(rgb, 'dtype', type(rgb))})")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be HxWx3 (got shape {rgb.shape})")
    if min(rgb.shape[:2]) < MIN_FRAME_SIDE_PX:
        raise ValueError(f"rgb is {rgb.shape[1]}x{rgb.shape[0]}; both sides must be "
                         f">= {MIN_FRAME_SIDE_PX} px")


def check_depth(depth: np.ndarray, shape: tuple[int, int]) -> None:
    """Raise ValueError unless ``depth`` is a float HxW image of the given shape."""
    if not isinstance(depth, np.ndarray) or depth.dtype.kind != "f":
        raise ValueError(f"depth must be a float array (got {getattr(depth, 'dtype', None)})")
    if depth.shape != tuple(shape):
        raise ValueError(f"depth shape {depth.shape} differs from rgb {tuple(shape)}")


# ----------------------------------------------------------------------- pyramids

def level_sizes(width: int, height: int, n: int = N_LEVELS) -> list[tuple[int, int]]:
    """(width, height) of dyadic pyramid levels 0..n-1, as cv2.pyrDown makes them."""
    sizes = [(int(width), int(height))]
    for _ in range(n - 1):
        w, h = sizes[-1]
        sizes.append(((w + 1) // 2, (h + 1) // 2))
    return sizes


def upsample_exponent(width: int, height: int, min_map_side_px: int) -> int:
    """Smallest k >= 0 with the scale-4 map of a 2^k-times larger frame big enough.

    k stops growing before the upsampled frame exceeds MAX_WORK_PIXELS (a very
    thin strip then gets a thinner map rather than gigabytes of pyramid)."""
    k = 0
    while min(level_sizes(width << k, height << k, OUTPUT_LEVEL + 1)[-1]) < min_map_side_px:
        if (width << (k + 1)) * (height << (k + 1)) > MAX_WORK_PIXELS:
            break
        k += 1
    return k


def _pyr_down(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if img.shape[1] == 1 and img.shape[0] == 1:
        return img.copy()
    return cv2.pyrDown(img, dstsize=size)


def _aligned_empty(shape: tuple[int, int], align: int = 64) -> np.ndarray:
    """An uninitialised float32 array whose data starts on an ``align``-byte boundary.

    cv2.magnitude takes a SIMD path or a scalar prologue depending on where its
    arrays start in memory, and the two round differently in the last bit; a
    fixed alignment keeps the model bit-for-bit deterministic from call to call."""
    nbytes = int(np.prod(shape)) * 4
    buf = np.empty(nbytes + align, np.uint8)
    offset = (-buf.ctypes.data) % align
    return buf[offset:offset + nbytes].view(np.float32).reshape(shape)


def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (img.shape[1], img.shape[0]) == size:
        return img
    shrink = size[0] <= img.shape[1] and size[1] <= img.shape[0]
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


# ----------------------------------------------------------------------- features

def opponent_features(rgb: np.ndarray) -> np.ndarray:
    """Stack of I, RG and BY (float32 HxWx3) from a uint8 RGB image.

    I = (r+g+b)/3 in [0, 1]. Where I > max(I)/10 the colour opponents are those of
    Walther and Koch (2006), RG = (r-g)/max(r,g,b) and BY = (b-min(r,g))/max(r,g,b),
    both in [-1, 1], so that pure yellow (BY = -1) has the range of pure blue
    (BY = 1); elsewhere they are 0. They are signed: the centre-surround stage
    splits each into its two double-opponent halves (see ``IttiModel``).
    """
    r8, g8, b8 = cv2.split(rgb)
    total = cv2.add(cv2.add(r8, g8, dtype=cv2.CV_16S), b8, dtype=cv2.CV_16S)  # = 765 I
    rg = cv2.subtract(r8, g8, dtype=cv2.CV_16S)
    by = cv2.subtract(b8, cv2.min(r8, g8), dtype=cv2.CV_16S)
    lit = cv2.compare(total, 0.1 * cv2.minMaxLoc(total)[1], cv2.CMP_GT)
    peak = cv2.bitwise_and(cv2.max(cv2.max(r8, g8), b8), lit)      # 0 where not lit
    inv = cv2.divide(1.0, peak, dtype=cv2.CV_32F)                 # 1 / 0 = 0 for uint8 input
    return cv2.merge([cv2.multiply(total, 1.0 / 765.0, dtype=cv2.CV_32F),
                      cv2.multiply(rg, inv, dtype=cv2.CV_32F),
                      cv2.multiply(by, inv, dtype=cv2.CV_32F)])


def gabor_kernels(wavelength_px: float, sigma_px: float) -> list[list[tuple]]:
    """Separable parts of complex Gabor kernels, one list per orientation.

    A Gabor with an isotropic Gaussian envelope separates into complex 1-D factors
    a(x) b(y); each entry is (sign, part, kx, ky) with real 1-D kernels whose sum
    gives the real or imaginary response. The envelope is scaled so that a grating
    of amplitude A at the preferred frequency gives a response of magnitude ~A.
    """
    half = int(math.ceil(2.5 * sigma_px))
    x = np.arange(-half, half + 1, dtype=np.float64)
    env = np.exp(-0.5 * (x / sigma_px) ** 2)
    env *= math.sqrt(2.0) / env.sum()
    k = 2.0 * math.pi / wavelength_px
    out = []
    for theta in ORIENTATIONS_DEG:
        phi = math.radians(theta + 90.0)       # wave vector normal to the preferred bar
        ux, uy = k * math.cos(phi), k * math.sin(phi)
        ar, ai = env * np.cos(ux * x), env * np.sin(ux * x)
        br, bi = env * np.cos(uy * x), env * np.sin(uy * x)
        parts = []
        for sign, part, kx, ky in ((1, 0, ar, br), (-1, 0, ai, bi), (1, 1, ar, bi), (1, 1, ai, br)):
            if np.abs(kx).max() > 1e-9 and np.abs(ky).max() > 1e-9:
                parts.append((sign, part, kx.astype(np.float32), ky.astype(np.float32)))
        out.append(parts)
    return out


def orientation_energy(intensity: np.ndarray, kernels: list[list[tuple]]) -> np.ndarray:
    """|I * Gabor_theta| for the four orientations, float32 HxWx4."""
    h, w = intensity.shape
    out = np.empty((h, w, len(kernels)), np.float32)
    re, im, mag = (_aligned_empty((h, w)) for _ in range(3))      # see _aligned_empty
    for i, parts in enumerate(kernels):
        acc = (re, im)
        started = [False, False]
        for sign, part, kx, ky in parts:
            resp = cv2.sepFilter2D(intensity, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_REFLECT)
            if not started[part]:
                np.multiply(resp, np.float32(sign), out=acc[part])
                started[part] = True
            elif sign > 0:
                np.add(acc[part], resp, out=acc[part])
            else:
                np.subtract(acc[part], resp, out=acc[part])
        for part in (0, 1):
            if not started[part]:
                acc[part].fill(0.0)
        out[..., i] = cv2.magnitude(re, im, magnitude=mag)
    return out


# ---------------------------------------------------------------- normalisation N

def normalise_maps(x: np.ndarray) -> np.ndarray:
    """Itti's N(.) on every channel of ``x`` (HxW or HxWxC), amplitude-preserving.

    Each map becomes x * (1 - m/M)^2, with M its global maximum and m the mean of
    its other local maxima (3x3, at least a tenth of M; a plateau counts once).
    Itti first rescales every map to a fixed range [0, M]; here a map keeps its
    own units (N(a*x) = a*N(x)), so weak input stays weak, while a map with one
    strong peak is kept and a map with many similar peaks is suppressed, which
    is what N(.) is for. See docs/saliency.md.
    """
    if x.ndim == 2 or x.shape[2] == 1:
        return _normalise_one(x.reshape(x.shape[:2])).reshape(x.shape)
    return _normalise_stack(x)


@functools.lru_cache(maxsize=8)
def _interleaved_kernels(c: int) -> tuple[np.ndarray, np.ndarray]:
    """_NB8 and _NB_PREV for an HxWxC map viewed as H x (W*C): neighbours are C apart."""
    nb = np.zeros((3, 2 * c + 1), np.uint8)
    nb[:, ::c] = 1
    nb[1, c] = 0
    prev = np.zeros((3, 2 * c + 1), np.uint8)
    prev[0, ::c] = 1
    prev[1, 0] = 1
    return nb, prev


def _normalise_stack(x: np.ndarray) -> np.ndarray:
    """N(.) on all channels at once; same result as _normalise_one per channel."""
    h, w, c = x.shape
    x2 = x.reshape(h, w * c)
    nb_k, prev_k = _interleaved_kernels(c)
    peak = cv2.reduce(x2, 0, cv2.REDUCE_MAX).reshape(w, c).max(axis=0)
    thresh = np.tile(np.float32(PEAK_THRESHOLD) * peak, w)[None, :]
    is_max = (x2 >= cv2.dilate(x2, nb_k)) & (x2 > cv2.dilate(x2, prev_k)) & (x2 >= thresh)
    count = cv2.reduce(is_max.view(np.uint8), 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S)
    count = count.reshape(w, c).sum(axis=0)
    total = cv2.reduce(np.where(is_max, x2, np.float32(0.0)), 0, cv2.REDUCE_SUM,
                       dtype=cv2.CV_64F).reshape(w, c).sum(axis=0)
    peak = peak.astype(np.float64)
    alive = peak > 1e-12
    mean_others = np.where(count > 1, (total - peak) / np.maximum(count - 1, 1), 0.0)
    gain = np.where(alive, (1.0 - mean_others / np.where(alive, peak, 1.0)) ** 2, 0.0)
    return (x2 * np.tile(gain.astype(np.float32), w)[None, :]).reshape(x.shape)


def _normalise_one(x: np.ndarray) -> np.ndarray:
    peak = cv2.minMaxLoc(x)[1]
    if not peak > 1e-12:
        return np.zeros_like(x)
    is_max = cv2.compare(x, cv2.dilate(x, _NB8), cv2.CMP_GE)
    cv2.bitwise_and(is_max, cv2.compare(x, cv2.dilate(x, _NB_PREV), cv2.CMP_GT), dst=is_max)
    cv2.bitwise_and(is_max, cv2.compare(x, PEAK_THRESHOLD * peak, cv2.CMP_GE), dst=is_max)
    count = cv2.countNonZero(is_max)
    if count <= 1:
        return x.copy()
    mean_others = (cv2.mean(x, is_max)[0] * count - peak) / (count - 1)
    return x * np.float32((1.0 - mean_others / peak) ** 2)


# ---------------------------------------------------------------------- the model

class IttiModel:
    """Stateless Itti-Koch-Niebur saliency; call it with a uint8 RGB frame."""

    def __init__(self, params: IttiParams | None = None):
        self.params = params or IttiParams()
        self._kernels = gabor_kernels(self.params.gabor_wavelength_px, self.params.gabor_sigma_px)

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """S_m in [0, 1], float32, the frame's size."""
        check_rgb(rgb)
        raw = self.raw_map(rgb)
        scaled = raw / max(float(raw.max()), self.params.peak_floor)
        h, w = rgb.shape[:2]
        out = cv2.resize(scaled, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.clip(out, 0.0, 1.0, out=out)

    # -- stages, public for tests and the benchmark --------------------------------

    def pyramids(self, rgb: np.ndarray) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """Pyramids for levels 2..8: {level: I,RG,BY (HxWx3)}, {level: O0..O135 (HxWx4)}.

        (Two stacks of at most 4 channels each: OpenCV's fast paths stop at 4.)"""
        h, w = rgb.shape[:2]
        k = upsample_exponent(w, h, self.params.min_map_side_px)
        sizes = level_sizes(w << k, h << k)
        start = self.params.start_level
        level = opponent_features(_resize(rgb, sizes[start]))
        for lev in range(start + 1, min(CENTRE_LEVELS) + 1):
            level = _pyr_down(level, sizes[lev])
        feats = {min(CENTRE_LEVELS): level}
        for lev in range(min(CENTRE_LEVELS) + 1, N_LEVELS):
            feats[lev] = _pyr_down(feats[lev - 1], sizes[lev])
        orient = {lev: orientation_energy(np.ascontiguousarray(f[..., 0]), self._kernels)
                  for lev, f in feats.items()}
        return feats, orient

    def conspicuity(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """The three conspicuity maps (I, C, O) at scale 4, before the final N.

        Intensity and orientation maps are |centre - surround|. Each colour
        opponent d = RG(c) - RG(s) (likewise BY) gives two maps, max(d, 0) (red
        centre / green surround) and max(-d, 0) (green / red), normalised
        separately: Itti's four double-opponent pairs R/G, G/R, B/Y, Y/B."""
        feats, orient = self.pyramids(rgb)
        size4 = (feats[OUTPUT_LEVEL].shape[1], feats[OUTPUT_LEVEL].shape[0])
        acc_i = np.zeros((size4[1], size4[0]), np.float32)
        acc_c = np.zeros((size4[1], size4[0], 4), np.float32)     # R/G, B/Y, G/R, Y/B
        acc_o = np.zeros((size4[1], size4[0], 4), np.float32)
        n_pairs = 0
        for c in CENTRE_LEVELS:
            size_c = (feats[c].shape[1], feats[c].shape[0])
            for delta in DELTAS:
                s = c + delta
                diff = cv2.subtract(feats[c], _resize(feats[s], size_c))   # I, RG, BY
                opp = cv2.transform(diff, _SPLIT_OPPONENTS)
                np.maximum(opp, np.float32(0.0), out=opp)
                acc_i += _resize(normalise_maps(np.abs(cv2.extractChannel(diff, 0))), size4)
                acc_c += _resize(normalise_maps(opp), size4)
                o_cs = cv2.absdiff(orient[c], _resize(orient[s], size_c))
                acc_o += _resize(normalise_maps(o_cs), size4)
                n_pairs += 1
        o_bar = normalise_maps(acc_o / np.float32(n_pairs)).mean(axis=2)
        o_bar *= np.float32(self.params.orientation_gain)
        return {"intensity": acc_i / np.float32(n_pairs),
                "colour": acc_c.sum(axis=2) / np.float32(2 * n_pairs),
                "orientation": o_bar}

    def raw_map(self, rgb: np.ndarray) -> np.ndarray:
        """S = (N(I) + N(C) + N(O)) / 3 at scale 4, in the model's own units."""
        maps = self.conspicuity(rgb)
        stack = np.dstack([maps["intensity"], maps["colour"], maps["orientation"]])
        return normalise_maps(stack).mean(axis=2)


# ------------------------------------------------------------------ depth, fusion

def depth_saliency(depth: np.ndarray, depth_min_m: float = 0.25, depth_max_m: float = 9.0,
                   min_span_m: float = 0.2) -> np.ndarray:
    """S_d by the paper's eq. (1): (z_n / Z) * (z_f - Z) / (z_f - z_n), float32 in [0, 1].

    z_n and z_f are the nearest and farthest valid depth in the frame. Invalid
    depth (0, NaN, inf, outside [depth_min_m, depth_max_m]) gives 0. The
    denominator is held at ``min_span_m`` when the valid span is smaller, so a
    flat frame (z_n = z_f, including a single valid pixel) gives 0 everywhere
    and sensor noise on a flat wall is not stretched into [0, 1].
    """
    z = np.ascontiguousarray(depth, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = (z >= np.float32(depth_min_m)) & (z <= np.float32(depth_max_m))  # NaN: False
    mask = valid.view(np.uint8)
    if not cv2.countNonZero(mask):
        return np.zeros(z.shape, np.float32)
    z_near, z_far = cv2.minMaxLoc(z, mask=mask)[:2]
    span = max(z_far - z_near, float(min_span_m))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = cv2.divide(np.float32(z_far) - z, z, scale=z_near / span)
    out[~valid] = 0.0
    return np.clip(out, 0.0, 1.0, out=out)


def fuse(s_m: np.ndarray, s_d: np.ndarray, k_m: float = 0.5, k_d: float = 0.5) -> np.ndarray:
    """S = k_m * S_m + k_d * S_d (float32, clipped to [0, 1]); k_m + k_d must be 1."""
    if abs(k_m + k_d - 1.0) > 1e-6 or k_m < 0 or k_d < 0:
        raise ValueError(f"k_m and k_d must be >= 0 and sum to 1 (got {k_m}, {k_d})")
    if s_m.shape != s_d.shape:
        raise ValueError(f"saliency shapes differ: {s_m.shape} vs {s_d.shape}")
    out = cv2.addWeighted(s_m.astype(np.float32, copy=False), k_m,
                          s_d.astype(np.float32, copy=False), k_d, 0.0)
    return np.clip(out, 0.0, 1.0, out=out)


@dataclass(frozen=True)
class FusionParams(Params):
    """Depth saliency and fusion parameters (paper: k_m = k_d = 0.5)."""

    SECTION: ClassVar[str] = "saliency"
    k_m: float = param(0.5, UNIT)                 # image-saliency weight (paper: 0.5)
    k_d: float = param(0.5, UNIT)                 # depth-saliency weight (paper: 0.5)
    depth_min_m: float = param(0.25, POSITIVE)    # valid depth range (L515)
    depth_max_m: float = param(9.0, POSITIVE)
    depth_min_span_m: float = param(0.2, POSITIVE)  # eq. 1 denominator floor: flat -> S_d = 0

    def validate(self) -> None:
        check_sum_to_one(self)
        self.require(self.depth_max_m > self.depth_min_m, "depth_max_m",
                     "must exceed depth_min_m")

    def depth(self, depth: np.ndarray) -> np.ndarray:
        return depth_saliency(depth, self.depth_min_m, self.depth_max_m, self.depth_min_span_m)


class SaliencyPipeline:
    """S = k_m * S_m(rgb) + k_d * S_d(depth) for one RGB-D frame (weight 0 skips a stage)."""

    def __init__(self, itti: IttiParams | None = None, fusion: FusionParams | None = None):
        self.model = IttiModel(itti)
        self.fusion = fusion or FusionParams()

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        check_rgb(rgb)
        check_depth(depth, rgb.shape[:2])
        f = self.fusion
        s_m = self.model(rgb) if f.k_m > 0 else np.zeros(rgb.shape[:2], np.float32)
        s_d = f.depth(depth) if f.k_d > 0 else np.zeros(rgb.shape[:2], np.float32)
        return fuse(s_m, s_d, f.k_m, f.k_d)


@dataclass(frozen=True)
class SaliencyParams(FusionParams, IttiParams):
    """The saliency service's parameters: the model's and the fusion's."""


@dataclass(frozen=True)
class SaliencyOutcome:
    """One frame: the map (None when the frame was rejected, ``error`` says why) and
    whether its depth had NaN/inf pixels (they get depth saliency 0)."""

    saliency: np.ndarray | None
    error: str = ""
    depth_nonfinite: bool = False


class SaliencyStep:
    """The saliency service's behaviour, transport-free: the node and the lockstep study
    both call :meth:`frame` with a decoded RGB-D frame. Stateless between frames."""

    source = "itti"

    def __init__(self, params: SaliencyParams | None = None):
        self.p = params or SaliencyParams()
        self.pipeline = SaliencyPipeline(self.p, self.p)

    def frame(self, rgb: np.ndarray, depth: np.ndarray) -> SaliencyOutcome:
        nonfinite = not np.isfinite(depth).all()
        try:
            saliency = self.pipeline(rgb, depth)
        except ValueError as exc:
            return SaliencyOutcome(None, str(exc), nonfinite)
        return SaliencyOutcome(saliency, depth_nonfinite=nonfinite)
