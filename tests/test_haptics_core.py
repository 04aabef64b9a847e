"""Hand-computed cases of eqs. (6)-(11) and the engine's fail-safe rules (pure core)."""

import math

import numpy as np
import pytest

from services.haptics.core import (
    GpfParams,
    HapticsEngine,
    StaleLimits,
    combine,
    extract_obstacles,
    forces,
    lookup_attentiveness,
    repulsion,
    world_to_robot,
    yaw_from_quaternion,
)

# Simple numbers: footprint 0.2 m, d_safe 1 m, t_safe 2 s, alpha 0.2, G 1.5, 10 N scale.
P = GpfParams(
    t_safe_s=2.0,
    d_safe_m=1.0,
    alpha=0.2,
    gain=1.5,
    n=1.0,
    gamma=0.65,
    force_scale_n=10.0,
    footprint_radius_m=0.2,
    obstacle_radius_m=3.0,
)
# For the two-obstacle cases: alpha 1, G 1, static robot, so R = 1/d - 1/d_safe.
P2 = GpfParams(
    t_safe_s=2.0,
    d_safe_m=1.0,
    alpha=1.0,
    gain=1.0,
    n=1.0,
    gamma=0.65,
    force_scale_n=1.0,
    footprint_radius_m=0.2,
    obstacle_radius_m=3.0,
)


def one(x, y):
    return np.array([float(x)]), np.array([float(y)])


def test_one_obstacle_ahead_approaching():
    # cell at (1, 0): d = 0.8; v toward it 0.5 m/s.
    # 1/t_res = 0.625, r_t = 0.625 - 0.5 = 0.125; r_d = 1.25 - 1 = 0.25
    # r = 0.125 + 0.2 * 0.25 = 0.175; R = 1.5 * 0.175 = 0.2625; f = -0.2625 * 10 N along x
    xs, ys = one(1.0, 0.0)
    pair = forces(xs, ys, None, (0.0, 0.0), (0.5, 0.0), P)
    np.testing.assert_allclose(pair.gpf, [-2.625, 0.0], atol=1e-12)
    np.testing.assert_allclose(pair.amgpf, pair.gpf)
    assert pair.n_obstacles == 1


def test_one_obstacle_ahead_receding():
    # moving away: v_i = -0.5 < 0 -> no temporal risk; r = 0.2 * 0.25 = 0.05; R = 0.075
    xs, ys = one(1.0, 0.0)
    pair = forces(xs, ys, None, (0.0, 0.0), (-0.5, 0.0), P)
    np.testing.assert_allclose(pair.gpf, [-0.75, 0.0], atol=1e-12)


def test_temporal_risk_clipped_at_zero_when_slow():
    # v = 0.1: 1/t_res = 0.125 < 1/t_safe = 0.5 -> r_t = 0 (not negative): same as static
    xs, ys = one(1.0, 0.0)
    slow = forces(xs, ys, None, (0.0, 0.0), (0.1, 0.0), P).gpf
    static = forces(xs, ys, None, (0.0, 0.0), (0.0, 0.0), P).gpf
    np.testing.assert_allclose(slow, static)


def test_distance_risk_clipped_at_zero_beyond_d_safe():
    xs, ys = one(1.5, 0.0)  # d = 1.3 > d_safe
    np.testing.assert_allclose(forces(xs, ys, None, (0, 0), (0, 0), P).gpf, [0.0, 0.0])


def test_saturation_at_r_equal_one():
    # d = 0.05: r_d = 19, G alpha r_d = 5.7 >= 1 -> R = 1 -> full scale
    xs, ys = one(0.25, 0.0)
    rep = repulsion(xs, ys, (0.0, 0.0), (0.0, 0.0), P)
    assert rep.risk[0] == 1.0
    np.testing.assert_allclose(forces(xs, ys, None, (0, 0), (0, 0), P).gpf, [-10.0, 0.0])


def test_cell_inside_footprint_uses_min_distance():
    xs, ys = one(0.1, 0.0)  # inside the 0.2 m disc
    np.testing.assert_allclose(forces(xs, ys, None, (0, 0), (0, 0), P).gpf, [-10.0, 0.0])


def two_obstacles():
    # A at (0, 0.7): d = 0.5, R_A = 1/0.5 - 1 = 1; B at (0, -0.9): d = 0.7, R_B = 3/7
    return np.array([0.0, 0.0]), np.array([0.7, -0.9])


def test_two_obstacles_n1():
    # f_y = (R_A^2 * (-1) + R_B^2 * (+1)) / (R_A + R_B) = (-1 + 9/49) / (10/7) = -4/7
    xs, ys = two_obstacles()
    pair = forces(xs, ys, None, (0, 0), (0, 0), P2)
    np.testing.assert_allclose(pair.gpf, [0.0, -4.0 / 7.0], atol=1e-12)


def test_two_obstacles_n0_uniform_weight():
    # f_y = (R_A * (-1) + R_B * (+1)) / 2 = (-1 + 3/7) / 2 = -2/7
    xs, ys = two_obstacles()
    p0 = GpfParams(**{**P2.__dict__, "n": 0.0})
    np.testing.assert_allclose(
        forces(xs, ys, None, (0, 0), (0, 0), p0).gpf, [0.0, -2.0 / 7.0], atol=1e-12
    )


def test_attentiveness_m0_and_m1():
    # single obstacle with R = 1: m = 0 -> unchanged; m = 1 -> R_attn = 1 - 0.65 = 0.35
    xs, ys = one(0.0, 0.7)
    m0 = forces(xs, ys, np.array([0.0]), (0, 0), (0, 0), P2)
    m1 = forces(xs, ys, np.array([1.0]), (0, 0), (0, 0), P2)
    np.testing.assert_allclose(m0.amgpf, [0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(m0.amgpf, m0.gpf)
    np.testing.assert_allclose(m1.amgpf, [0.0, -0.35], atol=1e-12)
    np.testing.assert_allclose(m1.gpf, [0.0, -1.0], atol=1e-12)


def test_two_obstacles_attending_the_riskier_one():
    # m_A = 1: R_A' = 0.35, R_B = 3/7; f_y = (-0.35^2 + (3/7)^2) / (0.35 + 3/7)
    xs, ys = two_obstacles()
    pair = forces(xs, ys, np.array([1.0, 0.0]), (0, 0), (0, 0), P2)
    ra, rb = 0.35, 3.0 / 7.0
    np.testing.assert_allclose(pair.amgpf, [0.0, (-ra * ra + rb * rb) / (ra + rb)], atol=1e-12)


def random_scene(rng, n=200):
    xs = rng.uniform(-1.5, 1.5, n)
    ys = rng.uniform(-1.5, 1.5, n)
    return xs, ys, tuple(rng.uniform(-0.3, 0.3, 2))


@pytest.mark.parametrize("seed", range(5))
def test_amgpf_never_exceeds_gpf_for_uniform_m_and_equal_at_zero(seed):
    rng = np.random.default_rng(seed)
    xs, ys, vel = random_scene(rng)
    for m in (0.0, 0.3, 0.7, 1.0):
        pair = forces(xs, ys, np.full(xs.size, m), (0, 0), vel, P)
        np.testing.assert_allclose(
            np.hypot(*pair.amgpf), (1 - 0.65 * m) * np.hypot(*pair.gpf), rtol=1e-9, atol=1e-12
        )
    pair = forces(xs, ys, np.zeros(xs.size), (0, 0), vel, P)
    np.testing.assert_allclose(pair.amgpf, pair.gpf, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_per_obstacle_attention_never_raises_risk_and_single_obstacle_bound(seed):
    rng = np.random.default_rng(seed)
    xs, ys, vel = random_scene(rng, 1)
    m = rng.uniform(0, 1, 1)
    pair = forces(xs, ys, m, (0, 0), vel, P)
    assert np.hypot(*pair.amgpf) <= np.hypot(*pair.gpf) + 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_amgpf_bounded_by_gpf_for_any_m_with_cap(seed):
    rng = np.random.default_rng(seed)
    xs, ys, vel = random_scene(rng)
    capped = GpfParams(**{**P.__dict__, "cap_amgpf_to_gpf": True})
    pair = forces(xs, ys, rng.uniform(0, 1, xs.size), (0, 0), vel, capped)
    assert np.hypot(*pair.amgpf) <= np.hypot(*pair.gpf) + 1e-9


def test_non_uniform_m_can_exceed_gpf_without_cap():
    # Two equal opposite obstacles cancel under GPF; attending to one leaves the other's push.
    xs, ys = np.array([0.0, 0.0]), np.array([0.7, -0.7])
    pair = forces(xs, ys, np.array([1.0, 0.0]), (0, 0), (0, 0), P2)
    assert np.hypot(*pair.gpf) < 1e-12
    assert pair.amgpf[1] > 0.3  # pushed away from the unattended obstacle at -y


def test_combine_empty_and_zero_risk():
    np.testing.assert_array_equal(combine(np.zeros(0), np.zeros(0), np.zeros(0), 1.0), [0, 0])
    np.testing.assert_array_equal(combine(np.zeros(3), np.ones(3), np.zeros(3), 1.0), [0, 0])


def test_obstacle_radius_limits_the_set():
    xs, ys = np.array([0.5, 2.5]), np.array([0.0, 0.0])
    p = GpfParams(**{**P2.__dict__, "obstacle_radius_m": 1.0, "n": 0.0})
    pair = forces(xs, ys, None, (0, 0), (0, 0), p)
    assert pair.n_obstacles == 1


def test_params_validation_names_the_field():
    with pytest.raises(ValueError, match="gamma"):
        GpfParams(gamma=1.5)
    with pytest.raises(ValueError, match="t_safe_s"):
        GpfParams(t_safe_s=0.0)
    with pytest.raises(ValueError, match="n"):
        GpfParams(n=-1.0)


def test_extract_obstacles_window_and_radius():
    data = np.zeros((10, 10), np.int8)
    data[2, 3] = 100  # centre (0.35, 0.25) with origin (0, 0), res 0.1
    data[9, 9] = 100  # centre (0.95, 0.95)
    data[5, 5] = -1
    xs, ys = extract_obstacles(data, (0.0, 0.0), 0.1, (0.3, 0.3), 0.2)
    np.testing.assert_allclose(xs, [0.35])
    np.testing.assert_allclose(ys, [0.25])
    xs, _ = extract_obstacles(data, (0.0, 0.0), 0.1, (5.0, 5.0), 0.5)
    assert xs.size == 0


def test_lookup_attentiveness_outside_is_zero():
    att = np.array([[0.2, 0.4], [0.6, 0.8]], np.float32)
    m = lookup_attentiveness(
        att, (0.0, 0.0), 1.0, np.array([0.5, 1.5, 5.0]), np.array([1.5, 0.5, 0.5])
    )
    np.testing.assert_allclose(m, [0.6, 0.4, 0.0], rtol=1e-6)


def test_frames():
    assert yaw_from_quaternion((1, 0, 0, 0)) == 0.0
    yaw = yaw_from_quaternion((math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)))
    assert yaw == pytest.approx(math.pi / 2)
    # robot facing +y: a world force along -y is "backward" in the robot frame
    np.testing.assert_allclose(world_to_robot(np.array([0.0, -1.0]), yaw), [-1.0, 0.0], atol=1e-12)


# ---------------------------------------------------------------- engine


def grid_with_wall():
    data = np.zeros((40, 40), np.int8)  # 2 m x 2 m at 0.05 m, origin (-1, -1)
    data[:, 30] = 100  # wall at x = 0.525
    return data


def engine(mode="amgpf"):
    return HapticsEngine(
        params=P,
        limits=StaleLimits(odom_stale_s=0.2, occupancy_stale_s=2.0, attentiveness_stale_s=1.0),
        mode=mode,
    )


def test_engine_statuses_and_modes():
    e = engine()
    assert e.compute(0.0).status == "no_odom"
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    assert e.compute(0.0).status == "no_map"
    e.update_occupancy(grid_with_wall(), (-1.0, -1.0), 0.05, 0.0)
    out = e.compute(0.01)
    assert out.status == "ok" and out.force[0] < 0 and not out.attentiveness_ok
    assert out.force == out.force_gpf  # no attentiveness -> plain GPF
    e.update_attentiveness(np.ones((40, 40), np.float32), (-1.0, -1.0), 0.05, 0.0)
    out = e.compute(0.02)
    assert out.attentiveness_ok
    assert out.force[0] == pytest.approx(0.35 * out.force_gpf[0])
    e.set_mode("gpf")
    out = e.compute(0.03)
    assert out.mode == "gpf" and out.force == out.force_gpf
    e.set_mode("lh")
    out = e.compute(0.04)
    assert out.force == (0.0, 0.0) and out.force_gpf[0] < 0
    with pytest.raises(ValueError, match="mode"):
        e.set_mode("xyz")


def test_engine_fail_safe_rules():
    e = engine()
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    e.update_occupancy(grid_with_wall(), (-1.0, -1.0), 0.05, 0.0)
    e.update_attentiveness(np.ones((40, 40), np.float32), (-1.0, -1.0), 0.05, 0.0)
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 1.5)
    out = e.compute(1.5)  # attentiveness 1.5 s old > 1 s: m = 0 -> GPF
    assert not out.attentiveness_ok and out.force == out.force_gpf and out.status == "ok"
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 2.5)
    out = e.compute(2.5)  # map 2.5 s old: kept, with a warning status
    assert out.status == "stale_map" and out.force[0] < 0
    out = e.compute(2.8)  # odometry 0.3 s old: zero repulsion
    assert out.status == "stale_odom" and out.force == (0.0, 0.0)


def test_engine_rejects_non_finite_inputs_and_keeps_previous():
    e = engine()
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    e.update_occupancy(grid_with_wall(), (-1.0, -1.0), 0.05, 0.0)
    before = e.compute(0.0)
    with pytest.raises(ValueError, match="position"):
        e.update_odometry((math.nan, 0.0), 0.0, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="linear_velocity"):
        e.update_odometry((0.0, 0.0), 0.0, (math.inf, 0.0), 0.0)
    with pytest.raises(ValueError, match="resolution_m"):
        e.update_occupancy(grid_with_wall(), (-1.0, -1.0), math.nan, 0.0)
    with pytest.raises(ValueError, match="attentiveness.data"):
        e.update_attentiveness(np.full((40, 40), np.nan, np.float32), (-1, -1), 0.05, 0.0)
    assert e.compute(0.0) == before


def test_engine_reextracts_when_robot_moves_far():
    e = engine()
    e.update_odometry((-5.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    e.update_occupancy(grid_with_wall(), (-1.0, -1.0), 0.05, 0.0)
    assert e.compute(0.0).n_obstacles == 0
    e.update_odometry((0.0, 0.0), 0.0, (0.0, 0.0), 0.1)
    assert e.compute(0.1).n_obstacles > 0


def test_n0_uniform_weight_counts_zero_risk_cells_of_o():
    # A (R = 1) and a far cell C (d = 1.3 > d_safe, R = 0) both in O: f_y = -1 / 2
    xs, ys = np.array([0.0, 0.0]), np.array([0.7, 1.5])
    p0 = GpfParams(**{**P2.__dict__, "n": 0.0})
    np.testing.assert_allclose(
        forces(xs, ys, None, (0, 0), (0, 0), p0).gpf, [0.0, -0.5], atol=1e-12
    )


def test_n2_weighting():
    # w = R^2: f_y = (-1 * 1 + (3/7)^3) / (1 + (3/7)^2)
    xs, ys = two_obstacles()
    p = GpfParams(**{**P2.__dict__, "n": 2.0})
    rb = 3.0 / 7.0
    np.testing.assert_allclose(
        forces(xs, ys, None, (0, 0), (0, 0), p).gpf,
        [0.0, (-1.0 + rb**3) / (1.0 + rb**2)],
        atol=1e-12,
    )


def test_workspace_reuse_gives_identical_results_and_fresh_outputs():
    from services.haptics.core import Workspace, attention_factor

    rng = np.random.default_rng(7)
    xs, ys, vel = random_scene(rng, 500)
    m = rng.uniform(0, 1, xs.size)
    ws = Workspace(10)  # grows on demand
    a = forces(xs, ys, m, (0.1, -0.2), vel, P)
    b = forces(xs, ys, None, (0.1, -0.2), vel, P, ws=ws, factor=attention_factor(m, P.gamma))
    c = forces(xs[:100], ys[:100], None, (0.0, 0.0), vel, P, ws=ws)
    d = forces(xs, ys, None, (0.1, -0.2), vel, P, ws=ws, factor=attention_factor(m, P.gamma))
    np.testing.assert_array_equal(a.amgpf, b.amgpf)
    np.testing.assert_array_equal(b.amgpf, d.amgpf)
    np.testing.assert_array_equal(a.gpf, d.gpf)
    assert c.n_obstacles == 100 and not np.shares_memory(b.amgpf, d.amgpf)
