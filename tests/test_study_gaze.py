"""The simulated operator's gaze: where fixations land, blinks, seeds; amgpf-gaze end to end."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.core import EyetrackerStep, gaze_pixel
from services.sim.core import SimCore, SimCoreParams
from services.sim.render import CameraSpec
from services.study.gaze import Camera, GazeModel, GazeModelParams
from services.study.operator import SimulatedOperator, SubjectParams, task_from_description

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def scene():
    """The robot 1.5 m in front of E1's workstation 1, facing it; one rendered frame."""
    sim = SimCore(
        "e1_hallway", SimCoreParams(camera=CameraSpec(width_px=160, height_px=120)), seed=1
    )
    area = sim.env.working_areas[0]
    sim.place((area.center[0], area.center[1] + 0.40 - 1.5), yaw_deg=90.0)
    sim.step(0.0, 0.0, 0.1)
    f = sim.render()
    ws = next(o for o in sim.obstacles if o.name == "workstation_1")
    desc = sim.describe()
    sim.close()
    cam = Camera(f.rgb.shape[1], f.rgb.shape[0], tuple(f.K), f.T_world_camera, f.depth)
    return cam, f.depth, ws, desc


def operator_at_area(desc, phase="hold"):
    op = SimulatedOperator(
        task_from_description(desc), SubjectParams.from_seed(1), 1, 0.05, 0.005, 0.6, 1.2
    )
    op.phase, op.area_ix = phase, 0
    return op


def world_point(cam: Camera, depth, x, y):
    """The world point the gaze pixel shows (depth back-projected)."""
    u, v = gaze_pixel(x, y, cam.width, cam.height)
    c, r = int(round(u)), int(round(v))
    z = float(depth[r, c])
    fx, fy, cx, cy = cam.K
    pc = np.array([(c - cx) / fx * z, (r - cy) / fy * z, z])
    T = cam.T_world_camera
    return T[:3, :3] @ pc + T[:3, 3]


def test_fixations_land_on_the_attended_obstacle(scene):
    cam, depth, ws, desc = scene
    op = operator_at_area(desc)
    assert [op.task.obstacles[k].name for k in op.attended_obstacles()] == ["workstation_1"]
    params = replace(GazeModelParams(), task_share=1.0, gaze_noise_deg=0.3, blink_rate_per_min=1e-6)
    gaze = GazeModel(op, params, seed=5)
    on, total = 0, 0
    for t in np.arange(0.0, 20.0, 0.05):
        s = gaze.sample(float(t), cam)
        fix = gaze.fix
        if s is None or t < fix.start_s + fix.saccade_s:
            continue  # mid-saccade samples are on their way
        assert fix.target == "obstacle:workstation_1"
        total += 1
        on += ws.distance_m(world_point(cam, depth, s.x, s.y)[:2]) < 0.08
    assert total > 300 and on / total > 0.9, (on, total)
    assert gaze.counts["fixations"] > 40  # ~0.3 s fixations over 20 s


def test_path_fixations_look_at_the_floor_ahead(scene):
    cam, depth, _ws, desc = scene
    op = operator_at_area(desc, phase="travel")
    op.avoiding = ()
    params = replace(GazeModelParams(), path_share=1.0, gaze_noise_deg=0.3, blink_rate_per_min=1e-6)
    gaze = GazeModel(op, params, seed=2)
    s = gaze.sample(0.0, cam)
    assert gaze.fix.target in ("path", "centre")
    if gaze.fix.target == "path":
        p = world_point(cam, depth, s.x, s.y)
        assert abs(p[2] - gaze.fix.point[2]) < 0.15 or p[2] < 0.35


def test_blinks_publish_nothing_and_the_tracker_holds_the_last_sample(scene):
    cam, _depth, _ws, desc = scene
    params = replace(GazeModelParams(), blink_rate_per_min=30.0, blink_mean_s=0.3)
    gaze = GazeModel(operator_at_area(desc), params, seed=9)
    p = EyetrackerConfig()
    step = EyetrackerStep(p)
    blinked = lost = 0
    for t in np.arange(0.0, 60.0, 1 / 120):
        t = float(t)
        s = gaze.sample(t, cam)
        if gaze.blinking(t):
            assert s is None
            blinked += 1
            held = gaze.latest(t, cam)
            assert held is not None and held.t_s < gaze.blink[0]
            out = step.frame(held, t, cam.width, cam.height, cam.K, None)
            sal, reason = out.saliency, out.lost
            if t - held.t_s > p.gaze_timeout_s:
                assert sal is None and reason == "timeout"
                lost += 1
            else:
                assert reason is None and sal.shape == (cam.height, cam.width)
        else:
            assert s is not None
    n = gaze.counts["blinks"]
    assert 15 <= n <= 50  # 30 a minute, Poisson
    assert blinked / 120 == pytest.approx(n * 0.3, rel=0.35)
    assert lost > 0  # blinks longer than the 0.2 s timeout


def test_same_seed_same_scan_path(scene):
    cam, _depth, _ws, desc = scene

    def path(seed):
        g = GazeModel(operator_at_area(desc), GazeModelParams.from_seed(3), seed=seed)
        out = []
        for t in np.arange(0.0, 10.0, 0.1):
            s = g.sample(float(t), cam)
            out.append(None if s is None else (s.x, s.y))
        return out

    a, b, c = path(11), path(11), path(12)
    assert a == b
    assert a != c
    assert (
        GazeModelParams.from_seed(3) == GazeModelParams.from_seed(3) != GazeModelParams.from_seed(4)
    )


def test_one_subject_gaze_study_writes_the_awareness_table(tmp_path):
    out = tmp_path / "study"
    cmd = [
        sys.executable,
        "-m",
        "ame.cli",
        "study",
        "--subjects",
        "1",
        "--reps",
        "1",
        "--envs",
        "e1",
        "--modes",
        "amgpf-gaze",
        "--out",
        str(out),
        "--workers",
        "1",
        "--camera",
        "64x48",
        "--max-trial-s",
        "12",
    ]
    r = subprocess.run(
        cmd,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )
    assert r.returncode == 0, r.stderr
    trial = json.loads(next((out / "trials").glob("*.json")).read_text())
    assert trial["spec"]["mode"] == "amgpf-gaze"
    met = trial["metrics"]
    assert met["gaze_frames_used"] > 0 and met["gaze_fixations"] > 10
    assert met["awareness_samples"] > 0 and "wall_north" in trial["awareness"]["intervals"]
    analysis = json.loads((out / "analysis.json").read_text())
    for key in ("awareness_auc", "unsafe_softening", "missed_softening"):
        assert "amgpf-gaze" in analysis[key]
    assert math.isfinite(analysis["unsafe_softening"]["amgpf-gaze"][0])
    report = (out / "report.md").read_text()
    assert "## Awareness" in report and "Calibration" in report and "AMGPF-GAZE" in report
