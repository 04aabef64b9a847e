"""Pure device pieces: mapping, simulated Falcon + hand, the I/O cycle, operators, keyboard,
nifalcon loading."""

import math
from dataclasses import fields

import numpy as np
import pytest

from services.device.backends import (
    DeviceUnavailable,
    KeyboardBackend,
    NiFalconBackend,
    SimFalconBackend,
    load_shim,
)
from services.device.core import IO_BAD_POSITION, IO_MISS, DeviceParams, DeviceStep
from services.device.falcon_sim import (
    FalconParams,
    FalconSim,
    HandParams,
    TrajectoryOperator,
    scripted_operator,
)
from services.device.mapping import DeviceMapping, MappingParams, VelocityEstimator

MAPPING = [f.name for f in fields(MappingParams)]
M = DeviceMapping(
    MappingParams(
        workspace_m=0.05,
        deadband_m=0.005,
        max_linear_mps=0.6,
        max_angular_radps=1.0,
        centering_stiffness_npm=40.0,
        centering_damping_nspm=2.0,
        z_damping_nspm=20.0,
        max_force_n=9.0,
    )
)


# ---------------------------------------------------------------- mapping


def test_deadband_then_linear_then_saturated():
    assert M.velocity_command((0.004, -0.004, 0.0)) == (0.0, 0.0)
    lin, ang = M.velocity_command((0.0275, -0.0275, 0.0))  # (0.0275 - 0.005) / 0.045 = 0.5
    assert lin == pytest.approx(0.3) and ang == pytest.approx(-0.5)
    assert M.velocity_command((0.2, 0.2, 0.0)) == pytest.approx((0.6, 1.0))
    assert M.velocity_command((-0.05, 0.0, 0.03)) == pytest.approx((-0.6, 0.0))


def test_base_force_spring_damper_and_z_damping():
    f = M.device_force((0.01, -0.02, 0.0), (0.1, 0.0, 0.05))
    np.testing.assert_allclose(f, [-40 * 0.01 - 2 * 0.1, 40 * 0.02, -20 * 0.05])


def test_repulsion_mapped_onto_device_axes_and_clamped():
    f = M.device_force((0.01, -0.02, 0.0), (0.1, 0.0, 0.05), (-3.0, 2.0))
    np.testing.assert_allclose(f, [-3.6, 2.8, -1.0])
    big = M.device_force((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-20.0, 0.0))
    np.testing.assert_allclose(big, [-9.0, 0.0, 0.0])
    assert np.hypot(*M.device_force((0.05, 0.05, 0), (1, 1, 1), (15, -15))[:2]) <= 9.0 + 1e-9


def test_obstacle_on_the_right_pushes_the_handle_toward_a_left_turn():
    f = M.repulsion_on_device((0.0, 4.0))  # force points left (from a cell on the right)
    assert f[1] > 0
    assert M.velocity_command((0.0, 0.02, 0.0))[1] > 0  # +y handle -> positive yaw rate


def test_mapping_params_validation():
    with pytest.raises(ValueError, match="deadband_m"):
        MappingParams(deadband_m=0.06)
    with pytest.raises(ValueError, match="max_force_n"):
        MappingParams(max_force_n=0.0)


def test_velocity_estimator_tracks_a_ramp():
    est = VelocityEstimator(cutoff_hz=50.0)
    for k in range(200):
        v = est.update((0.1 * k * 1e-3, 0.0, 0.0), 1e-3)
    assert v[0] == pytest.approx(0.1, rel=1e-3)


# ---------------------------------------------------------------- simulated Falcon + hand


def settle(sim, target, force, seconds=3.0, dt=1e-3):
    for _ in range(int(seconds / dt)):
        pos = sim.step(dt, target, force)
    return pos


def test_constant_force_displaces_the_hand_by_f_over_k():
    sim = FalconSim(hand=HandParams(stiffness_npm=200.0, damping_nspm=5.0))
    pos = settle(sim, (0, 0, 0), (2.0, 0.0, 0.0))
    assert pos[0] == pytest.approx(0.01, abs=1e-5)


def test_force_is_clamped_to_the_device_maximum():
    sim = FalconSim(FalconParams(max_force_n=9.0))
    pos = settle(sim, (0, 0, 0), (0.0, -20.0, 0.0))
    np.testing.assert_allclose(sim.rendered_force, [0.0, -9.0, 0.0])
    assert pos[1] == pytest.approx(-0.045, abs=1e-5)


def test_workspace_end_stops():
    sim = FalconSim(FalconParams(workspace_m=0.05))
    pos = settle(sim, (0.2, -0.2, 0.0), (0, 0, 0), seconds=1.0)
    np.testing.assert_allclose(pos[:2], [0.05, -0.05])
    assert np.all(np.abs(sim.velocity[:2]) == 0.0)


def test_same_inputs_same_trajectory_and_outputs_are_copies():
    op = scripted_operator("turn")
    runs = []
    for _ in range(2):
        sim = FalconSim()
        traj = [sim.step(2e-3, op.target(k * 2e-3), (0.5, 0.0, 0.0)) for k in range(500)]
        runs.append(np.array(traj))
    np.testing.assert_array_equal(runs[0], runs[1])
    p = sim.position
    p[0] = 99.0
    assert sim.position[0] != 99.0


def test_large_step_is_substepped_like_small_steps():
    a, b = FalconSim(), FalconSim()
    for _ in range(100):
        a.step(0.01, (0.02, 0.0, 0.0), (0, 0, 0))
    for _ in range(1000):
        b.step(0.001, (0.02, 0.0, 0.0), (0, 0, 0))
    np.testing.assert_allclose(a.position, b.position, atol=1e-4)


def test_step_validation():
    sim = FalconSim()
    with pytest.raises(ValueError, match="dt_s"):
        sim.step(0.0, (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        sim.step(1e-3, (np.nan, 0, 0), (0, 0, 0))


def test_repulsion_slows_the_commanded_velocity_through_the_device_step():
    """A hand aiming at x = 3 cm on sim-falcon, through the device step's I/O cycle (the
    node's and the study's), with and without a 6 N repulsion."""
    hold = TrajectoryOperator([0.0, 1.0], [[0.03, 0.0, 0.0], [0.03, 0.0, 0.0]])
    results = []
    for rep in ((0.0, 0.0), (-6.0, 0.0)):
        step = DeviceStep(DeviceParams(**{f: getattr(M.p, f) for f in MAPPING}))
        be = SimFalconBackend(hold)
        for k in range(3001):
            step.haptic_force(rep, "ok", k * 1e-3)
            step.io_cycle(be, 1e-3, k * 1e-3)
        results.append(step.command(3.0).linear_mps)
    free, pushed = results
    # equilibrium x = k_h * 0.03 / (k_h + k_c) without, (k_h * 0.03 - 6) / (k_h + k_c) with
    assert free == pytest.approx((200 * 0.03 / 240 - 0.005) / 0.045 * 0.6, rel=1e-3)
    assert pushed == pytest.approx(0.0)  # (6 - 6) / 240 = 0: inside the deadband


# ---------------------------------------------------------------- operators and backends


def test_trajectory_operator_interpolates_and_holds(tmp_path):
    op = TrajectoryOperator([0.0, 1.0], [[0, 0, 0], [0.02, -0.01, 0]])
    np.testing.assert_allclose(op.target(0.5), [0.01, -0.005, 0])
    np.testing.assert_allclose(op.target(5.0), [0.02, -0.01, 0])
    path = tmp_path / "hand.csv"
    path.write_text("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0.02,-0.01,0\n")
    np.testing.assert_allclose(TrajectoryOperator.from_csv(path).target(0.5), [0.01, -0.005, 0])
    with pytest.raises(ValueError, match="increasing"):
        TrajectoryOperator([0.0, 0.0], [[0, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="script"):
        scripted_operator("dance")


def test_sim_backend_follows_the_script():
    be = SimFalconBackend(scripted_operator("forward"))
    t = 0.0
    while t < 3.0:
        be.write_force((0, 0, 0))
        be.update(t)
        t += 1e-3
    assert be.position()[0] == pytest.approx(0.03, abs=1e-3)


def test_keyboard_backend_moves_and_shows_the_force_it_would_render():
    kb = KeyboardBackend(step_m=0.005)
    for ch in "www" + "a":
        kb.feed(ch)
    assert kb.position() == pytest.approx((0.015, 0.005, 0.0))
    kb.write_force((-12.0, 0.0, 0.0))
    assert kb.would_render() == pytest.approx((-9.0, 0.0, 0.0))
    assert kb.rendered_force() == (0.0, 0.0, 0.0)
    assert "would render fx=-9.00" in kb.readout()
    kb.feed(" ")
    assert kb.position() == (0.0, 0.0, 0.0)


def test_nifalcon_missing_gives_a_clear_message(monkeypatch):
    from services.device import backends

    monkeypatch.setattr(backends, "find_shim", lambda explicit="": None)
    with pytest.raises(DeviceUnavailable, match=r"libnifalcon .*make -C"):
        NiFalconBackend().open()
    with pytest.raises(DeviceUnavailable, match="libnifalcon"):
        load_shim()


def test_nifalcon_axis_mapping_round_trip():
    be = NiFalconBackend(z_center_m=0.11, axis_signs=(-1.0, -1.0, 1.0))
    be._pos[0], be._pos[1], be._pos[2] = 0.01, 0.02, 0.08  # falcon frame
    assert be.position() == pytest.approx((0.03, -0.01, 0.02))
    be.write_force((1.0, 2.0, 3.0))  # device frame -> falcon (x <- -y_dev, y <- z_dev, z <- -x)
    assert tuple(be._force) == pytest.approx((-2.0, 3.0, -1.0))


def test_io_cycle_on_the_simulated_falcon_is_deterministic_and_slowed_by_repulsion():
    """The device step's I/O cycle (the node's and the lockstep study's) on sim-falcon."""

    def run(rep):
        step = DeviceStep(DeviceParams(force_stale_s=1.0))
        be = SimFalconBackend(scripted_operator("turn"))
        out = []
        for k in range(2000):
            step.haptic_force(rep, "ok", k * 1e-3)
            assert step.io_cycle(be, 1e-3, k * 1e-3) is None
            out.append((step.sample, step.command(k * 1e-3)))
        return out

    a, b = run((0.0, 0.0)), run((0.0, 0.0))
    assert a == b
    pushed = run((-4.0, 0.0))
    assert pushed[-1][1].linear_mps < a[-1][1].linear_mps
    assert a[-1][1].angular_radps > 0  # hand aims left -> turn left
    assert all(np.linalg.norm(s.force) <= 9.0 + 1e-9 for s, _ in pushed)
    assert any(s.wanted_n > 9.0 for s, _ in run((-12.0, 0.0)))  # clamped, and said so
    assert pushed[-1][0].repulsion == (-4.0, 0.0)


class _Glitch:
    """A backend that misses a cycle, then answers with a non-finite position."""

    def __init__(self):
        self.answers = [False, True]
        self.written = []

    def update(self, now_s):
        return self.answers.pop(0)

    def position(self):
        return (math.nan, 0.0, 0.0)

    def write_force(self, f):
        self.written.append(f)


def test_io_cycle_writes_no_force_and_keeps_no_position_from_a_glitching_device():
    step, be = DeviceStep(), _Glitch()
    assert step.io_cycle(be, 1e-3, 0.0) == IO_MISS
    assert step.io_cycle(be, 1e-3, 0.001) == IO_BAD_POSITION
    assert be.written == [] and step.sample is None
    assert step.command(0.001).reason == "device_stale"
