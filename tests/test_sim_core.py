"""Sim core: balance and tracking, determinism, collisions, dwell timers, camera model."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from services.sim import envs  # noqa: E402
from services.sim.core import SimCore, SimCoreParams, steps_per_sample  # noqa: E402
from services.sim.render import CameraSpec  # noqa: E402
from services.sim.trial import Trial  # noqa: E402

SMALL = CameraSpec(width_px=160, height_px=120)


def step_response(core: SimCore, v: float, w: float, duration_s: float, t_step_s: float = 0.5):
    """Hold still for ``t_step_s``, then command (v, w); return times and states."""
    t, states = [], []
    n = round(duration_s / core.settings.timestep_s)
    for k in range(n):
        on = k * core.settings.timestep_s >= t_step_s
        core.step(v if on else 0.0, w if on else 0.0)
        t.append(core.sim_time_s)
        states.append(core.state())
    return np.array(t), states


def settling_and_overshoot(t, y, target, t_step_s, band=0.05):
    """Settling time (last exit from a +-band*target tube) after the step, overshoot in %."""
    sel = t >= t_step_s
    t, y = t[sel] - t_step_s, np.asarray(y)[sel]
    outside = np.flatnonzero(np.abs(y - target) > band * abs(target))
    settle = float(t[outside[-1]]) if len(outside) else 0.0
    overshoot = max(0.0, (float(np.max(y * np.sign(target))) - abs(target)) / abs(target))
    return settle, 100.0 * overshoot


@pytest.fixture(scope="module")
def core():
    c = SimCore("e1_hallway", SimCoreParams(camera=SMALL), seed=0)
    yield c
    c.close()


def test_balances_and_tracks_forward_velocity_step(core):
    core.reset()
    t, st = step_response(core, 0.5, 0.0, 6.0)
    v = [s.forward_velocity_mps for s in st]
    settle, over = settling_and_overshoot(t, v, 0.5, 0.5)
    print(f"\nvelocity step 0 -> 0.5 m/s: settling (5%) {settle:.2f} s, overshoot {over:.1f} %")
    assert not core.fallen
    assert max(abs(s.pitch_rad) for s in st) < 0.3
    assert settle < 2.5 and over < 15.0
    assert abs(np.mean(v[-200:]) - 0.5) < 0.025
    assert abs(st[-1].y) < 0.05 and abs(st[-1].yaw_rad) < 0.02


def test_balances_and_tracks_yaw_rate_step(core):
    core.reset()
    t, st = step_response(core, 0.0, 1.0, 4.0)
    w = [s.yaw_rate_radps for s in st]
    settle, over = settling_and_overshoot(t, w, 1.0, 0.5)
    print(f"\nyaw-rate step 0 -> 1.0 rad/s: settling (5%) {settle:.2f} s, overshoot {over:.1f} %")
    assert not core.fallen
    assert settle < 1.5 and over < 15.0
    assert abs(np.mean(w[-200:]) - 1.0) < 0.05
    assert math.hypot(st[-1].x, st[-1].y) < 0.3  # turned on the spot


def test_stands_still_without_command(core):
    core.reset()
    core.step(0.0, 0.0, 3.0)
    s = core.state()
    assert not s.fallen and abs(s.pitch_rad) < 0.01 and math.hypot(s.x, s.y) < 0.02


def test_fall_is_detected_and_ends_the_trial(core):
    core.reset()
    core.data.qvel[core.ix.dof_root + 4] = 12.0  # a hard shove in pitch
    kinds = [e.kind for e in core.step(0.0, 0.0, 3.0)]
    assert "fall" in kinds and core.fallen
    assert core.trial.summary()["outcome"] == "fall"
    assert kinds.count("fall") == 1


def _run_noisy(seed: int):
    st = SimCoreParams(
        camera=SMALL, depth_noise_m=0.01, odom_drift_mps=0.01, odom_yaw_drift_radps=0.005
    )
    c = SimCore("e2_warehouse", st, seed=seed)
    odom = []
    for k in range(300):
        c.step(0.4, 0.3 * math.sin(k / 50.0), 0.01)
        if k % 5 == 0:
            odom.append(c.odometry())
    frames = [c.render(), c.render()]
    c.close()
    return np.array([o.position + o.orientation for o in odom]), frames


def test_same_seed_same_trajectory_and_fresh_buffers():
    a, fa = _run_noisy(7)
    b, fb = _run_noisy(7)
    c, _ = _run_noisy(8)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fa[0].depth, fb[0].depth)
    assert not np.array_equal(a, c)  # the drift follows the seed
    assert not np.shares_memory(fa[0].depth, fa[1].depth)
    assert not np.shares_memory(fa[0].rgb, fa[1].rgb)
    assert not np.array_equal(fa[0].depth, fa[1].depth)  # noise is fresh per frame


def test_collision_counted_once_per_contact_episode_trial_level():
    env = envs.load_env("e1_hallway")
    tr = Trial(env, collision_debounce_s=0.3, collision_separation_m=0.1)
    tr.start(0.0, (0.0, 0.0))
    events = []
    for k in range(400):  # 4 s at 100 Hz
        t = k * 0.01
        touching, xy = set(), (0.0, 0.0)
        if 0.5 <= t < 1.5 and not (0.9 <= t < 1.0):  # bouncing: a 0.1 s gap
            touching = {"wall_back"}
        if 1.6 <= t < 2.0:  # 0.5 s later but it has not moved
            touching = {"wall_back"}
        if 2.0 <= t < 2.4:
            xy = (0.5, 0.0)  # drives away ...
        if 2.4 <= t < 2.9:  # ... and comes back: new episodes
            touching = {"wall_back", "bench"}
        events += tr.update(t, xy, touching)
    hits = [d["obstacle"] for k, d in events if k == "collision"]
    assert hits[0] == "wall_back" and sorted(hits[1:]) == ["bench", "wall_back"]
    assert tr.collisions == 3 and tr.collisions_by_obstacle == {"wall_back": 2, "bench": 1}


def test_driving_into_a_wall_is_one_collision(core):
    core.reset()
    events = core.step(-0.3, 0.0, 7.0)  # back into wall_back (1.5 m behind) and push
    hits = [e.data["obstacle"] for e in events if e.kind == "collision"]
    assert hits == ["wall_back"], hits
    events = core.step(0.4, 0.0, 2.0)  # drive away ...
    events += core.step(-0.4, 0.0, 5.0)  # ... and back into it: a second episode
    hits = [e.data["obstacle"] for e in events if e.kind == "collision"]
    assert hits == ["wall_back"], hits
    assert core.trial.collisions == 2


def test_dwell_timer_resets_when_leaving_trial_level():
    env = envs.load_env("e1_hallway")
    area = env.working_areas[0]
    tr = Trial(env)
    tr.start(0.0, (0.0, 0.0))
    inside, outside = area.center, (area.center[0] + 1.0, area.center[1])
    ev = []
    for k in range(3000):  # 30 s at 100 Hz
        t = k * 0.01
        xy = inside if (t < 10.0 or t >= 12.0) else outside
        ev += tr.update(t, xy)
    kinds = [k for k, _ in ev]
    assert kinds[:3] == ["area_entered", "area_left", "area_entered"]
    left = next(d for k, d in ev if k == "area_left")
    assert 9.9 <= left["dwell_s"] <= 10.01
    done = next(d for k, d in ev if k == "area_done")
    assert tr.areas[0].done and abs(tr.areas[0].done_at_s - 27.0) < 0.011
    assert done["areas_done"] == 1


def test_goal_needs_all_areas_and_summary_fields():
    env = envs.load_env("e1_hallway")
    tr = Trial(env)
    tr.start(0.0, (0.0, 0.0))
    assert tr.update(1.0, env.goal.center) == []  # goal before the tasks: nothing
    t = 1.0
    for area in env.working_areas:
        for _ in range(1600):
            t += 0.01
            tr.update(t, area.center)
    ev = tr.update(t + 0.01, env.goal.center)
    assert [k for k, _ in ev] == ["goal", "trial_summary"]
    s = ev[-1][1]
    assert s["completed"] and s["areas_done"] == 3 and s["collisions"] == 0
    assert s["distance_m"] > 20 and s["average_speed_mps"] > 0


def test_dwell_in_physics_working_area(core):
    core.reset()
    area = core.env.working_areas[0]
    core.place(area.center, yaw_deg=90.0)
    events = core.step(0.0, 0.0, 15.5)
    kinds = [e.kind for e in events]
    assert "area_entered" in kinds and "area_done" in kinds and not core.fallen
    assert core.progress()["areas"][0]["done"]


def test_working_areas_are_0p4_m_from_their_obstacles():
    for name in ("e1_hallway", "e2_warehouse"):
        c = SimCore(name, SimCoreParams(camera=SMALL))
        d = c.describe()
        assert len(d["working_areas"]) == 3
        for a in d["working_areas"]:
            assert a["distance_to_obstacle_m"] == pytest.approx(0.4, abs=1e-6), (name, a)
        assert d["robot"]["camera_height_m"] == pytest.approx(0.9)
        names = {o["name"] for o in d["obstacles"]}
        assert {a["obstacle"] for a in d["working_areas"]} <= names
        c.close()


def _reproject(frame):
    fx, fy, cx, cy = frame.K
    v, u = np.nonzero(frame.depth > 0)
    z = frame.depth[v, u].astype(np.float64)
    pc = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z, np.ones_like(z)])
    return (frame.T_world_camera @ pc)[:3].T, v


def test_camera_floor_pixels_reproject_to_z0(core):
    core.reset()
    core.step(0.0, 0.0, 0.5)
    f = core.render()
    assert f.rgb.shape == (120, 160, 3) and f.depth.dtype == np.float32
    pts, rows = _reproject(f)
    floor = pts[rows >= 100]  # bottom of the image: floor 1-2 m ahead
    assert len(floor) > 1000
    assert np.max(np.abs(floor[:, 2])) < 0.01
    assert np.all(floor[:, 0] > 0.3)  # in front of the robot


def test_camera_finds_a_known_box(tmp_path):
    (tmp_path / "box.xml").write_text(
        '<mujoco><worldbody><light directional="true" dir="0 0 -1"/>'
        '<geom name="floor" type="plane" size="0 0 1"/>'
        '<body name="box"><geom type="box" pos="3 0.5 0.25" size="0.25 0.25 0.25" '
        'rgba="1 0 0 1"/></body></worldbody></mujoco>'
    )
    (tmp_path / "box.json5").write_text(
        '{name: "box_test", mjcf: "box.xml", start: {xy: [0, 0], yaw_deg: 0},'
        ' working_areas: [{center: [2.35, 0.5], half_size: [0.2, 0.2], obstacle: "box"}],'
        " goal: {center: [-2, 0], half_size: [0.5, 0.5]}}"
    )
    c = SimCore(str(tmp_path / "box.json5"), SimCoreParams(camera=SMALL))
    f = c.render()
    pts, _ = _reproject(f)
    above = pts[pts[:, 2] > 0.05]
    assert len(above) > 200
    lo, hi = np.array([2.75, 0.25, 0.0]) - 0.02, np.array([3.25, 0.75, 0.5]) + 0.02
    assert np.all((above >= lo) & (above <= hi))
    assert abs(np.min(above[:, 0]) - 2.75) < 0.02  # the front face, where it stands
    assert c.describe()["working_areas"][0]["distance_to_obstacle_m"] == pytest.approx(0.4)
    c.close()


def _frames(env: str, bounded: bool, monkeypatch, n: int = 6):
    """``n`` frames along a drive through ``env``, with the floor drawn finite or not."""
    import services.sim.render as render

    with monkeypatch.context() as m:
        if not bounded:
            m.setattr(render, "bound_infinite_planes", lambda model, far_m: [])
        c = SimCore(env, SimCoreParams(camera=SMALL), seed=3)
        c.reset(3)
        out = []
        for i in range(n):
            c.step(0.35, 0.25 * math.sin(i), 1.0)
            out.append(c.render())
        floor = c.model.geom_size[c._floor].copy()
        qpos = c.data.qpos.copy()
        c.close()
    return out, floor, qpos


@pytest.mark.parametrize("env", ["e1", "e2"])
def test_floor_drawn_finite_looks_the_same_and_collides_the_same(env, monkeypatch):
    new, floor, q_new = _frames(env, True, monkeypatch)
    old, floor_old, q_old = _frames(env, False, monkeypatch)
    assert np.all(floor_old[..., :2] == 0)  # the environment's floor is infinite
    half = floor[..., 0]
    assert np.all(half == np.round(half)) and np.all(half > 18.0)  # whole metres, past far
    assert np.array_equal(q_new, q_old)  # the physics did not notice
    ranged = np.concatenate([f.depth for f in old]) > 0
    depth_new = np.concatenate([f.depth for f in new])
    depth_old = np.concatenate([f.depth for f in old])
    same_depth = np.isclose(depth_new, depth_old, atol=1e-3)
    assert same_depth[ranged].mean() > 0.99
    rgb_diff = np.abs(
        np.concatenate([f.rgb for f in new]).astype(int)
        - np.concatenate([f.rgb for f in old]).astype(int)
    ).max(axis=-1)
    assert (rgb_diff[ranged] > 8).mean() < 0.01  # in the sensor's range: the same picture


def test_depth_range_and_intrinsics_from_fov():
    spec = CameraSpec(width_px=640, height_px=480, fovy_deg=55.0)
    fx, fy, cx, cy = spec.intrinsics()
    assert fx == fy and cx == 319.5 and cy == 239.5
    assert math.degrees(2 * math.atan(240 / fy)) == pytest.approx(55.0)
    with pytest.raises(ValueError):
        CameraSpec(depth_min_m=10.0, depth_max_m=9.0)


def test_settings_validation_and_env_errors(tmp_path):
    assert steps_per_sample(0.0025, 200.0) == 2
    with pytest.raises(ValueError, match="dt_s"):
        SimCore("e1", SimCoreParams(camera=SMALL)).step(0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="odom_rate_hz"):
        SimCoreParams(odom_rate_hz=300.0)
    with pytest.raises(ValueError, match="unknown environment"):
        envs.load_env("nowhere")
    (tmp_path / "bad.json5").write_text('{mjcf: "x.xml", colour: 1}')
    with pytest.raises(ValueError, match="unknown keys"):
        envs.load_env(str(tmp_path / "bad.json5"))
    assert {"e1_hallway", "e2_warehouse"} <= set(envs.list_envs())
