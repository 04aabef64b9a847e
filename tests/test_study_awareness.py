"""Awareness metrics on hand-made cases, and the recorder on a hand-made map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.study.awareness import (
    AwarenessRecorder,
    awareness_metrics,
    calibration,
    footprint_cells,
    roc_auc,
)
from services.study.operator import ObstacleShape

rng = np.random.default_rng(3)
KNOWN = rng.random(400) < 0.4
DIST = rng.uniform(0.2, 1.5, 400)


def test_a_map_equal_to_the_awareness_is_perfect():
    m = KNOWN.astype(float)  # m = 1 where the operator knows, 0 where not
    met = awareness_metrics(m, KNOWN, DIST)
    assert met["awareness_auc"] == 1.0
    assert met["unsafe_softening"] == 0.0 and met["missed_softening"] == 0.0
    cal = met["awareness_calibration"]
    assert cal[0]["known"] == 0 and cal[0]["n"] == (~KNOWN).sum()
    assert cal[-1]["known"] == cal[-1]["n"] == KNOWN.sum()


def test_a_constant_map_is_chance():
    for c in (0.0, 0.3, 1.0):
        assert roc_auc(np.full(400, c), KNOWN) == 0.5


def test_an_inverted_map_is_wrong_both_ways():
    m = np.where(KNOWN, 0.1, 0.9)
    met = awareness_metrics(m, KNOWN, DIST)
    assert met["awareness_auc"] == 0.0
    assert met["unsafe_softening"] == pytest.approx((~KNOWN).mean())
    assert met["unsafe_softening_of_unknown"] == 1.0
    near_known = KNOWN & (DIST <= 1.0)
    assert met["missed_softening"] == pytest.approx(near_known.mean())
    assert met["missed_softening_of_known_near"] == 1.0


def test_auc_counts_ties_half_and_matches_pairs():
    s = np.array([0.1, 0.4, 0.4, 0.8, 0.2, 0.4])
    y = np.array([0, 1, 0, 1, 0, 1], bool)
    pairs = [(a, b) for a in s[y] for b in s[~y]]
    want = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a, b in pairs) / len(pairs)
    assert roc_auc(s, y) == pytest.approx(want)
    assert math.isnan(roc_auc(s, np.ones(6, bool)))


def test_calibration_bins_cover_zero_to_one():
    cal = calibration(np.array([0.0, 0.05, 0.1, 0.95, 1.0]), np.array([0, 1, 1, 0, 1], bool))
    assert [c["n"] for c in cal] == [2, 1, 0, 0, 0, 0, 0, 0, 0, 2]
    assert [c["known"] for c in cal] == [1, 1, 0, 0, 0, 0, 0, 0, 0, 1]


def test_shares_need_equal_lengths():
    with pytest.raises(ValueError, match="one length"):
        awareness_metrics([0.1, 0.2], [True], [0.5, 0.5])


def test_footprint_cells_hug_the_outline():
    cells = footprint_cells([(1.0, 1.0, 0.1, 0.05, 0.0)], [], 0.02)
    xy = (cells + 0.5) * 0.02
    assert xy[:, 0].min() >= 0.9 - 0.02 - 1e-9 and xy[:, 0].max() <= 1.1 + 0.02 + 1e-9
    assert xy[:, 1].min() >= 0.95 - 0.02 - 1e-9 and xy[:, 1].max() <= 1.05 + 0.02 + 1e-9
    disc = footprint_cells([], [(0.0, 0.0, 0.1)], 0.02)
    r = np.hypot(*((disc + 0.5) * 0.02).T)
    assert r.max() <= 0.1 + 0.02 + 1e-9


def test_recorder_samples_obstacles_in_range_on_the_map():
    res = 0.02
    near = ObstacleShape("near", boxes=((1.0, 0.0, 0.1, 0.1, 0.0),))
    far = ObstacleShape("far", boxes=((5.0, 0.0, 0.1, 0.1, 0.0),))
    unmapped = ObstacleShape("unmapped", discs=((0.0, 1.0, 0.1),))
    rec = AwarenessRecorder([near, far, unmapped], res, radius_m=1.5)
    # 4 m x 4 m maps with origin (-2, -2): occupancy 100 on "near"'s face only
    occ = np.full((200, 200), -1, np.int8)
    attn = np.zeros((200, 200), np.float32)
    rows = slice(int((-0.1 + 2) / res), int((0.1 + 2) / res))
    col = int((0.9 + 2) / res)
    occ[rows, col] = 100
    attn[rows, col] = 0.8
    grids = ((occ, (-2.0, -2.0), res), (attn, (-2.0, -2.0), res))
    known = np.array([True, False, False])
    since = np.array([0.5, np.nan, np.nan])
    assert rec.step(1.0, (0.0, 0.0), known, since, *grids) == 1
    assert (
        rec.step(
            1.1, (0.0, 0.0), np.array([False, False, True]), np.array([np.nan, np.nan, 1.1]), *grids
        )
        == 1
    )
    assert rec.m == [pytest.approx(0.8), pytest.approx(0.8)]
    assert rec.known == [True, False]
    assert rec.dist[0] == pytest.approx(0.9, abs=0.03)
    out = rec.finish()
    assert out["record"]["intervals"] == {"near": [[0.5, 1.1]], "unmapped": [[1.1, 1.1]]}
    assert out["metrics"]["awareness_samples"] == 2
    assert out["metrics"]["unsafe_softening"] == 0.5  # m 0.8 while not known


def test_operator_knows_what_it_saw_since_then_and_forgets_after_its_memory_span():
    from dataclasses import replace

    from services.study.operator import Area, Percept, SimulatedOperator, SubjectParams, Task

    box = ObstacleShape("box", boxes=((3.0, 0.0, 0.2, 0.2, 0.0),))
    task = Task(
        ((0.0, 0.0), (10.0, 0.0)),
        (Area("a", (8.0, 0.0), (0.3, 0.3)),),
        Area("goal", (10.0, 0.0), (0.5, 0.5)),
        (box,),
    )
    subject = replace(SubjectParams(), memory_s=2.0, reaction_delay_s=0.2, view_range_m=6.0)
    op = SimulatedOperator(task, subject, 1, 0.05, 0.005, 0.6, 1.2)

    def drive(t0, t1, yaw):
        for t in np.arange(t0, t1, 0.01):
            op.hand_target(Percept(float(t), 0.0, 0.0, yaw, (0.0, 0.0), (False,), (False,)), 0.01)

    known, since = op.awareness(0.0)
    assert not known[0] and math.isnan(since[0])
    drive(0.0, 1.0, 0.0)  # facing it: seen at the first glance
    known, since = op.awareness(1.0)
    assert known[0] and since[0] == 0.0  # stamped with what it saw (0.2 s late)
    drive(1.0, 2.5, math.pi)  # turned away: still remembered ...
    assert op.awareness(2.5)[0][0]
    drive(2.5, 4.0, math.pi)  # ... until memory_s after the last glance
    assert not op.awareness(4.0)[0][0]
    drive(4.0, 5.0, 0.0)  # seen again: a new episode
    known, since = op.awareness(5.0)
    assert known[0] and 3.99 <= since[0] <= 4.1
