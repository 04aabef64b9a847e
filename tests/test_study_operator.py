"""The simulated operator: subjects from seeds, what it sees and forgets, how it drives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.device.mapping import DeviceMapping, MappingParams
from services.study.operator import (
    Area,
    ObstacleShape,
    Percept,
    SimulatedOperator,
    SubjectParams,
    Task,
)

AREA = Area("a", (5.0, 0.3), (0.35, 0.35))
DESK = ObstacleShape("desk", boxes=((5.0, 1.0, 0.6, 0.3, 0.0),))
CHAIR = ObstacleShape("chair", boxes=((5.3, -0.75, 0.22, 0.22, 0.0),))
BEHIND = ObstacleShape("crate", boxes=((-3.0, 0.0, 0.3, 0.3, 0.0),))
TASK = Task(
    ((0.0, 0.0), (10.0, 0.0)), (AREA,), Area("goal", (10.0, 0.0), (0.8, 0.7)), (DESK, CHAIR, BEHIND)
)


def make(subject=None, **over):
    p = subject or SubjectParams()
    if over:
        p = SubjectParams(**(p.to_dict() | over))
    return SimulatedOperator(
        TASK,
        p,
        seed=3,
        workspace_half_m=0.05,
        deadband_m=0.005,
        max_linear_mps=0.6,
        max_angular_radps=1.0,
    )


def percept(t, x=0.0, y=0.0, yaw=0.0, done=False, inside=False, force=(0.0, 0.0)):
    return Percept(t, x, y, yaw, force, (done,), (inside,))


def test_subjects_are_reproducible_and_differ():
    a, b, c = SubjectParams.from_seed(4), SubjectParams.from_seed(4), SubjectParams.from_seed(5)
    assert a == b and a != c
    for s in (SubjectParams.from_seed(k) for k in range(20)):
        assert 0.15 <= s.reaction_delay_s <= 0.35
        assert 8.0 <= s.memory_s <= 40.0
        assert -0.5 <= s.force_response <= 0.5


def test_sees_what_is_in_front_not_behind_and_forgets():
    op = make(memory_s=5.0, reaction_delay_s=0.01)
    op.hand_target(percept(0.0), 0.01)
    op.hand_target(percept(0.1), 0.01)
    seen = op.remembered(0.1)
    assert seen[0] and seen[1] and not seen[2]  # desk and chair ahead; crate behind
    # look away (face -x): the crate comes into view, the desk leaves it
    for k in range(2, 80):
        op.hand_target(percept(0.1 * k, yaw=math.pi), 0.01)
    assert op.remembered(7.9)[2]
    assert not op.remembered(7.9)[0]  # last seen at ~0.1 s, memory 5 s


def test_reaction_delay():
    op = make(reaction_delay_s=0.3)
    assert op._perceive(percept(0.0, x=0.0)).x == 0.0
    for k in range(1, 11):
        seen = op._perceive(percept(0.1 * k, x=float(k)))
    # at 1.0 s it acts on the newest observation that is at least 0.3 s old
    assert 0.6 - 1e-9 <= seen.t_s <= 0.7 + 1e-9 and seen.x == round(seen.t_s * 10)


def test_delay_lines_restart_when_the_clock_goes_back():
    # A new trial restarts the sim clock at 0. Percepts from the old trial left in the delay
    # lines must not hold them open (they grew by one entry a tick, and the operator acted on
    # the old trial's last view until the new clock caught up).
    op = make(reaction_delay_s=0.3)
    op._perceive(percept(100.0, x=9.0))
    op._felt_force(percept(100.0, force=(5.0, 0.0)))
    op._perceive(percept(100.001, x=9.0))
    for k in range(500):
        t = 0.01 * k
        seen = op._perceive(percept(t, x=1.0))
        felt = op._felt_force(percept(t, force=(0.0, 0.0)))
    assert seen.x == 1.0 and 4.99 - 0.3 - 0.02 <= seen.t_s <= 4.99 - 0.3 + 1e-9
    assert not felt.any()
    assert len(op.delay) <= 0.3 / 0.01 + 2 and len(op._felt) <= op.p.force_delay_s / 0.01 + 2


def test_intent_maps_back_through_the_device_mapping():
    op = make()
    mapping = DeviceMapping(MappingParams())
    for v, w in ((0.3, 0.0), (-0.2, 0.5), (0.6, -1.0), (0.05, 0.1)):
        hand = op._to_hand(v, w)
        v2, w2 = mapping.velocity_command((hand[0], hand[1], 0.0))
        assert v2 == pytest.approx(v, abs=1e-9) and w2 == pytest.approx(w, abs=1e-9)


def test_drives_forward_then_backs_out_after_the_area_is_done():
    op = make(reaction_delay_s=0.01, steer_noise_radps=0.0, tremor_m=0.0, force_response=0.0)
    hand = op.hand_target(percept(0.0), 0.01)
    assert hand[0] > 0.005  # forward, past the deadband
    # at the area, done: it reverses with its heading kept
    for k in range(1, 5):
        hand = op.hand_target(
            percept(1.0 + 0.05 * k, x=5.0, y=0.3, yaw=math.pi / 2, done=True, inside=True), 0.05
        )
    assert op.phase == "backout" and hand[0] < -0.005
    assert op.log.backouts == 1


def test_backout_is_shortened_only_for_remembered_obstacles_behind():
    op = make(reaction_delay_s=0.01, backout_m=1.0, memory_s=100.0)
    # facing the desk (+y) at the area: the chair is behind, 0.83 m away
    op.hand_target(percept(0.0, x=5.0, y=0.3, yaw=-math.pi / 2), 0.01)  # look at the chair
    op.hand_target(percept(0.2, x=5.0, y=0.3, yaw=math.pi / 2), 0.01)
    for t in (0.3, 0.35):  # perceived late: the second look sees the area done
        op.hand_target(percept(t, x=5.0, y=0.3, yaw=math.pi / 2, done=True, inside=True), 0.01)
    assert op.phase == "backout" and op.backout_len < 1.0
    forgetful = make(reaction_delay_s=0.01, backout_m=1.0, memory_s=0.05)
    forgetful.hand_target(percept(0.0, x=5.0, y=0.3, yaw=-math.pi / 2), 0.01)
    forgetful.hand_target(percept(0.5, x=5.0, y=0.3, yaw=math.pi / 2), 0.01)
    for t in (0.6, 0.65):
        forgetful.hand_target(
            percept(t, x=5.0, y=0.3, yaw=math.pi / 2, done=True, inside=True), 0.01
        )
    assert forgetful.phase == "backout" and forgetful.backout_len == 1.0


def test_force_response_yields_or_pushes():
    f = (4.0, 0.0)
    hands = {}
    for r in (-0.5, 0.0, 0.5):
        op = make(reaction_delay_s=0.01, force_response=r, tremor_m=0.0, steer_noise_radps=0.0)
        hands[r] = op.hand_target(percept(0.0, force=f), 0.01)[0]
    assert hands[-0.5] < hands[0.0] < hands[0.5]
    assert np.isclose(hands[0.5] - hands[0.0], 0.5 * 4.0 / SubjectParams().hand_stiffness_npm)
