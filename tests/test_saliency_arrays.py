"""Pop-out on 8x8 search arrays: one odd item in the interior must beat every distractor.

The displays of issue 14: colour singletons of each opponent pair in both directions
(red/green, green/red, blue/yellow, yellow/blue) on black and at equal luminance on
grey, an orientation and an intensity singleton; 640x480, 320x240 and 160x120; the
target at interior positions, item positions jittered by a seed, discs, squares and
bars. Items on the array's border have fewer neighbours inside their surround, so
they are the distractors most likely to win (docs/saliency.md, "Search arrays").
``bench/bench_saliency.py`` section 5 runs the full study (420 displays) with margins.
"""

import cv2
import numpy as np
import pytest

from services.saliency import reference
from services.saliency.core import IttiModel

N = 8  # items per side
GREY = 64  # background of the equal-luminance displays
# Equal (r+g+b)/3 = 64, the grey background's: only the colour channel can find these.
EQUAL_LUMINANCE = {
    "red": (192, 0, 0),
    "green": (0, 192, 0),
    "blue": (0, 0, 192),
    "yellow": (96, 96, 0),
}
SATURATED = {"red": (255, 0, 0), "green": (0, 255, 0), "blue": (0, 0, 255), "yellow": (255, 255, 0)}
PAIRS = [("red", "green"), ("green", "red"), ("blue", "yellow"), ("yellow", "blue")]
SIZES = [(640, 480), (320, 240), (160, 120)]
MODEL = IttiModel()


def displays() -> dict[str, dict]:
    """The ten display types: name -> search_array keyword arguments."""
    out = {}
    for odd, other in PAIRS:
        out[f"{odd}/{other} on black"] = dict(
            colour=SATURATED[other], odd_colour=SATURATED[odd], background=(0, 0, 0)
        )
    for odd, other in PAIRS:
        out[f"{odd}/{other} equal luminance"] = dict(
            colour=EQUAL_LUMINANCE[other], odd_colour=EQUAL_LUMINANCE[odd], background=(GREY,) * 3
        )
    out["orientation"] = dict(
        colour=(255,) * 3,
        odd_colour=(255,) * 3,
        background=(0, 0, 0),
        angle_deg=0.0,
        odd_angle_deg=90.0,
        shape="bar",
    )
    out["intensity"] = dict(colour=(110,) * 3, odd_colour=(255,) * 3, background=(0, 0, 0))
    return out


def _draw(img, cx, cy, cell, shape, colour, angle_deg):
    if shape == "disc":
        r = max(1, int(round(cell * 0.28)))
        cv2.circle(img, (int(round(cx)), int(round(cy))), r, colour, -1, cv2.LINE_AA)
    elif shape == "square":
        h = cell * 0.25
        cv2.rectangle(
            img,
            (int(round(cx - h)), int(round(cy - h))),
            (int(round(cx + h)), int(round(cy + h))),
            colour,
            -1,
        )
    else:
        box = cv2.boxPoints(((cx, cy), (max(1.0, cell * 0.14), cell * 0.6), angle_deg))
        cv2.fillConvexPoly(img, box.astype(np.int32), colour, cv2.LINE_AA)


def search_array(
    w,
    h,
    odd_at,
    shape="disc",
    *,
    colour,
    odd_colour,
    background,
    angle_deg=0.0,
    odd_angle_deg=0.0,
    seed=0,
):
    """An NxN array filling the frame, one odd item at ``odd_at`` = (column, row).

    Items sit at their cell centres, jittered by up to 8 % of a cell (``seed``).
    Returns the image and the odd item's cell as (x0, y0, x1, y1)."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), background, np.uint8)
    cw, ch = w / N, h / N
    cell = min(cw, ch)
    jitter = 0.08 * cell
    for j in range(N):
        for i in range(N):
            odd = (i, j) == tuple(odd_at)
            cx = (i + 0.5) * cw + rng.uniform(-jitter, jitter)
            cy = (j + 0.5) * ch + rng.uniform(-jitter, jitter)
            _draw(
                img,
                cx,
                cy,
                cell,
                shape,
                odd_colour if odd else colour,
                odd_angle_deg if odd else angle_deg,
            )
    i, j = odd_at
    return img, (i * cw, j * ch, (i + 1) * cw, (j + 1) * ch)


def margin(s: np.ndarray, box) -> float:
    """Peak saliency inside the odd item's cell over the peak everywhere else (> 1: found)."""
    x0, y0, x1, y1 = box
    inside = np.zeros(s.shape, bool)
    inside[int(y0) : int(np.ceil(y1)), int(x0) : int(np.ceil(x1))] = True
    return float(s[inside].max() / max(float(s[~inside].max()), 1e-9))


# Three (position, seed, shape) draws per display and size: interior positions only
# (columns and rows 1..6), one of them next to the border.
DRAWS = [((3, 3), 0, "disc"), ((1, 5), 1, "square"), ((6, 2), 2, "bar")]


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", list(displays()))
def test_interior_singleton_beats_every_distractor(size, name):
    spec = dict(displays()[name])
    fixed_shape = spec.pop("shape", None)
    for at, seed, shape in DRAWS:
        img, box = search_array(*size, at, fixed_shape or shape, seed=seed, **spec)
        m = margin(MODEL(img), box)
        assert m > 1.05, (
            f"{name} at {size}, item {at}, seed {seed}, {fixed_shape or shape}: "
            f"target/best distractor = {m:.2f}"
        )


def test_equal_luminance_yellow_among_blue_is_as_strong_as_blue_among_yellow():
    """Walther & Koch's BY gives yellow the range of blue: the two directions agree."""
    spec = displays()
    ms = {}
    for name in ("yellow/blue equal luminance", "blue/yellow equal luminance"):
        img, box = search_array(640, 480, (3, 4), "disc", seed=4, **spec[name])
        ms[name] = margin(MODEL(img), box)
    assert ms["yellow/blue equal luminance"] > 1.5
    assert ms["yellow/blue equal luminance"] == pytest.approx(
        ms["blue/yellow equal luminance"], rel=0.15
    )


def test_blank_and_noise_stay_low_against_a_search_array():
    """Raw S of blank, uniform and sigma = 2 noise frames relative to a singleton display."""
    rng = np.random.default_rng(11)
    spec = displays()["red/green equal luminance"]
    for w, h in SIZES:
        img, _ = search_array(w, h, (3, 3), seed=0, **spec)
        peak = float(MODEL.raw_map(img).max())
        for value in [(0, 0, 0), (128, 128, 128), (255, 255, 255), (200, 30, 30)]:
            uniform = np.full((h, w, 3), value, np.uint8)
            assert float(MODEL.raw_map(uniform).max()) < 0.1 * peak
        noise = np.clip(128 + rng.normal(0, 2.0, (h, w, 3)), 0, 255).astype(np.uint8)
        assert float(MODEL.raw_map(noise).max()) < 0.05 * peak
        assert float(MODEL(noise).max()) < 0.05


def test_reference_agrees_on_a_search_array():
    spec = displays()["green/red on black"]
    img, _ = search_array(320, 240, (2, 5), "square", seed=3, **spec)
    fast, ref = MODEL.raw_map(img), reference.raw_map(img)
    assert fast.shape == ref.shape
    assert np.corrcoef(fast.ravel(), ref.ravel())[0, 1] > 0.999
