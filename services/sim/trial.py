"""Trial bookkeeping: working-area dwell timers, goal, collisions, distance, summary.

Pure Python; times are simulation seconds. :meth:`Trial.update` is called once per
physics step with the robot's position and the set of obstacles it touches, and
returns the events that happened, each ``(kind, data)``:

- ``trial_started``  {env}
- ``area_entered``   {area, index}
- ``area_left``      {area, index, dwell_s}     (left before the dwell was complete)
- ``area_done``      {area, index, dwell_s, areas_done}
- ``collision``      {obstacle, hit, area, count, x, y}    (once per contact episode: a
  new episode with the same obstacle needs ``collision_debounce_s`` without contact
  *and* a move of more than ``collision_separation_m`` away from the last contact point,
  so a robot leaning and bouncing against a wall counts once). ``hit`` says what the
  obstacle is to the task (:func:`obstacle_roles`): ``target`` (a working area's own
  obstacle), ``behind_area`` (one within ``BEHIND_AREA_M`` of an area's centre on the
  side away from its target, where a blind back-out goes) or ``other``; ``area`` names
  the working area for the first two (else None)
- ``goal``           {completion_time_s}
- ``trial_summary``  see :meth:`Trial.summary` (also after :meth:`finish`, e.g. on a fall)
"""

from __future__ import annotations

import dataclasses
import math

from .envs import EnvSpec, Obstacle, WorkingArea

Event = tuple[str, dict]
# An obstacle this close to a working area's centre (m, footprint to centre), on the far
# side from the area's target, is "behind" the area. Both courses place one there 0.67-0.83
# m from the centre; the next nearest (the other wall or rack of the aisle) is 1.36 m away.
BEHIND_AREA_M = 1.2
HIT_KINDS = ("target", "behind_area", "other")


def _toward(obstacle: Obstacle, xy, step_m: float = 1e-3) -> tuple[float, float]:
    """Unit vector from ``xy`` toward the nearest point of ``obstacle``'s footprint (the
    negative gradient of its distance, by central differences); (0, 0) inside it."""
    x, y = float(xy[0]), float(xy[1])
    gx = obstacle.distance_m((x + step_m, y)) - obstacle.distance_m((x - step_m, y))
    gy = obstacle.distance_m((x, y + step_m)) - obstacle.distance_m((x, y - step_m))
    n = math.hypot(gx, gy)
    return (-gx / n, -gy / n) if n > 0 else (0.0, 0.0)


def obstacle_roles(
    areas: tuple[WorkingArea, ...] | list[WorkingArea],
    obstacles,
    behind_m: float = BEHIND_AREA_M,
) -> dict[str, tuple[str, str]]:
    """What each obstacle is to the task: ``{name: (hit, area)}`` with ``hit`` ``target``
    (the obstacle a working area is at) or ``behind_area`` (within ``behind_m`` of the
    area's centre, in the half-plane away from its target); obstacles not named are
    ``other``. A target wins over being behind another area."""
    by_name = {o.name: o for o in obstacles}
    roles: dict[str, tuple[str, str]] = {}
    for area in areas:
        target = by_name.get(area.obstacle)
        if target is None:
            continue
        front = _toward(target, area.center)
        for o in obstacles:
            if o.name == area.obstacle or o.distance_m(area.center) > behind_m:
                continue
            to_o = _toward(o, area.center)
            if to_o[0] * front[0] + to_o[1] * front[1] < 0 and o.name not in roles:
                roles[o.name] = ("behind_area", area.name)
    for area in areas:
        if area.obstacle in by_name:
            roles[area.obstacle] = ("target", area.name)
    return roles


@dataclasses.dataclass
class AreaProgress:
    inside: bool = False
    entered_at_s: float = 0.0
    done: bool = False
    done_at_s: float | None = None

    def dwell_s(self, now_s: float) -> float:
        return now_s - self.entered_at_s if self.inside and not self.done else 0.0


class Trial:
    """State of one trial in one environment."""

    def __init__(
        self,
        env: EnvSpec,
        collision_debounce_s: float = 0.5,
        max_duration_s: float = 900.0,
        collision_separation_m: float = 0.1,
        obstacles=(),
    ):
        if collision_debounce_s < 0 or collision_separation_m < 0:
            raise ValueError(
                "collision_debounce_s and collision_separation_m must be >= 0 "
                f"(got {collision_debounce_s}, {collision_separation_m})"
            )
        self.env = env
        self.collision_debounce_s = collision_debounce_s
        self.collision_separation_m = collision_separation_m
        self.max_duration_s = max_duration_s
        # obstacle footprints (``envs.extract_obstacles``): what a collision hit
        self.obstacle_roles = obstacle_roles(env.working_areas, obstacles)
        self.reset()

    def reset(self) -> None:
        self.running = False
        self.finished = False
        self.outcome = ""
        self.start_s = 0.0
        self.end_s = 0.0
        self.areas = [AreaProgress() for _ in self.env.working_areas]
        self.collisions = 0
        self.collisions_by_obstacle: dict[str, int] = {}
        self.collisions_by_hit: dict[str, int] = {}
        # obstacle -> (time, x, y of the last contact, moved away since)
        self._last_contact: dict[str, tuple[float, float, float, bool]] = {}
        self.distance_m = 0.0
        self._last_xy: tuple[float, float] | None = None
        self.last_update_s = 0.0

    def start(self, now_s: float, xy) -> list[Event]:
        self.reset()
        self.running = True
        self.start_s = self.last_update_s = now_s
        self._last_xy = (float(xy[0]), float(xy[1]))
        return [("trial_started", {"env": self.env.name, "t_s": now_s})]

    @property
    def areas_done(self) -> int:
        return sum(a.done for a in self.areas)

    def elapsed_s(self, now_s: float | None = None) -> float:
        if not (self.running or self.finished):
            return 0.0
        end = self.end_s if self.finished else (self.last_update_s if now_s is None else now_s)
        return end - self.start_s

    def update(self, now_s: float, xy, touching: set[str] | frozenset = frozenset()) -> list[Event]:
        if not self.running:
            return []
        self.last_update_s = now_s
        x, y = float(xy[0]), float(xy[1])
        if self._last_xy is not None:
            self.distance_m += math.hypot(x - self._last_xy[0], y - self._last_xy[1])
        self._last_xy = (x, y)
        events = self._collisions(now_s, (x, y), touching)
        events += self._dwell(now_s, (x, y))
        if self.areas_done == len(self.areas) and self.env.goal.contains((x, y)):
            events.append(("goal", {"completion_time_s": now_s - self.start_s}))
            events += self.finish(now_s, "goal")
        elif now_s - self.start_s >= self.max_duration_s:
            events += self.finish(now_s, "timeout")
        return events

    def _collisions(self, now_s: float, xy, touching) -> list[Event]:
        events = []
        for name, (t, lx, ly, away) in self._last_contact.items():
            if (
                name not in touching
                and not away
                and math.hypot(xy[0] - lx, xy[1] - ly) > self.collision_separation_m
            ):
                self._last_contact[name] = (t, lx, ly, True)
        for name in sorted(touching):
            last = self._last_contact.get(name)
            if last is None or (now_s - last[0] > self.collision_debounce_s and last[3]):
                self.collisions += 1
                self.collisions_by_obstacle[name] = self.collisions_by_obstacle.get(name, 0) + 1
                hit, area = self.obstacle_roles.get(name, ("other", None))
                self.collisions_by_hit[hit] = self.collisions_by_hit.get(hit, 0) + 1
                events.append(
                    (
                        "collision",
                        {
                            "obstacle": name,
                            "hit": hit,
                            "area": area,
                            "count": self.collisions,
                            "x": xy[0],
                            "y": xy[1],
                        },
                    )
                )
            self._last_contact[name] = (now_s, xy[0], xy[1], False)
        return events

    def _dwell(self, now_s: float, xy) -> list[Event]:
        events = []
        for i, (area, prog) in enumerate(zip(self.env.working_areas, self.areas, strict=True)):
            if prog.done:
                continue
            inside = area.contains(xy)
            if inside and not prog.inside:
                prog.inside, prog.entered_at_s = True, now_s
                events.append(("area_entered", {"area": area.name, "index": i}))
            elif not inside and prog.inside:
                events.append(
                    (
                        "area_left",
                        {"area": area.name, "index": i, "dwell_s": now_s - prog.entered_at_s},
                    )
                )
                prog.inside = False
            if prog.inside and now_s - prog.entered_at_s >= area.dwell_s:
                prog.done, prog.done_at_s = True, now_s
                events.append(
                    (
                        "area_done",
                        {
                            "area": area.name,
                            "index": i,
                            "dwell_s": now_s - prog.entered_at_s,
                            "areas_done": self.areas_done,
                        },
                    )
                )
        return events

    def finish(self, now_s: float, outcome: str) -> list[Event]:
        if not self.running:
            return []
        self.running, self.finished = False, True
        self.end_s, self.outcome = now_s, outcome
        return [("trial_summary", self.summary())]

    def summary(self) -> dict:
        """Metrics of the paper's Table I that the simulator can measure."""
        t = self.elapsed_s()
        return {
            "env": self.env.name,
            "outcome": self.outcome or ("running" if self.running else "not_started"),
            "completed": self.outcome == "goal",
            "completion_time_s": t,
            "collisions": self.collisions,
            "collisions_by_obstacle": dict(self.collisions_by_obstacle),
            "collisions_by_hit": dict(self.collisions_by_hit),
            "distance_m": self.distance_m,
            "average_speed_mps": self.distance_m / t if t > 0 else 0.0,
            "areas_done": self.areas_done,
            "areas_total": len(self.areas),
            "area_done_times_s": [
                None if a.done_at_s is None else a.done_at_s - self.start_s for a in self.areas
            ],
        }
