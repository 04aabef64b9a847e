"""The saliency core: Itti-Koch-Niebur pop-out, blank frames, sizes, depth (eq. 1), fusion."""

import cv2
import numpy as np
import pytest

from common.perception import depth_saliency, fuse
from services.saliency import reference
from services.saliency.core import IttiModel, IttiParams, normalise_maps

RED, GREEN, BLUE, YELLOW = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0)
GRID = (4, 3)
SIZES = [(64, 48), (320, 180), (200, 300), (640, 480)]
POSITIONS = [(0, 0), (2, 1), (3, 2)]
MODEL = IttiModel()


def scene(w, h, item, odd_item, odd_at, bg=(40, 40, 40)):
    """A GRID of identical items with one odd item; returns image and the odd cell's box."""
    img = np.full((h, w, 3), bg, np.uint8)
    cw, ch = w / GRID[0], h / GRID[1]
    for j in range(GRID[1]):
        for i in range(GRID[0]):
            spec = odd_item if (i, j) == odd_at else item
            draw(img, (i + 0.5) * cw, (j + 0.5) * ch, min(cw, ch), spec)
    i, j = odd_at
    return img, (i * cw, j * ch, (i + 1) * cw, (j + 1) * ch)


def draw(img, cx, cy, cell, spec):
    kind, colour, angle_deg = spec
    if kind == "disk":
        radius = max(1, int(round(cell * 0.22)))
        cv2.circle(img, (int(round(cx)), int(round(cy))), radius, colour, -1, cv2.LINE_AA)
    else:
        box = cv2.boxPoints(((cx, cy), (max(1.0, cell * 0.12), cell * 0.55), angle_deg))
        cv2.fillConvexPoly(img, box.astype(np.int32), colour, cv2.LINE_AA)


def assert_pops_out(img, box, model=MODEL):
    s = model(img)
    assert s.shape == img.shape[:2] and s.dtype == np.float32
    v, u = np.unravel_index(np.argmax(s), s.shape)
    x0, y0, x1, y1 = box
    assert x0 <= u <= x1 and y0 <= v <= y1, f"most salient pixel {(u, v)} is outside {box}"


# -------------------------------------------------------------------------- pop-out

COLOURS = {"red": RED, "green": GREEN, "blue": BLUE, "yellow": YELLOW}
COLOUR_CASES = [
    "red-blue",
    "red-yellow",
    "green-blue",
    "green-yellow",
    "blue-red",
    "blue-green",
    "yellow-red",
    "yellow-green",
    "yellow-blue",
]  # singleton-distractors


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("case", COLOUR_CASES)
def test_colour_singleton_pops_out(size, case):
    odd, distractor = (COLOURS[name] for name in case.split("-"))
    for at in POSITIONS:
        img, box = scene(*size, ("disk", distractor, 0), ("disk", odd, 0), at)
        assert_pops_out(img, box)


@pytest.mark.parametrize(
    "odd,distractor",
    [((255, 0, 0), (0, 0, 255)), ((0, 0, 255), (0, 255, 0)), ((128, 128, 0), (255, 0, 0))],
)
def test_equal_luminance_colour_singleton_pops_out(odd, distractor):
    """Same (r+g+b)/3 for singleton and distractors: only the colour channel can find it."""
    for size in [(64, 48), (640, 480)]:
        for at in POSITIONS:
            img, box = scene(*size, ("disk", distractor, 0), ("disk", odd, 0), at)
            assert_pops_out(img, box)


@pytest.mark.parametrize("size", SIZES + [(1024, 768)], ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("odd_deg,distractor_deg", [(90, 0), (0, 90), (135, 45), (45, 135)])
def test_orientation_singleton_pops_out(size, odd_deg, distractor_deg):
    white = (255, 255, 255)
    for at in POSITIONS:
        img, box = scene(*size, ("bar", white, distractor_deg), ("bar", white, odd_deg), at)
        assert_pops_out(img, box)


@pytest.mark.parametrize("size", SIZES + [(1024, 768)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_intensity_singleton_pops_out(size):
    for at in POSITIONS:
        img, box = scene(*size, ("disk", (110, 110, 110), 0), ("disk", (255, 255, 255), 0), at)
        assert_pops_out(img, box)


@pytest.mark.parametrize("start_level", [1, 2])
def test_pop_out_survives_the_documented_downscale(start_level):
    model = IttiModel(IttiParams(start_level=start_level))
    for size in [(64, 48), (640, 480)]:
        img, box = scene(*size, ("disk", BLUE, 0), ("disk", RED, 0), (2, 1))
        assert_pops_out(img, box, model)
        img, box = scene(*size, ("bar", (255,) * 3, 0), ("bar", (255,) * 3, 90), (1, 2))
        assert_pops_out(img, box, model)


# ------------------------------------------------------------------ blank frames


@pytest.mark.parametrize(
    "value", [(0, 0, 0), (128, 128, 128), (255, 255, 255), (200, 30, 30), (20, 20, 180)]
)
def test_uniform_frame_is_not_salient(value):
    img = np.full((480, 640, 3), value, np.uint8)
    assert float(MODEL(img).max()) < 1e-3


def test_camera_noise_and_vignetting_stay_low():
    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:480, 0:640]
    vignette = 140 - 5 * (((x - 320) / 320.0) ** 2 + ((y - 240) / 240.0) ** 2)
    img = vignette[..., None] + rng.normal(0, 2.0, (480, 640, 3))
    img = np.clip(img, 0, 255).astype(np.uint8)
    assert float(MODEL(img).max()) < 0.15


def test_a_busy_frame_reaches_full_scale():
    img, _ = scene(640, 480, ("disk", BLUE, 0), ("disk", RED, 0), (1, 1))
    assert float(MODEL(img).max()) == pytest.approx(1.0, abs=1e-3)


# ------------------------------------------------------------ sizes, determinism


@pytest.mark.parametrize(
    "size",
    [
        (64, 48),
        (65, 49),
        (48, 64),
        (16, 16),
        (300, 17),
        (1000, 64),
        (333, 250),
        (1024, 768),
        (4096, 16),
    ],
)
def test_every_frame_size_gives_a_map_of_that_size(size):
    rng = np.random.default_rng(size[0] * 7 + size[1])
    img = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    s = MODEL(img)
    assert s.shape == (size[1], size[0]) and s.dtype == np.float32
    assert np.isfinite(s).all() and s.min() >= 0.0 and s.max() <= 1.0


def test_same_input_same_output_and_no_shared_memory():
    img, _ = scene(320, 240, ("disk", GREEN, 0), ("disk", BLUE, 0), (0, 2))
    before = img.copy()
    a, b = MODEL(img), MODEL(img)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(img, before)
    assert not np.shares_memory(a, b) and not np.shares_memory(a, img)
    other, _ = scene(320, 240, ("disk", RED, 0), ("disk", YELLOW, 0), (3, 0))
    MODEL(other)
    np.testing.assert_array_equal(MODEL(img), a)  # nothing carried between frames


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros((48, 64, 3), np.float32), "uint8"),
        (np.zeros((48, 64), np.uint8), "HxWx3"),
        (np.zeros((48, 64, 4), np.uint8), "HxWx3"),
        (np.zeros((0, 0, 3), np.uint8), ">= 16"),
        (np.zeros((8, 64, 3), np.uint8), ">= 16"),
    ],
)
def test_bad_rgb_raises_a_clear_error(bad, match):
    with pytest.raises(ValueError, match=match):
        MODEL(bad)


@pytest.mark.parametrize("size", [(64, 48), (160, 120), (320, 240)])
@pytest.mark.parametrize("start_level", [0, 2])
def test_fast_core_matches_the_reference_implementation(size, start_level):
    rng = np.random.default_rng(size[0])
    img = np.full((size[1], size[0], 3), 120, np.uint8)
    for _ in range(25):
        x, y = int(rng.integers(0, size[0])), int(rng.integers(0, size[1]))
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        cv2.rectangle(img, (x, y), (x + size[0] // 8, y + size[1] // 10), colour, -1)
    params = IttiParams(start_level=start_level)
    fast, ref = IttiModel(params).raw_map(img), reference.raw_map(img, params)
    assert fast.shape == ref.shape
    assert np.corrcoef(fast.ravel(), ref.ravel())[0, 1] > 0.999
    assert np.abs(fast - ref).max() < 0.05 * ref.max()


def test_params_are_validated():
    with pytest.raises(ValueError, match="start_level"):
        IttiParams(start_level=3)
    with pytest.raises(ValueError, match="peak_floor"):
        IttiParams(peak_floor=0.0)


# ---------------------------------------------------------------- N operator


def test_normalisation_keeps_a_single_peak_and_suppresses_many():
    one = np.zeros((30, 40), np.float32)
    one[10, 10] = 1.0
    np.testing.assert_array_equal(normalise_maps(one), one)
    many = np.zeros((30, 40), np.float32)
    many[5::10, 5::10] = 1.0
    assert float(normalise_maps(many).max()) == pytest.approx(0.0, abs=1e-6)


def test_normalisation_counts_a_plateau_once_and_preserves_amplitude():
    plateau = np.zeros((30, 40), np.float32)
    plateau[10, 10:12] = 0.5  # one peak, two pixels wide
    np.testing.assert_allclose(normalise_maps(plateau), plateau)
    two = np.zeros((30, 40), np.float32)
    two[5, 5], two[20, 30] = 1.0, 0.5  # m = 0.5 -> gain 0.25
    np.testing.assert_allclose(normalise_maps(two), two * 0.25, rtol=1e-6)
    np.testing.assert_allclose(normalise_maps(3 * two), 3 * normalise_maps(two), rtol=1e-6)
    assert not normalise_maps(np.zeros((5, 5), np.float32)).any()


# --------------------------------------------------------------------- depth eq. 1


def test_depth_saliency_follows_eq1():
    z = np.array([[1.0, 2.0], [3.0, 5.0]], np.float32)
    expected = (1.0 / z) * (5.0 - z) / (5.0 - 1.0)
    np.testing.assert_allclose(depth_saliency(z), expected, rtol=1e-6)
    assert depth_saliency(z)[0, 0] == pytest.approx(1.0)  # nearest is 1
    assert depth_saliency(z)[1, 1] == 0.0  # farthest is 0


def test_invalid_depth_gives_zero_and_is_ignored_for_the_range():
    z = np.array([[0.0, np.nan, np.inf, -1.0], [0.1, 12.0, 1.0, 3.0]], np.float32)
    s = depth_saliency(z, depth_min_m=0.25, depth_max_m=9.0)
    assert (s[0] == 0).all() and s[1, 0] == 0 and s[1, 1] == 0
    assert s[1, 2] == pytest.approx(1.0) and s[1, 3] == 0.0  # z_n = 1, z_f = 3


@pytest.mark.parametrize(
    "z",
    [
        np.full((4, 4), 2.0, np.float32),
        np.array([[0, 0], [0, 1.5]], np.float32),
        np.zeros((3, 3), np.float32),
        np.full((3, 3), np.nan, np.float32),
    ],
)
def test_degenerate_depth_gives_zero(z):
    s = depth_saliency(z)
    assert s.shape == z.shape and s.dtype == np.float32 and not s.any()


def test_depth_noise_on_a_flat_wall_is_not_stretched():
    rng = np.random.default_rng(3)
    z = (2.0 + rng.normal(0, 0.003, (48, 64))).astype(np.float32)
    assert float(depth_saliency(z, min_span_m=0.2).max()) < 0.15
    assert float(depth_saliency(z, min_span_m=1e-9).max()) > 0.9  # eq. 1 unguarded


def test_fusion_is_the_weighted_sum():
    s_m = np.array([[1.0, 0.0]], np.float32)
    s_d = np.array([[0.0, 1.0]], np.float32)
    np.testing.assert_allclose(fuse(s_m, s_d, 0.7, 0.3), [[0.7, 0.3]], rtol=1e-6)
    with pytest.raises(ValueError, match="sum to 1"):
        fuse(s_m, s_d, 0.7, 0.7)
    with pytest.raises(ValueError, match="shapes"):
        fuse(s_m, s_d.T, 0.5, 0.5)
