"""Memory module core: eqs. (3)-(5), frame-rate independence, lazy == eager, growth,
queries, snapshots and bad input."""

from __future__ import annotations

import os

import numpy as np
import pytest

from services.memory.core import (
    AttentivenessMemory,
    MemoryParams,
    SnapshotError,
    StaleUpdateError,
    attention_rate,
    decay,
    encode,
)
from services.memory.reference import EagerMemory

C = [[0, 0], [1, 0], [2, 0]]


def mem(**kw):
    return AttentivenessMemory(MemoryParams(**kw))


# ---------------------------------------------------------------------- equations


def test_eq3_attention_rate_normalises_over_visible_set():
    r = attention_rate(np.array([0.2, 0.3, 0.5]))
    assert r == pytest.approx([0.2, 0.3, 0.5])
    r = attention_rate(np.array([1.0, 1.0, 2.0, 4.0]))
    assert r == pytest.approx([0.125, 0.125, 0.25, 0.5]) and r.sum() == pytest.approx(1.0)
    assert (attention_rate(np.zeros(3)) == 0).all()


def test_eq4_encoding_hand_computed():
    # m = 0.2, r = 0.01, c = 50: m' = 0.2 + 0.01 * 50 * 0.8 = 0.6
    assert encode(np.array([0.2]), np.array([0.01]), 50.0, 1.0) == pytest.approx([0.6])
    # r c > 1 is clamped: the cell is fully attended, never above 1
    assert encode(np.array([0.3]), np.array([0.5]), 50.0, 1.0) == pytest.approx([1.0])
    # two half steps compose to one step: 1 - 0.8 * (1 - 0.5) = 0.6
    half = encode(encode(np.array([0.2]), np.array([0.01]), 50.0, 0.5), np.array([0.01]), 50, 0.5)
    assert half == pytest.approx([0.6])


def test_eq5_decay_hand_computed():
    assert decay(np.array([0.5]), 0.04, 1.0) == pytest.approx([0.48])
    assert decay(np.array([0.5]), 0.04, 10.0) == pytest.approx([0.5 * 0.96**10])
    assert decay(np.array([0.5]), 0.04, 0.5) == pytest.approx([0.5 * 0.96**0.5])
    assert decay(np.array([0.5]), 1.0, 1.0) == pytest.approx([0.0])


def test_update_applies_eq3_to_eq5_per_step():
    m = mem(encoding_scale=1.0, resolution_m=1.0)
    m.update(0.0, C, [0.2, 0.3, 0.5])  # r = s (sum 1), c = 1: m = r
    assert m.values_at_cells([0, 1, 2], [0, 0, 0]) == pytest.approx([0.2, 0.3, 0.5])
    m.update(0.1, [[0, 0]], [0.4])  # r = 1 -> m = 1; others decay by 0.96
    assert m.values_at_cells([0, 1, 2], [0, 0, 0]) == pytest.approx([1.0, 0.288, 0.48])
    m.update(0.2, [[1, 0], [2, 0]], [0.0, 0.0])  # zero saliency: r = 0, keep; (0,0) decays
    assert m.values_at_cells([0, 1, 2], [0, 0, 0]) == pytest.approx([0.96, 0.288, 0.48])


def test_values_stay_in_unit_interval():
    m = mem()
    rng = np.random.default_rng(3)
    for k in range(50):
        cells = rng.integers(0, 20, (30, 2))
        cells = np.unique(cells, axis=0)
        m.update(0.05 * k, cells, rng.random(len(cells)))
    w = m.window_cells(0, 0, 20, 20)
    assert w.min() >= 0.0 and w.max() <= 1.0


def test_encoding_interval_is_capped_after_a_pause():
    m = mem(encoding_scale=1.0, resolution_m=1.0, max_encode_dt_s=0.1)
    m.update(0.0, [[0, 0], [1, 0]], [0.5, 0.5])  # r = 0.5: m = 0.5
    m.update(5.0, [[0, 0], [1, 0]], [0.5, 0.5])  # encodes one step only: 0.75
    assert m.value_at(0.5, 0.5) == pytest.approx(0.75)


# ---------------------------------------------------------------------- lazy == eager


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lazy_equals_eager_over_random_sequences(seed):
    rng = np.random.default_rng(seed)
    p = MemoryParams()
    lazy, eager = AttentivenessMemory(p), EagerMemory(60, 40, p)
    t = 0.0
    for _ in range(300):
        t += float(rng.uniform(0.0, 0.4))
        n = int(rng.integers(0, 80))
        idx = rng.choice(60 * 40, n, replace=False)
        cells = np.stack([idx % 60, idx // 60], 1)
        sal = rng.random(n) * (rng.random() < 0.9)
        lazy.update(t, cells, sal)
        eager.update(t, cells, sal)
    got = lazy.window_cells(0, 0, 60, 40)
    assert np.abs(got - eager.m).max() < 1e-5  # float32 storage
    assert eager.m.max() > 0.5  # the sequence did encode something


def scene_at(t):
    """A scene whose visible set changes every 0.5 s (on 0.1 s boundaries)."""
    phase = int(np.floor(t / 0.5 + 1e-9)) % 3
    if phase == 0:
        return np.array([[0, 0], [1, 0], [5, 5]]), np.array([0.9, 0.1, 0.3])
    if phase == 1:
        return np.array([[1, 0], [2, 0]]), np.array([0.2, 0.2])
    return np.zeros((0, 2), int), np.zeros(0)


def run_rate(hz, duration_s=3.0):
    m = AttentivenessMemory(MemoryParams(encoding_scale=5.0))
    n = int(round(duration_s * hz))
    for k in range(n + 1):
        t = k / hz
        # the frame at t reports what was seen over (t - 1/hz, t]
        cells, sal = scene_at(max(t - 1e-6, 0.0))
        m.update(t, cells, sal)
    return m.window_cells(0, 0, 8, 8)


def test_10hz_and_30hz_give_the_same_map():
    # stated tolerance: 1e-5 (float32 storage); the exponential forms are exact
    a, b = run_rate(10), run_rate(30)
    assert a.max() > 0.3
    assert np.abs(a - b).max() < 1e-5


def test_30hz_with_eq4_applied_naively_would_differ():
    # the paper's per-step equations applied per frame at 30 Hz encode 3x faster:
    # this is what the exponential form avoids
    m = np.zeros(1)
    for _ in range(3):
        m = m + 0.01 * 5.0 * (1 - m)
    exact = encode(np.zeros(1), np.array([0.01]), 5.0, 1.0)
    assert abs(m[0] - exact[0]) > 0.05


# ---------------------------------------------------------------------- growth, queries


def test_map_grows_sparsely_in_every_direction():
    m = mem()
    m.update(0.0, [[0, 0]], [1.0])
    n0 = m.n_tiles
    m.update(0.1, [[-20000, 10000], [20000, -10000]], [1.0, 1.0])  # 800 m apart at 2 cm
    assert m.n_tiles == n0 + 2
    assert m.value_at(-400.0 + 0.01, 200.0 + 0.01) == pytest.approx(1.0)
    assert m.value_at(0.01, 0.01) == pytest.approx(0.96)
    assert m.value_at(500.0, 500.0) == 0.0  # never seen


def test_full_decay_clears_all_but_the_cells_seen_at_map_time():
    """D = 1: every cell not seen in the latest update is 0, and a cell seen at map time
    keeps its value (the window once gave NaN there: -inf * 0 s of decay)."""
    m = mem(decay_rate=1.0)
    m.update(0.0, C, [1.0, 0.5, 0.25])
    m.update(0.1, [[0, 0]], [1.0])
    w, _origin, _res = m.window(0.0, 0.0, 0.06, 0.02)
    assert np.all(np.isfinite(w)) and w[0].tolist() == pytest.approx([1.0, 0.0, 0.0])
    assert m.values_at_cells([0, 1, 2], [0, 0, 0]) == pytest.approx([1.0, 0.0, 0.0])


def test_the_window_and_the_point_queries_decay_as_eq_5():
    m = mem()
    m.update(0.0, C, [1.0, 0.5, 0.25])
    v0 = m.values_at_cells([0, 1, 2], [0, 0, 0])
    m.update(0.73, [[50, 50]], [1.0])  # elsewhere: 7.3 steps of decay for the first three
    expected = decay(v0, 0.04, 7.3)  # eq. (5) in paper steps, as the reference has it
    np.testing.assert_allclose(m.values_at_cells([0, 1, 2], [0, 0, 0]), expected, rtol=1e-12)
    w, _origin, _res = m.window(0.0, 0.0, 0.06, 0.02)
    np.testing.assert_allclose(w[0], expected, rtol=1e-6)  # float32


def test_window_and_point_queries_agree():
    m = mem(resolution_m=0.5)
    m.update(0.0, [[2, 3], [-1, -1]], [0.5, 0.5])  # r c = 25 -> 1
    w, origin, _res = m.window(-1.0, -1.0, 2.0, 2.0)
    assert origin == (-1.0, -1.0) and w.shape == (6, 6)
    assert w[5, 4] == pytest.approx(1.0) and w[1, 1] == pytest.approx(1.0)
    assert w.sum() == pytest.approx(2.0)
    assert m.value_at(1.2, 1.7) == pytest.approx(1.0)
    i0, j0, i1, j1 = m.bounds_cells()
    assert i0 <= -1 and j0 <= -1 and i1 > 2 and j1 > 3


def test_extent_limit_is_an_error_and_keeps_the_map():
    m = mem(max_extent_m=100.0)
    m.update(0.0, [[0, 0]], [1.0])
    with pytest.raises(ValueError, match="span"):
        m.update(0.1, [[0, 0], [10**7, 0]], [1.0, 1.0])
    assert m.value_at(0.01, 0.01) == pytest.approx(1.0)
    assert m.t_map == 0.0


# ---------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "cells,sal,match",
    [
        ([[0, 0], [1, 0]], [np.nan, 0.5], "NaN"),
        ([[0, 0], [1, 0]], [np.inf, 0.5], "NaN or inf"),
        ([[0, 0], [1, 0]], [-0.1, 0.5], r"\[0, 1\]"),
        ([[0, 0], [1, 0]], [1.5, 0.5], r"\[0, 1\]"),
        ([[0, 0], [1, 0]], [0.5], "shape"),
        ([0, 0, 1, 0], [0.5, 0.5], "shape"),
        ([[0.5, 0.0]], [0.5], "integers"),
    ],
)
def test_bad_updates_raise_and_keep_the_map(cells, sal, match):
    m = mem()
    m.update(0.0, [[3, 3]], [0.4])
    before = m.window_cells(0, 0, 8, 8).copy()
    with pytest.raises(ValueError, match=match):
        m.update(0.1, np.array(cells), np.array(sal))
    assert np.array_equal(m.window_cells(0, 0, 8, 8), before) and m.t_map == 0.0


def test_stale_update_rejected_and_rebase():
    m = mem()
    m.update(10.0, [[0, 0]], [1.0])
    with pytest.raises(StaleUpdateError):
        m.update(9.9, [[0, 0]], [1.0])
    m.update(10.5, [], [])
    v = m.value_at(0.01, 0.01)
    m.rebase_time(0.0)  # source clock restarted at 0
    assert m.t_map == 0.0 and m.value_at(0.01, 0.01) == pytest.approx(v)
    m.update(0.1, [], [])
    assert m.value_at(0.01, 0.01) == pytest.approx(v * 0.96)


def test_params_validation():
    with pytest.raises(ValueError, match="memory.decay_rate"):
        MemoryParams(decay_rate=1.5)
    with pytest.raises(ValueError, match="memory.resolution_m"):
        MemoryParams(resolution_m=1e-9)
    with pytest.raises(ValueError, match="memory.step_s"):
        MemoryParams(step_s=0.0)


# ---------------------------------------------------------------------- snapshots


def test_snapshot_round_trip(tmp_path):
    path = str(tmp_path / "att.snapshot")
    a = mem()
    a.update(1.0, [[0, 0], [-70, 40]], [0.3, 0.6])
    a.update(1.3, [[5, 5]], [0.6])
    a.save_snapshot(path)
    assert sorted(os.listdir(tmp_path)) == ["att.snapshot"]  # no temporary left
    b = mem()
    b.load_snapshot(path)
    assert b.t_map == a.t_map
    assert np.array_equal(b.window_cells(-80, -10, 10, 50), a.window_cells(-80, -10, 10, 50))
    a.update(1.4, [[5, 5]], [0.6])
    b.update(1.4, [[5, 5]], [0.6])
    assert np.array_equal(b.window_cells(-80, -10, 10, 50), a.window_cells(-80, -10, 10, 50))


def test_corrupt_or_incompatible_snapshot_is_rejected_and_map_kept(tmp_path):
    m = mem()
    m.update(0.0, [[1, 1]], [0.5])
    bad = tmp_path / "bad.snapshot"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(SnapshotError):
        m.load_snapshot(str(bad))
    other = mem(resolution_m=0.05)
    other.update(0.0, [[1, 1]], [0.5])
    other.save_snapshot(str(tmp_path / "other.snapshot"))
    with pytest.raises(SnapshotError, match="resolution"):
        m.load_snapshot(str(tmp_path / "other.snapshot"))
    truncated = tmp_path / "trunc.snapshot"
    m.save_snapshot(str(truncated))
    truncated.write_bytes(truncated.read_bytes()[:200])
    with pytest.raises(SnapshotError):
        m.load_snapshot(str(truncated))
    assert m.value_at(0.03, 0.03) == pytest.approx(1.0) and m.t_map == 0.0
