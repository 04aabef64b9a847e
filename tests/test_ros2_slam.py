"""A SLAM system's map and pose as AME inputs (services/ros2/slam.py), on hand-made grids and
transforms; and the haptic force for the same geometry on 2 cm and 5 cm grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.haptics.core import HapticsEngine
from services.ros2.core import InputError
from services.ros2.slam import TfTree, grid_from_ros, transform_from_ros

FLAT = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w


def yaw_q(yaw):
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def test_axis_aligned_grid_keeps_its_cells_when_not_resampled():
    data = np.array([[-1, 0, 100], [0, 100, -1]], np.int8)  # 2 rows (y), 3 cols (x)
    g = grid_from_ros(0.05, 3, 2, (-1.23, 4.5, 0.0), FLAT, data.reshape(-1))
    assert g.origin_xy == (-1.23, 4.5) and g.resolution_m == 0.05 and not g.resampled
    assert np.array_equal(g.data, data) and g.data.dtype == np.int8


def test_five_cm_grid_resampled_onto_two_cm_cells():
    # a 5 cm grid from (0, 0), 4 x 2 cells; the cell at column 2, row 1 is occupied
    data = np.zeros((2, 4), np.int8)
    data[1, 2] = 100
    data[0, 0] = -1
    g = grid_from_ros(0.05, 4, 2, (0.0, 0.0, 0.0), FLAT, data.reshape(-1), 0.02)
    assert g.resampled and g.resolution_m == 0.02 and g.origin_xy == (0.0, 0.0)
    assert g.data.shape == (5, 10)  # ceil(0.1/0.02), ceil(0.2/0.02)
    # each 2 cm cell holds the value of the 5 cm cell under its centre (a centre on a
    # border, like 0.05 or 0.15, belongs to the upper cell)
    for r in range(5):
        for c in range(10):
            x, y = (c + 0.5) * 0.02, (r + 0.5) * 0.02
            i, j = math.floor(x / 0.05 + 1e-6), math.floor(y / 0.05 + 1e-6)
            want = data[j, i] if j < 2 else -1
            assert g.data[r, c] == want, (r, c)


def test_origin_off_the_ame_lattice_is_resampled_onto_it():
    data = np.full((2, 2), 100, np.int8)
    g = grid_from_ros(0.02, 2, 2, (0.013, -0.005, 0.0), FLAT, data.reshape(-1), 0.02)
    assert g.resampled
    assert all(abs(v / 0.02 - round(v / 0.02)) < 1e-9 for v in g.origin_xy)
    occ = np.argwhere(g.data == 100)
    xs = g.origin_xy[0] + (occ[:, 1] + 0.5) * 0.02
    ys = g.origin_xy[1] + (occ[:, 0] + 0.5) * 0.02
    assert ((xs >= 0.013) & (xs < 0.053) & (ys >= -0.005) & (ys < 0.035)).all()
    assert len(occ) == 4


def test_rotated_origin_is_resampled_not_misread():
    # origin at (1, 0) turned 90 deg: the grid's +x runs along world +y, its +y along world -x
    data = np.zeros((2, 3), np.int8)  # 2 rows, 3 columns of 1 m
    data[0, 2] = 100  # grid cell x in [2, 3), y in [0, 1)
    g = grid_from_ros(1.0, 3, 2, (1.0, 0.0, 0.0), yaw_q(math.pi / 2), data.reshape(-1), 1.0)
    assert g.resampled and g.origin_xy == (-1.0, 0.0) and g.data.shape == (3, 2)
    occ = np.argwhere(g.data == 100)
    assert occ.tolist() == [[2, 1]]  # world x in [0, 1), y in [2, 3)
    assert (g.data == 0).sum() == 5


def test_rotated_origin_with_no_target_keeps_the_source_resolution():
    g = grid_from_ros(0.05, 2, 2, (0.0, 0.0, 0.0), yaw_q(0.3), [0, 0, 0, 100])
    assert g.resampled and g.resolution_m == 0.05


@pytest.mark.parametrize(
    "args,needle",
    [
        ((0.05, 2, 2, (0, 0, 0), (math.sin(0.1), 0, 0, math.cos(0.1)), [0] * 4), "tilted"),
        ((0.05, 2, 2, (0, 0, 0), (0, 0, 0, 0), [0] * 4), "norm"),
        ((0.05, 2, 2, (0, 0, 0), FLAT, [0] * 3), "3 values for 2 x 2"),
        ((0.05, 2, 2, (0, 0, 0), FLAT, [0, 101, -2, 0]), "2 value"),
        ((0.0, 2, 2, (0, 0, 0), FLAT, [0] * 4), "resolution"),
        ((math.nan, 2, 2, (0, 0, 0), FLAT, [0] * 4), "resolution"),
        ((0.05, 0, 0, (0, 0, 0), FLAT, []), "empty"),
        ((0.05, 2, 2, (math.inf, 0, 0), FLAT, [0] * 4), "origin"),
    ],
)
def test_unusable_grids_are_refused_with_the_reason(args, needle):
    with pytest.raises(InputError, match=needle):
        grid_from_ros(*args)


def test_too_many_cells_are_refused_before_and_after_resampling():
    with pytest.raises(InputError, match="max_map_cells"):
        grid_from_ros(0.05, 100, 100, (0, 0, 0), FLAT, np.zeros(10_000, np.int8), 0.0, 9_999)
    with pytest.raises(InputError, match="resampled"):
        grid_from_ros(0.05, 100, 100, (0, 0, 0), FLAT, np.zeros(10_000, np.int8), 0.02, 20_000)


def test_window_limits_the_resampled_cells_to_the_part_around_the_robot():
    n = 2000  # 100 m at 5 cm
    data = np.zeros((n, n), np.int8)
    data[1000, 1010] = 100  # x [0.5, 0.55), y [0, 0.05)
    with pytest.raises(InputError, match="max_map_cells"):
        grid_from_ros(0.05, n, n, (-50.0, -50.0, 0.0), FLAT, data.reshape(-1), 0.02)
    g = grid_from_ros(
        0.05,
        n,
        n,
        (-50.0, -50.0, 0.0),
        FLAT,
        data.reshape(-1),
        0.02,
        window=(-10.0, -10.0, 10.0, 10.0),
    )
    assert g.origin_xy == pytest.approx((-10.0, -10.0)) and g.data.shape == (1000, 1000)
    occ = np.argwhere(g.data == 100)
    assert occ.tolist() == [[500, 525], [500, 526], [501, 525], [501, 526]]
    off = grid_from_ros(
        0.05,
        n,
        n,
        (-50.0, -50.0, 0.0),
        FLAT,
        data.reshape(-1),
        0.02,
        window=(200.0, 200.0, 210.0, 210.0),
    )
    assert off.data.shape == (1, 1) and off.data[0, 0] == -1


# ------------------------------------------------------------------ haptics at 2 cm and 5 cm


def raster(res, inside, x0=-1.0, y0=-2.0, x1=3.0, y1=2.0):
    """A grid of ``res`` whose cells are occupied where their centre is inside the shape."""
    w, h = int(round((x1 - x0) / res)), int(round((y1 - y0) / res))
    X, Y = np.meshgrid(x0 + (np.arange(w) + 0.5) * res, y0 + (np.arange(h) + 0.5) * res)
    return np.where(inside(X, Y), 100, 0).astype(np.int8), (x0, y0)


def wall(X, Y):
    return (X >= 1.0) & (X < 1.1) & (Y >= -1.0) & (Y < 1.0)


def pillar(X, Y):
    return (X - 1.03) ** 2 + (Y - 0.37) ** 2 <= 0.15**2


def gpf_force(data, origin, res, xy, vel):
    e = HapticsEngine(mode="gpf")
    e.update_odometry(xy, 0.0, vel, 0.0)
    e.update_occupancy(data, origin, res, 0.0)
    out = e.compute(0.0)
    assert out.status == "ok"
    return np.array(out.force)


STATES = [
    ((0.3, 0.0), (0.5, 0.0)),
    ((0.0, 0.2), (0.3, 0.1)),
    ((0.55, 0.5), (0.0, 0.0)),
    ((-0.2, -0.5), (0.8, 0.4)),
]


@pytest.mark.parametrize("shape", [wall, pillar])
@pytest.mark.parametrize("xy,vel", STATES)
def test_force_for_the_same_geometry_at_2_and_5_cm_within_5_percent(shape, xy, vel):
    d2, o2 = raster(0.02, shape)
    d5, o5 = raster(0.05, shape)
    f2 = gpf_force(d2, o2, 0.02, xy, vel)
    assert np.linalg.norm(f2) > 1.0  # near enough to feel it
    resampled = grid_from_ros(
        0.05, d5.shape[1], d5.shape[0], (*o5, 0.0), FLAT, d5.reshape(-1), 0.02
    )
    native = grid_from_ros(0.05, d5.shape[1], d5.shape[0], (*o5, 0.0), FLAT, d5.reshape(-1))
    for g in (resampled, native):
        f = gpf_force(g.data, g.origin_xy, g.resolution_m, xy, vel)
        assert np.linalg.norm(f - f2) <= 0.05 * np.linalg.norm(f2), (g.resolution_m, f, f2)
    if shape is wall:  # on the 5 cm lattice: resampled, exactly AME's own 2 cm cells
        assert np.array_equal(resampled.data, d2) and resampled.origin_xy == o2


# ------------------------------------------------------------------ tf


def tf(x=0.0, y=0.0, z=0.0, yaw=0.0, stamp=0.0, static=False):
    return transform_from_ros((x, y, z), yaw_q(yaw), stamp, static)


def test_chain_map_odom_base_link_composes():
    tree = TfTree(max_age_s=0.5)
    tree.set("map", "odom", tf(1.0, 2.0, yaw=math.pi / 2, stamp=10.0))
    tree.set("odom", "base_link", tf(0.5, 0.0, yaw=math.pi / 4, stamp=10.05))
    tree.set("base_link", "camera_link", tf(0.1, 0.0, 0.9, static=True))
    pose, why = tree.lookup("map", "base_link")
    assert why is None
    # odom's x axis is map's y: base_link at (1, 2) + (0, 0.5), heading 90 + 45 deg
    assert pose.position == pytest.approx((1.0, 2.5, 0.0))
    w, x, y, z = pose.orientation
    assert 2 * math.atan2(z, w) == pytest.approx(3 * math.pi / 4)
    assert pose.stamp_s == pytest.approx(10.05) and pose.chain == ("map", "odom", "base_link")
    cam, _ = tree.lookup("map", "camera_link")
    assert cam.position == pytest.approx(
        (1.0 - 0.1 * math.sin(math.pi / 4), 2.5 + 0.1 * math.cos(math.pi / 4), 0.9)
    )


def test_leading_slash_frames_are_the_same_frame():
    tree = TfTree(0.5)
    tree.set("/map", "odom", tf(1.0))
    tree.set("odom", "/base_link", tf(2.0))
    pose, why = tree.lookup("map", "base_link")
    assert why is None and pose.position == pytest.approx((3.0, 0.0, 0.0))


def test_missing_link_gives_a_reason_and_no_pose():
    tree = TfTree(0.5)
    tree.set("odom", "base_link", tf(0.5, stamp=1.0))
    pose, why = tree.lookup("map", "base_link")
    assert pose is None and "no transform map -> base_link" in why and "'odom' has no parent" in why
    pose, why = TfTree(0.5).lookup("map", "base_link")
    assert pose is None and "never seen" in why


def test_stale_slam_link_gives_no_pose():
    tree = TfTree(max_age_s=0.5)
    tree.set("map", "odom", tf(1.0, stamp=10.0))
    tree.set("odom", "base_link", tf(0.5, stamp=10.4))
    assert tree.lookup("map", "base_link")[1] is None
    tree.set("odom", "base_link", tf(0.6, stamp=11.0))  # SLAM silent for 1 s
    pose, why = tree.lookup("map", "base_link")
    assert pose is None and "map -> odom" in why and "tf_max_age_s" in why


def test_static_links_never_go_stale_and_older_dynamic_updates_are_ignored():
    tree = TfTree(max_age_s=0.5)
    tree.set("map", "odom", tf(1.0, static=True))
    tree.set("odom", "base_link", tf(0.5, stamp=100.0))
    tree.set("odom", "base_link", tf(9.0, stamp=99.0))  # arrived late: older
    pose, why = tree.lookup("map", "base_link")
    assert why is None and pose.position == pytest.approx((1.5, 0.0, 0.0))


@pytest.mark.parametrize(
    "args,needle",
    [
        (((math.nan, 0, 0), FLAT, 0.0, False), "translation"),
        (((0, 0, 0), (0, 0, 0, 0.5), 0.0, False), "norm"),
        (((0, 0, 0), FLAT, math.inf, False), "stamp"),
    ],
)
def test_bad_transforms_are_refused(args, needle):
    with pytest.raises(InputError, match=needle):
        transform_from_ros(*args)
    tree = TfTree(0.5)
    with pytest.raises(InputError, match="own parent"):
        tree.set("a", "a", tf())
