"""The lockstep loop's rates: from the services' own fields, whole ticks or refused."""

from __future__ import annotations

import os

import pytest

from services.mapper.config import MapperConfig
from services.memory.config import MemoryConfig
from services.study.pipeline import ChainParams, LockstepParams, LockstepTrial, TrialSpec
from services.study.schedule import Schedule

os.environ.setdefault("MUJOCO_GL", "egl")
RATES = dict(
    physics_step_s=0.0025,
    device_rate_hz=100.0,
    camera_rate_hz=10.0,
    occupancy_period_s=0.5,
    attentiveness_period_s=0.1,
    trace_rate_hz=10.0,
)


def test_the_default_rates_are_whole_ticks():
    s = Schedule.of(**RATES)
    assert (s.physics_per_tick, s.ticks_per_frame) == (4, 10)
    assert (s.frames_per_occupancy, s.frames_per_attentiveness, s.ticks_per_trace) == (5, 1, 10)
    assert s.tick_s == pytest.approx(0.01)
    # frames on the first tick, then every 10 ticks of sim time since the start
    assert [n for n in range(1, 32) if s.frame_due(n)] == [1, 10, 20, 30]


@pytest.mark.parametrize(
    "change, field",
    [
        ({"camera_rate_hz": 7.0}, "LockstepParams.camera_rate_hz"),  # 1/7 s: 14.3 ticks
        ({"device_rate_hz": 1000.0}, "LockstepParams.device_rate_hz"),  # 0.4 physics steps
        ({"occupancy_period_s": 0.35}, "mapper.occupancy_period_s"),  # 3.5 frames
        ({"attentiveness_period_s": 0.05}, "memory.publish_period_s"),  # half a frame
        ({"trace_rate_hz": 30.0}, "LockstepParams.trace_rate_hz"),
    ],
)
def test_a_rate_that_is_not_whole_ticks_is_refused_by_name(change, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")) as err:
        Schedule.of(**(RATES | change))
    assert "not a whole number" in str(err.value)


def test_the_trial_takes_its_publication_periods_from_the_services_config():
    cfg = ChainParams(mapper=MapperConfig(occupancy_period_s=0.2))
    settings = LockstepParams(camera_width_px=32, camera_height_px=24, max_trial_s=1.0)
    trial = LockstepTrial(TrialSpec("e1", "gpf", 1), settings, cfg)
    assert trial.schedule.frames_per_occupancy == 2
    published = []
    occupancy = trial.haptics.occupancy
    trial.haptics.occupancy = lambda *a: published.append(a[-1]) or occupancy(*a)
    res = trial.run()
    frames = res.metrics["frames"]
    assert frames >= 9 and len(published) == (frames + 1) // 2  # every second frame
    with pytest.raises(ValueError, match=r"memory\.publish_period_s"):
        LockstepTrial(
            TrialSpec("e1", "gpf", 1),
            settings,
            ChainParams(memory=MemoryConfig(publish_period_s=0.15)),
        )
