"""Mapping module core: eq. (2), height filter, min-per-cell, joining, poses, occupancy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.mapper import reference
from services.mapper.core import (
    MapperParams,
    OccupancyMap,
    OdometryBuffer,
    Reprojector,
    SeqJoiner,
    check_transform,
    slerp,
)
from services.mapper.scene import Box, intrinsics, look_at, render, room

P = MapperParams(resolution_m=0.1, floor_tolerance_m=0.05, max_height_m=1.5)
# camera at (0, 0, 0.5) looking along +x: camera x = world -y, camera y = world -z
T_FWD = look_at((0.0, 0.0, 0.5), 0.0)
K2 = (2.0, 2.0, 0.5, 0.5)


def cells_dict(proj):
    return {(int(i), int(j)): float(s) for (i, j), s in zip(proj.cells, proj.saliency, strict=True)}


def test_look_at_is_the_expected_rotation():
    R = T_FWD[:3, :3]
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])  # optical axis -> world x
    assert np.allclose(R @ [1, 0, 0], [0, -1, 0])  # image right -> world -y
    assert np.allclose(R @ [0, 1, 0], [0, 0, -1])  # image down -> world -z


def test_eq2_hand_computed_pixel():
    # pixel (u=1, v=0), z = 2: camera point ((1-0.5)*2/2, (0-0.5)*2/2, 2) = (0.5, -0.5, 2)
    # world = R p + t = (2, -0.5, 0.5 + 0.5) = (2, -0.5, 1.0) -> cell (20, -5) at 0.1 m
    depth = np.zeros((2, 2), np.float32)
    depth[0, 1] = 2.0
    sal = np.full((2, 2), 0.7, np.float32)
    proj = Reprojector(P).project(depth, K2, T_FWD, sal)
    assert cells_dict(proj) == pytest.approx({(20, -5): 0.7})
    assert proj.camera_xy == (0.0, 0.0)
    pts, _ = reference.reproject(depth, K2, T_FWD)
    assert np.allclose(pts, [[2.0, -0.5, 1.0]])


def test_eq2_with_translation_and_yaw():
    # yaw 90 deg: optical axis -> world +y; image right -> world +x
    T = look_at((1.0, 2.0, 0.5), math.pi / 2)
    depth = np.zeros((2, 2), np.float32)
    depth[0, 1] = 2.0  # camera point (0.5, -0.5, 2) -> world (1.5, 4.0, 1.0)
    proj = Reprojector(P).project(depth, K2, T, np.ones((2, 2), np.float32))
    assert set(cells_dict(proj)) == {(15, 40)}


def test_minimum_saliency_per_cell():
    # a flat wall 2 m ahead fills one 1 m cell with points of different saliency
    p = MapperParams(resolution_m=1.0, floor_tolerance_m=0.05, max_height_m=1.5)
    T = look_at((0.5, 0.5, 0.6), 0.0)
    K = (40.0, 40.0, 1.5, 1.5)
    depth = np.full((4, 4), 1.0, np.float32)  # all points in cell (1, 0)
    sal = np.array(
        [[0.9, 0.8, 0.7, 0.6], [0.5, 0.4, 0.35, 0.9], [0.9, 0.9, 0.9, 0.9], [0.9, 0.9, 0.9, 0.9]],
        np.float32,
    )
    proj = Reprojector(p).project(depth, K, T, sal)
    assert cells_dict(proj) == pytest.approx({(1, 0): 0.35})


def test_height_filter_floor_band_and_robot_height():
    p = MapperParams(resolution_m=0.1, min_height_m=0.0, floor_tolerance_m=0.05, max_height_m=1.0)
    T = look_at((0.0, 0.0, 0.0), 0.0)  # camera on the floor looking along +x
    heights = [-0.2, -0.04, 0.04, 0.06, 0.5, 0.99, 1.01, 2.0]
    depth = np.full((1, 1), 1.0, np.float32)
    rp = Reprojector(p)
    visible, floor = [], []
    for h in heights:
        Kh = (1.0, 1.0, 0.0, h)  # v = 0 -> camera y = -h -> world z = h
        proj = rp.project(depth, Kh, T, np.full((1, 1), 0.5, np.float32))
        visible.append(len(proj.cells) == 1)
        floor.append(proj.n_floor_points == 1)
    assert visible == [False, False, False, True, True, True, False, False]
    assert floor == [False, True, True, False, False, False, False, False]


def test_invalid_depth_pixels_are_ignored():
    depth = np.array([[np.nan, np.inf], [0.0, -1.0]], np.float32)
    proj = Reprojector(P).project(depth, K2, T_FWD, np.ones((2, 2), np.float32))
    assert len(proj.cells) == 0 and len(proj.touched) == 0


def test_saliency_resampled_onto_depth_size():
    K = intrinsics(64, 48)
    T = look_at((0.0, 0.0, 0.6), 0.0)
    depth = np.full((48, 64), 2.0, np.float32)  # a wall 2 m ahead
    small = np.full((12, 16), 0.25, np.float32)  # a quarter-size saliency map
    proj = Reprojector(P).project(depth, K, T, small)
    assert len(proj.cells) > 0
    assert np.allclose(proj.saliency, 0.25)


def test_matches_the_reference_on_a_rendered_scene():
    W, H = 160, 120
    K = intrinsics(W, H)
    T = look_at((1.0, 4.0, 0.9), 0.1, 0.2)
    boxes = room() + [Box((3, 3.5, 0), (3.5, 4.5, 0.8), 0.9), Box((5, 2, 0), (5.4, 2.4, 1.0), 0.6)]
    # keep faces off the cell boundaries, where float32 and float64 may round apart
    off = np.array([0.0071, 0.0043, 0.0])
    boxes = [Box(tuple(np.add(b.lo, off)), tuple(np.add(b.hi, off)), b.saliency) for b in boxes]
    depth, sal = render(boxes, T, K, W, H)
    p = MapperParams()
    got = cells_dict(Reprojector(p).project(depth, K, T, sal))
    want = reference.visible_cells(depth, K, T, sal, p)
    common = got.keys() & want.keys()
    # float32 vs float64 may move a point that lies on a cell boundary
    assert len(got.keys() ^ want.keys()) <= 0.01 * len(want)
    same = sum(abs(got[c] - want[c]) < 1e-6 for c in common)
    assert same >= 0.99 * len(common)


def test_occluded_cells_are_not_visible():
    W, H = 120, 90
    K = intrinsics(W, H)
    T = look_at((0.0, 0.0, 0.6), 0.0)
    front = Box((2.0, -1.0, 0.0), (2.2, 1.0, 1.4), 0.2)  # wall taller than the camera
    behind = Box((3.0, -0.2, 0.0), (3.4, 0.2, 0.5), 0.9)  # salient box behind it
    depth, sal = render([front, behind], T, K, W, H)
    proj = Reprojector(MapperParams()).project(depth, K, T, sal)
    xs = (proj.cells[:, 0] + 0.5) * 0.02
    assert len(proj.cells) > 0 and xs.max() < 2.3
    assert not np.any(proj.saliency > 0.5)


def test_bad_inputs_raise_clear_errors():
    rp = Reprojector(P)
    d = np.ones((2, 2), np.float32)
    s = np.ones((2, 2), np.float32)
    with pytest.raises(ValueError, match="saliency"):
        rp.project(d, K2, T_FWD, np.full((2, 2), np.nan, np.float32))
    with pytest.raises(ValueError, match="saliency"):
        rp.project(d, K2, T_FWD, -s)
    with pytest.raises(ValueError, match="depth"):
        rp.project(np.ones(4, np.float32), K2, T_FWD, s)
    with pytest.raises(ValueError, match="K"):
        rp.project(d, (0.0, 1.0, 0.5, 0.5), T_FWD, s)
    bad_T = T_FWD.copy()
    bad_T[0, 0] = 3.0
    with pytest.raises(ValueError, match="orthonormal"):
        rp.project(d, K2, bad_T, s)
    with pytest.raises(ValueError):
        check_transform(np.full((4, 4), np.nan))


def test_params_validation():
    with pytest.raises(ValueError, match="mapper.resolution_m"):
        MapperParams(resolution_m=0.0)
    with pytest.raises(ValueError, match="mapper.max_height_m"):
        MapperParams(max_height_m=0.01, floor_tolerance_m=0.03)


# ---------------------------------------------------------------------- odometry


def yaw_quat(yaw):
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def test_odometry_interpolation_and_extrinsic():
    base_T_cam = np.eye(4)
    base_T_cam[:3, 3] = (0.1, 0.0, 0.9)
    buf = OdometryBuffer(base_T_cam, max_gap_s=0.2)
    buf.add(1.0, (0.0, 0.0, 0.0), yaw_quat(0.0))
    buf.add(1.1, (1.0, 2.0, 0.0), yaw_quat(math.pi / 2))
    T = buf.camera_pose_at(1.05)
    # base at (0.5, 1.0), yaw 45 deg; camera offset 0.1 m forward, 0.9 m up
    c = math.cos(math.pi / 4)
    assert np.allclose(T[:3, 3], (0.5 + 0.1 * c, 1.0 + 0.1 * c, 0.9))
    assert np.allclose(T[:2, 0], (c, c))


def test_odometry_gap_and_extrapolation_limits():
    buf = OdometryBuffer(np.eye(4), max_gap_s=0.1)
    buf.add(0.0, (0.0, 0.0, 0.0), yaw_quat(0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    buf.add(0.5, (0.5, 0.0, 0.0), yaw_quat(0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert buf.base_pose_at(0.25) is None  # gap 0.5 s > 0.1 s
    assert buf.base_pose_at(-0.1) is None  # before the buffer
    T = buf.base_pose_at(0.55)  # extrapolated with the velocity
    assert np.allclose(T[:3, 3], (0.55, 0.0, 0.0))
    assert buf.base_pose_at(0.7) is None  # too far past the newest sample


def test_slerp_midpoint():
    q = slerp(yaw_quat(0.0), yaw_quat(1.0), 0.5)
    assert np.allclose(q, yaw_quat(0.5))


# ---------------------------------------------------------------------- joining


def test_joiner_matches_by_seq_either_order():
    j = SeqJoiner(capacity=4, timeout_s=0.5)
    assert j.add_frame(1, "f1", 0.0) is None
    assert j.add_saliency(2, "s2", 0.0) is None
    assert j.add_saliency(1, "s1", 0.1) == ("f1", "s1")
    assert j.add_frame(2, "f2", 0.1) == ("f2", "s2")
    assert j.pending() == (0, 0)


def test_joiner_times_out_and_is_bounded():
    j = SeqJoiner(capacity=2, timeout_s=0.5)
    for seq in range(4):
        j.add_frame(seq, seq, float(seq) * 0.1)
    assert j.pending() == (2, 0) and j.evicted == 2
    frames, sals = j.expire(0.75)  # seq 2 waited 0.55 s, seq 3 0.45 s
    assert frames == [2] and sals == []
    assert j.add_saliency(2, "late", 0.8) is None  # never paired with a dropped frame


# ---------------------------------------------------------------------- occupancy


def occupancy_after(frames, p=None):
    p = p or MapperParams()
    rp, occ = Reprojector(p), OccupancyMap(p)
    for depth, K, T, sal in frames:
        proj = rp.project(depth, K, T, sal)
        occ.integrate(proj.touched, proj.occupied)
    return occ


def test_occupancy_marks_obstacles_floor_and_leaves_hidden_unknown():
    W, H = 160, 120
    K = intrinsics(W, H)
    T = look_at((0.0, 0.0, 0.9), 0.0, 0.35)
    box = Box((2.0, -0.3, 0.0), (2.4, 0.3, 0.5), 0.5)
    depth, sal = render([box], T, K, W, H)
    occ = occupancy_after([(depth, K, T, sal)] * 3)
    _, g = occ.window(-1, -2, 5, 2)
    at = lambda x, y: g[int((y + 2) / 0.02), int((x + 1) / 0.02)]  # noqa: E731
    assert at(2.01, 0.0) == 100  # front face of the box
    assert at(1.5, 0.0) == 0  # floor in front of it
    assert at(2.9, 0.0) == -1  # floor hidden behind the box
    assert at(-0.5, 0.0) == -1  # behind the camera


def test_rays_clear_free_space_and_stop_at_obstacles():
    # camera looks at a wall, pitched so that the floor is out of view: only rays clear
    W, H = 80, 20
    K = intrinsics(W, H, hfov_deg=40)
    T = look_at((0.0, 0.0, 0.6), 0.0, -0.05)
    wall = Box((3.0, -3.0, 0.0), (3.2, 3.0, 1.2), 0.5)
    depth, sal = render([wall], T, K, W, H)
    p = MapperParams(max_rays=1000)
    occ = occupancy_after([(depth, K, T, sal)] * 2, p)
    _, g = occ.window(0, -0.1, 3.1, 0.1)
    row = g[g.shape[0] // 2]
    assert (row[5:140] == 0).all()  # cleared by rays
    assert (row[150:] == 100).any()  # the wall face
    assert (row[:150] != 100).all()


def test_occupancy_log_odds_clamped():
    p = MapperParams()
    occ = OccupancyMap(p)
    cells = np.array([[0, 0], [1, 0]])
    for _ in range(50):
        occ.integrate(cells, np.array([True, False]))
    lo = occ.log_odds_window(0, 0, 2, 1)
    assert lo[0, 0] == pytest.approx(p.log_odds_max)
    assert lo[0, 1] == pytest.approx(p.log_odds_min)
