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
* the depth saliency S_d (eq. 1) and the fusion S = k_m * S_m + k_d * S_d are
  :mod:`common.perception`'s, because the eye tracker fuses its gaze map by the
  same rule.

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

from common.params import POSITIVE, Int, OneOf, Params, param
from common.perception import FusionParams, from_8bit, fuse, to_8bit

N_LEVELS = 9
CENTRE_LEVELS = (2, 3, 4)
DELTAS = (3, 4)
OUTPUT_LEVEL = 4
ORIENTATIONS_DEG = (0.0, 45.0, 90.0, 135.0)
MIN_FRAME_SIDE_PX = 16
MAX_WORK_PIXELS = 1 << 22  # upsampling of small frames stops here (~4 Mpx)
PEAK_THRESHOLD = 0.1  # local maxima below this fraction of M are not "peaks"

# 3x3 neighbourhoods for the local-maximum test of N(.): all 8 neighbours, and
# the 4 already-scanned ones (so a plateau of equal maxima counts once).
_NB8 = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.uint8)
_NB_PREV = np.array([[1, 1, 1], [1, 0, 0], [0, 0, 0]], np.uint8)
_N_FEATURES = 7  # per pyramid level: I, RG, BY, O0, O45, O90, O135
_N_MAPS = 9  # per (c, s): |I|, R/G, B/Y, G/R, Y/B, |O0|..|O135|


@functools.lru_cache(maxsize=4)
def _map_channels(n_surrounds: int) -> list[int]:
    """cv2.mixChannels pairs that pick the _N_MAPS maps of every surround out of its
    |d|, max(d, 0) and max(-d, 0) stacks (each _N_FEATURES channels; d = centre -
    surround of I, RG, BY, O0..O135): |dI|, R/G, B/Y, G/R, Y/B, |dO| x 4."""
    f = _N_FEATURES
    pairs = []
    for j in range(n_surrounds):
        mag, pos, neg = (3 * j) * f, (3 * j + 1) * f, (3 * j + 2) * f
        picks = [mag, pos + 1, pos + 2, neg + 1, neg + 2, *range(mag + 3, mag + f)]
        for k, src in enumerate(picks):
            pairs += [src, j * _N_MAPS + k]
    return pairs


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
        raise ValueError(
            f"rgb is {rgb.shape[1]}x{rgb.shape[0]}; both sides must be >= {MIN_FRAME_SIDE_PX} px"
        )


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
    offset = (-buf.__array_interface__["data"][0]) % align
    return buf[offset : offset + nbytes].view(np.float32).reshape(shape)


def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (img.shape[1], img.shape[0]) == size:
        return img
    shrink = size[0] <= img.shape[1] and size[1] <= img.shape[0]
    if not shrink:
        return cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
    whole = img.shape[1] % size[0] == 0 and img.shape[0] % size[1] == 0
    if img.ndim == 2 or img.shape[2] <= 4 or whole:
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    # OpenCV's area reduction by a fractional factor takes at most 4 channels.
    return cv2.merge([cv2.resize(ch, size, interpolation=cv2.INTER_AREA) for ch in cv2.split(img)])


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
    # cv2.compare takes a scalar src2 (OpenCV docs); the stubs only allow arrays
    threshold = 0.1 * cv2.minMaxLoc(total)[1]
    lit = cv2.compare(total, threshold, cv2.CMP_GT)  # type: ignore[call-overload]
    peak = cv2.bitwise_and(cv2.max(cv2.max(r8, g8), b8), lit)  # 0 where not lit
    inv = cv2.divide(1.0, peak, dtype=cv2.CV_32F)  # 1 / 0 = 0 for uint8 input
    return cv2.merge(
        [
            np.multiply(total, np.float32(1.0 / 765.0), dtype=np.float32),
            cv2.multiply(rg, inv, dtype=cv2.CV_32F),
            cv2.multiply(by, inv, dtype=cv2.CV_32F),
        ]
    )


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
        phi = math.radians(theta + 90.0)  # wave vector normal to the preferred bar
        ux, uy = k * math.cos(phi), k * math.sin(phi)
        ar, ai = env * np.cos(ux * x), env * np.sin(ux * x)
        br, bi = env * np.cos(uy * x), env * np.sin(uy * x)
        parts = []
        for sign, part, kx, ky in ((1, 0, ar, br), (-1, 0, ai, bi), (1, 1, ar, bi), (1, 1, ai, br)):
            if np.abs(kx).max() > 1e-9 and np.abs(ky).max() > 1e-9:
                parts.append((sign, part, kx.astype(np.float32), ky.astype(np.float32)))
        out.append(parts)
    return out


@dataclass(frozen=True)
class GaborPlan:
    """The separable Gabor parts of :func:`gabor_kernels` with repeated work shared.

    The four orientations use only a few distinct 1-D factors: the 45 and 135 degree
    kernels have the same horizontal factors and vertical factors that differ in sign,
    and 0 and 90 degrees share the plain envelope. Each distinct row filter is run
    once, each distinct (row, column) product once, and every orientation's real and
    imaginary responses are signed sums of those products (5 row and 8 column passes
    instead of 12 two-pass filters; the sums are the same).
    """

    rows: tuple[np.ndarray, ...]  # distinct horizontal kernels
    cols: tuple[np.ndarray, ...]  # distinct vertical kernels
    products: tuple[tuple[int, int], ...]  # (row index, column index)
    terms: tuple[tuple[tuple[tuple[int, int], ...], ...], ...]
    """terms[orientation][part] = ((sign, product index), ...); part 0 real, 1 imaginary."""

    @classmethod
    def from_kernels(cls, kernels: list[list[tuple]]) -> "GaborPlan":
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        products: list[tuple[int, int]] = []

        def find(bank: list[np.ndarray], kern: np.ndarray) -> tuple[int, int]:
            """(index, sign) of ``kern`` in ``bank`` up to sign, adding it if new."""
            for i, b in enumerate(bank):
                for sign in (1, -1):
                    if np.allclose(kern, sign * b, rtol=0.0, atol=1e-7):
                        return i, sign
            bank.append(kern)
            return len(bank) - 1, 1

        terms = []
        for parts in kernels:
            per_part: list[list[tuple[int, int]]] = [[], []]
            for sign, part, kx, ky in parts:
                ix, sx = find(rows, kx)
                iy, sy = find(cols, ky)
                if (ix, iy) not in products:
                    products.append((ix, iy))
                per_part[part].append((sign * sx * sy, products.index((ix, iy))))
            terms.append(tuple(tuple(p) for p in per_part))
        return cls(
            tuple(r.reshape(1, -1) for r in rows),
            tuple(c.reshape(-1, 1) for c in cols),
            tuple(products),
            tuple(terms),
        )


def _signed_sum(
    terms: tuple[tuple[int, int], ...], resp: list[np.ndarray], out: np.ndarray
) -> np.ndarray:
    """sum(sign * resp[i]) into ``out`` (an overall sign is irrelevant to the magnitude)."""
    if not terms:
        out.fill(0.0)
        return out
    if len(terms) == 1:
        return resp[terms[0][1]]
    (s0, i0), rest = terms[0], terms[1:]
    np.copyto(out, resp[i0])
    for sign, i in rest:
        (np.add if sign == s0 else np.subtract)(out, resp[i], out=out)
    return out


def orientation_planes(intensity: np.ndarray, plan: GaborPlan) -> list[np.ndarray]:
    """|I * Gabor_theta| for the four orientations, one float32 HxW array each."""
    h, w = intensity.shape
    border = cv2.BORDER_REFLECT
    rowed = [cv2.filter2D(intensity, cv2.CV_32F, k, borderType=border) for k in plan.rows]
    resp = [
        cv2.filter2D(
            rowed[ix], cv2.CV_32F, plan.cols[iy], dst=_aligned_empty((h, w)), borderType=border
        )
        for ix, iy in plan.products
    ]
    re, im = _aligned_empty((h, w)), _aligned_empty((h, w))  # see _aligned_empty
    return [
        cv2.magnitude(
            _signed_sum(re_terms, resp, re),
            _signed_sum(im_terms, resp, im),
            magnitude=_aligned_empty((h, w)),
        )
        for re_terms, im_terms in plan.terms
    ]


def orientation_energy(intensity: np.ndarray, plan: GaborPlan) -> np.ndarray:
    """|I * Gabor_theta| for the four orientations, float32 HxWx4."""
    return cv2.merge(orientation_planes(intensity, plan))


@functools.lru_cache(maxsize=16)
def _mosaic_layout(
    shapes: tuple[tuple[int, int], ...], pad: int
) -> tuple[tuple[int, int], tuple[tuple[int, int], ...]]:
    """Where each of several images goes in one mosaic, each with a border of ``pad``.

    Columns, left to right: each image goes under the previous one while the column
    stays within the first (largest) image's padded height, else starts a new column.
    Returns the mosaic's (height, width) and each image's top-left (y, x) inside it
    (of the image itself, not of its border)."""
    col_h = shapes[0][0] + 2 * pad
    places, x, y, col_w = [], 0, 0, 0
    for h, w in shapes:
        ph, pw = h + 2 * pad, w + 2 * pad
        if y and y + ph > col_h:
            x, y, col_w = x + col_w, 0, 0
        places.append((y + pad, x + pad))
        y += ph
        col_w = max(col_w, pw)
    return (col_h, x + col_w), tuple(places)


def orientation_pyramid(intensities: list[np.ndarray], plan: GaborPlan) -> list[list[np.ndarray]]:
    """orientation_planes for every image of a pyramid, filtered as one mosaic.

    Each level is placed in a mosaic with a mirrored border as wide as the kernels'
    half length (cv2.BORDER_REFLECT, the border the filters use on a single level),
    so every pixel of every level sees exactly the values it would see filtered
    alone; one set of filter calls then serves all levels (the small levels cost
    per-call overhead, not arithmetic). Returns [level][orientation] views."""
    pad = max(max(k.size for k in plan.rows), max(k.size for k in plan.cols)) // 2
    shapes = tuple(img.shape for img in intensities)
    (mh, mw), places = _mosaic_layout(shapes, pad)
    mosaic = _aligned_empty((mh, mw))
    mosaic.fill(0.0)
    for img, (y, x) in zip(intensities, places, strict=True):
        h, w = img.shape
        mosaic[y - pad : y + h + pad, x - pad : x + w + pad] = cv2.copyMakeBorder(
            img, pad, pad, pad, pad, cv2.BORDER_REFLECT
        )
    planes = orientation_planes(mosaic, plan)
    return [
        [p[y : y + h, x : x + w] for p in planes]
        for (h, w), (y, x) in zip(shapes, places, strict=True)
    ]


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
    """The 4 already-scanned and the 4 other 3x3 neighbours of a pixel of an HxWxC
    map viewed as H x (W*C) (horizontal neighbours are C apart)."""
    prev = np.zeros((3, 2 * c + 1), np.uint8)
    prev[0, ::c] = 1
    prev[1, 0] = 1
    later = np.zeros((3, 2 * c + 1), np.uint8)
    later[2, ::c] = 1
    later[1, 2 * c] = 1
    return prev, later


def _normalise_stack(x: np.ndarray) -> np.ndarray:
    """N(.) on all channels at once; same result as _normalise_one per channel.

    A local maximum is >= its 4 later neighbours and > its 4 already-scanned ones
    (the same test as _normalise_one's >= all 8 and > the scanned 4)."""
    h, w, c = x.shape
    x2 = np.ascontiguousarray(x).reshape(h, w * c)
    prev_k, later_k = _interleaved_kernels(c)
    peak = cv2.reduce(x2, 0, cv2.REDUCE_MAX).reshape(w, c).max(axis=0)
    thresh = np.tile(np.float32(PEAK_THRESHOLD) * peak, w)[None, :]
    is_max = cv2.compare(x2, cv2.dilate(x2, prev_k), cv2.CMP_GT)
    cv2.bitwise_and(is_max, cv2.compare(x2, cv2.dilate(x2, later_k), cv2.CMP_GE), dst=is_max)
    cv2.bitwise_and(is_max, (x2 >= thresh).view(np.uint8), dst=is_max)  # 0 or 1
    count = cv2.reduce(is_max, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).reshape(w, c).sum(axis=0)
    total = (
        cv2.reduce(cv2.bitwise_and(x2, x2, mask=is_max), 0, cv2.REDUCE_SUM, dtype=cv2.CV_32F)
        .reshape(w, c)
        .sum(axis=0, dtype=np.float64)
    )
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
    # cv2.compare takes a scalar src2 (OpenCV docs); the stubs only allow arrays
    above = cv2.compare(x, PEAK_THRESHOLD * peak, cv2.CMP_GE)  # type: ignore[call-overload]
    cv2.bitwise_and(is_max, above, dst=is_max)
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
        self._plan = GaborPlan.from_kernels(
            gabor_kernels(self.params.gabor_wavelength_px, self.params.gabor_sigma_px)
        )

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """S_m in [0, 1], float32, the frame's size."""
        check_rgb(rgb)
        raw = self.raw_map(rgb)
        scaled = raw / max(float(raw.max()), self.params.peak_floor)
        h, w = rgb.shape[:2]
        out = cv2.resize(scaled, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.clip(out, 0.0, 1.0, out=out)

    # -- stages, public for tests and the benchmark --------------------------------

    def pyramids(self, rgb: np.ndarray) -> dict[int, np.ndarray]:
        """Feature pyramids for levels 2..8: {level: HxWx7 float32}, the channels
        I, RG, BY and the orientation energies O0, O45, O90, O135 of that level."""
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
        orient = orientation_pyramid([cv2.extractChannel(f, 0) for f in feats.values()], self._plan)
        return {lev: cv2.merge([f, *o]) for (lev, f), o in zip(feats.items(), orient, strict=True)}

    def conspicuity(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """The three conspicuity maps (I, C, O) at scale 4, before the final N.

        Intensity and orientation maps are |centre - surround|. Each colour
        opponent d = RG(c) - RG(s) (likewise BY) gives two maps, max(d, 0) (red
        centre / green surround) and max(-d, 0) (green / red), normalised
        separately: Itti's four double-opponent pairs R/G, G/R, B/Y, Y/B.

        All maps of one centre level (9 per surround: |I|, R/G, B/Y, G/R, Y/B,
        four |O|) go through N(.) and the reduction to scale 4 as one stack; N(.)
        treats every channel on its own, so this is the per-map model."""
        pyr = self.pyramids(rgb)
        h4, w4 = pyr[OUTPUT_LEVEL].shape[:2]
        per = _N_MAPS
        acc = np.zeros((h4, w4, per * len(DELTAS)), np.float32)
        for c in CENTRE_LEVELS:
            hc, wc = pyr[c].shape[:2]
            parts = []
            for delta in DELTAS:
                diff = cv2.subtract(pyr[c], _resize(pyr[c + delta], (wc, hc)))
                mag = np.abs(diff)
                pos: np.ndarray = mag + diff
                pos *= np.float32(0.5)  # max(d, 0), exactly
                parts += [mag, pos, np.subtract(mag, pos)]  # |d|, max(d, 0), max(-d, 0)
            maps = np.empty((hc, wc, per * len(DELTAS)), np.float32)
            cv2.mixChannels(parts, [maps], _map_channels(len(DELTAS)))
            acc += _resize(normalise_maps(maps), (w4, h4))
        n_pairs = np.float32(len(CENTRE_LEVELS) * len(DELTAS))
        by_map = (
            acc[..., :per] + acc[..., per:]
            if len(DELTAS) == 2
            else acc.reshape(h4, w4, len(DELTAS), per).sum(axis=2)
        )
        o_bar = normalise_maps(by_map[..., 5:] / n_pairs).mean(axis=2)
        o_bar *= np.float32(self.params.orientation_gain)
        return {
            "intensity": by_map[..., 0] / n_pairs,
            "colour": by_map[..., 1:5].sum(axis=2) / (2 * n_pairs),
            "orientation": o_bar,
        }

    def raw_map(self, rgb: np.ndarray) -> np.ndarray:
        """S = (N(I) + N(C) + N(O)) / 3 at scale 4, in the model's own units."""
        maps = self.conspicuity(rgb)
        stack = np.dstack([maps["intensity"], maps["colour"], maps["orientation"]])
        return normalise_maps(stack).mean(axis=2)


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
    quantise = True
    """The node publishes the map as round(255 S) in uint8 (common.schema.UnitArr): a
    quarter of the bytes of float32, at most 1/510 off (docs/contract.md, docs/saliency.md).
    In-process chains that must match the services apply :func:`as_received`."""

    def __init__(self, params: SaliencyParams | None = None):
        self.p = params or SaliencyParams()
        self.pipeline = SaliencyPipeline(self.p, self.p)

    def frame(self, rgb: np.ndarray, depth: np.ndarray) -> SaliencyOutcome:
        try:
            nonfinite = not math.isfinite(cv2.sumElems(depth)[0])  # a NaN or inf anywhere
        except cv2.error:  # a shape OpenCV cannot sum: the pipeline says why
            nonfinite = False
        try:
            saliency = self.pipeline(rgb, depth)
        except ValueError as exc:
            return SaliencyOutcome(None, str(exc), nonfinite)
        return SaliencyOutcome(saliency, depth_nonfinite=nonfinite)


def as_received(saliency: np.ndarray) -> np.ndarray:
    """The map as subscribers decode it when the node publishes it quantised, at most
    1/510 off. For in-process chains that must match the services (services/study)."""
    return from_8bit(to_8bit(saliency))
