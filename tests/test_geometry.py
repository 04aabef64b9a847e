"""common.geometry: headings and rotations on hand-checked quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geometry import quat_rotate, quat_to_matrix, slerp, yaw_from_quaternion, yaw_quaternion


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0, math.pi / 2, 3.0])
def test_yaw_round_trip(yaw):
    assert yaw_from_quaternion(yaw_quaternion(yaw)) == pytest.approx(yaw)


def test_quarter_turn_about_z():
    q = yaw_quaternion(math.pi / 2)
    np.testing.assert_allclose(quat_rotate(q, (1.0, 0.0, 0.0)), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q) @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_matrix_normalises_and_refuses_a_zero_quaternion():
    r = quat_to_matrix((2.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(r, np.eye(3))
    with pytest.raises(ValueError, match="no direction"):
        quat_to_matrix((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        quat_to_matrix((math.nan, 0.0, 0.0, 1.0))


def test_rotate_does_not_normalise():
    # a non-unit quaternion scales: quat_rotate is for quaternions already known to be unit
    assert np.linalg.norm(quat_rotate((0.0, 0.0, 0.0, 2.0), (1.0, 0.0, 0.0))) != 1.0


def test_slerp_halfway_and_shortest_arc():
    q = slerp(yaw_quaternion(0.0), yaw_quaternion(1.0), 0.5)
    assert yaw_from_quaternion(q) == pytest.approx(0.5)
    flipped = -np.asarray(yaw_quaternion(1.0))  # the same rotation, other sign
    assert yaw_from_quaternion(slerp(yaw_quaternion(0.0), flipped, 0.5)) == pytest.approx(0.5)
