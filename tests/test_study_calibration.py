"""The committed force calibration follows the system: `ame calibrate` and its drift test.

`services/study/calibration.json` holds what `ame calibrate --write` measured: the
unclamped GPF at rest at every working-area centre, on the maps the mapper built
while simulated subjects drove the course under LH, per unit of force_scale_n, and
the force_scale_n that makes their mean 10 N (the paper's set-up).

The drift test re-measures one area cheaply (E1, subject 1, the first 45 s of the
trial: the drive in, the 15 s dwell and the back-out, at the study's camera size and
rate) and fails when it differs by more than 20 % from the committed value for that
area: the mapper, saliency, renderer or course changed, so run `ame calibrate
--write` again and update HapticsConfig.force_scale_n.
"""

from __future__ import annotations

import os

import pytest

from services.haptics.config import HapticsConfig
from services.study.calibrate import drift_check_settings, load_calibration
from services.study.pipeline import LockstepParams, LockstepTrial, TrialSpec
from services.study.protocol import STUDY_CAMERA, STUDY_CAMERA_RATE_HZ

os.environ.setdefault("MUJOCO_GL", "egl")


def test_the_haptics_default_is_the_committed_calibration():
    cal = load_calibration()
    assert HapticsConfig().force_scale_n == pytest.approx(cal["force_scale_n"], rel=0.01)
    assert cal["camera"] == f"{STUDY_CAMERA[0]}x{STUDY_CAMERA[1]}"
    assert cal["camera_rate_hz"] == STUDY_CAMERA_RATE_HZ and cal["mode"] == "lh"
    assert len(cal["gpf_per_unit_scale"]) == 6  # three areas in each course
    mean = sum(cal["gpf_at_areas_n"].values()) / len(cal["gpf_at_areas_n"])
    assert mean == pytest.approx(cal["target_n"], rel=0.02)
    assert cal["target_n"] == pytest.approx(10.0)


def test_committed_calibration_has_not_drifted():
    cal = load_calibration()
    w, h = STUDY_CAMERA
    settings = drift_check_settings(
        LockstepParams(camera_width_px=w, camera_height_px=h, camera_rate_hz=STUDY_CAMERA_RATE_HZ)
    )
    trial = LockstepTrial(TrialSpec("e1", "lh", 1), settings)
    res = trial.run()
    assert res.metrics["areas_done"] >= 1, "subject 1 did not finish E1's first area in 45 s"
    name = trial.sim.env.working_areas[0].name
    measured = res.metrics["gpf_at_areas_n"][name] / trial.cfg.haptics.force_scale_n
    committed = cal["gpf_per_unit_scale"][f"e1/{name}"]
    drift = measured / committed - 1
    assert abs(drift) <= 0.20, (
        f"GPF at {name} drifted {100 * drift:+.0f} % from the "
        "committed calibration: run `ame calibrate --write`"
    )
