"""End to end in lockstep: a scripted driver completes E1 and E2 without collisions."""

from __future__ import annotations

import math

import pytest

from services.sim.core import SimCore, SimCoreParams
from services.sim.render import CameraSpec

# ("go", x, y) drive to a point; ("back", x, y) reverse to it; ("face", yaw_deg); ("wait", s)
E1_ROUTE = [
    ("go", 8.5, 0.0),
    ("face", 90),
    ("go", 8.5, 0.3),
    ("wait", 15.3),
    ("back", 8.5, 0.0),
    ("go", 18.7, 0.0),
    ("face", -90),
    ("go", 18.7, -0.3),
    ("wait", 15.3),
    ("back", 18.7, 0.0),
    ("go", 31.6, 0.0),
    ("go", 31.6, 10.8),
    ("face", 0),
    ("go", 31.9, 10.8),
    ("wait", 15.3),
    ("back", 31.6, 10.8),
    ("go", 31.6, 17.0),
]
E2_ROUTE = [
    ("go", 2.5, 0.2),
    ("go", 6.0, -0.2),
    ("go", 8.5, 0.0),
    ("go", 10.0, 0.1),
    ("face", 90),
    ("go", 10.0, 0.5),
    ("wait", 15.3),
    ("back", 10.0, 0.15),
    ("go", 13.5, -0.2),
    ("go", 16.0, 0.2),
    ("go", 19.5, -0.2),
    ("go", 21.5, 0.2),
    ("go", 25.0, -0.1),
    ("face", -90),
    ("go", 25.0, -0.5),
    ("wait", 15.3),
    ("back", 25.0, -0.15),
    ("go", 29.0, -0.2),
    ("go", 31.5, 0.2),
    ("go", 34.5, -0.2),
    ("go", 36.5, 0.2),
    ("go", 40.0, 0.15),
    ("face", 90),
    ("go", 40.0, 0.5),
    ("wait", 15.3),
    ("back", 40.0, 0.15),
    ("go", 43.5, 0.2),
    ("go", 45.0, 0.0),
]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _command(s, leg):
    """(v, w) for one route leg, or None once the leg is done."""
    if leg[0] == "face":
        err = _wrap(math.radians(leg[1]) - s.yaw_rad)
        if abs(err) < 0.03 and abs(s.yaw_rate_radps) < 0.1:
            return None
        return 0.0, max(-0.8, min(0.8, 2.5 * err))
    dx, dy = leg[1] - s.x, leg[2] - s.y
    dist = math.hypot(dx, dy)
    if dist < 0.04:
        return None
    sign = -1.0 if leg[0] == "back" else 1.0
    err = _wrap(math.atan2(sign * dy, sign * dx) - s.yaw_rad)
    v = sign * min(0.5, 0.8 * dist + 0.05) if abs(err) < 0.35 or dist < 0.15 else 0.0
    return v, max(-0.8, min(0.8, 2.5 * err))


def drive(core: SimCore, route, dt_s: float = 0.05, leg_limit_s: float = 120.0):
    """A simple operator: turn towards the target, then drive while steering."""
    events = []
    for leg in route:
        if leg[0] == "wait":
            events += core.step(0.0, 0.0, leg[1])
            continue
        t_end = core.sim_time_s + leg_limit_s
        while core.sim_time_s < t_end and not core.trial.finished:
            cmd = _command(core.state(), leg)
            if cmd is None:
                break
            events += core.step(*cmd, dt_s)
    return events + core.step(0.0, 0.0, 0.5)


@pytest.mark.parametrize("env,route", [("e1_hallway", E1_ROUTE), ("e2_warehouse", E2_ROUTE)])
def test_scripted_driver_completes_the_trial(env, route):
    core = SimCore(env, SimCoreParams(camera=CameraSpec(160, 120)))
    events = drive(core, route)
    kinds = [e.kind for e in events]
    s = core.trial.summary()
    print(f"\n{env}: {s}")
    assert kinds.count("area_done") == 3, [e for e in events if e.kind != "progress"]
    assert "goal" in kinds and s["completed"] and s["collisions"] == 0
    assert not core.fallen and s["distance_m"] > 45
