"""Environments as data: an MJCF world plus a small json5 task file.

A task file ``<name>.json5`` next to its MJCF (see ``envs/e1_hallway.json5``)::

    {
      name: "e1_hallway",
      mjcf: "e1_hallway.xml",            // relative to the task file
      start: { xy: [0, 0], yaw_deg: 0 },
      working_areas: [                    // visited in any order
        { name: "ws1", center: [5, 0.3], half_size: [0.35, 0.35], yaw_deg: 0,
          obstacle: "workstation_1", dwell_s: 15 },
      ],
      goal: { center: [18.6, 11], half_size: [1, 0.7] },
    }

MJCF conventions: the floor geom is named ``floor``; every other colliding geom is
part of an obstacle, named after its top-level body (or after the geom when it sits
directly in ``worldbody``). The robot is attached under the prefix ``robot/`` and the
working areas and the goal are added as flat, non-colliding markers in geom group 1.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import json5
import mujoco
import numpy as np

ENV_DIR = pathlib.Path(__file__).resolve().parent / "envs"
ROBOT_XML = pathlib.Path(__file__).resolve().parent / "assets" / "satyrr.xml"
ROBOT_PREFIX = "robot/"
AREA_RGBA = (0.15, 0.35, 0.95, 0.55)
GOAL_RGBA = (0.15, 0.85, 0.25, 0.55)
MARKER_HALF_HEIGHT_M = 0.001


@dataclasses.dataclass(frozen=True)
class Region:
    """An oriented rectangle on the floor."""

    name: str
    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw_deg: float = 0.0

    def contains(self, xy) -> bool:
        dx, dy = xy[0] - self.center[0], xy[1] - self.center[1]
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        return abs(lx) <= self.half_size[0] and abs(ly) <= self.half_size[1]


@dataclasses.dataclass(frozen=True)
class WorkingArea(Region):
    obstacle: str = ""
    dwell_s: float = 15.0


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    name: str
    mjcf_path: pathlib.Path
    start_xy: tuple[float, float]
    start_yaw_deg: float
    working_areas: tuple[WorkingArea, ...]
    goal: Region
    description: str = ""


def _pair(value, field: str) -> tuple[float, float]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ValueError(f"{field}: expected [x, y] (got {value!r})")
    return float(value[0]), float(value[1])


def _area(raw: dict, i: int) -> WorkingArea:
    f = f"working_areas[{i}]"
    dwell = float(raw.get("dwell_s", 15.0))
    if dwell <= 0:
        raise ValueError(f"{f}.dwell_s: must be > 0 (got {dwell})")
    half = _pair(raw.get("half_size"), f + ".half_size")
    if min(half) <= 0:
        raise ValueError(f"{f}.half_size: must be positive (got {half})")
    return WorkingArea(
        name=str(raw.get("name", f"area{i + 1}")),
        center=_pair(raw.get("center"), f + ".center"),
        half_size=half,
        yaw_deg=float(raw.get("yaw_deg", 0.0)),
        obstacle=str(raw.get("obstacle", "")),
        dwell_s=dwell,
    )


def resolve_env_path(env: str | pathlib.Path) -> pathlib.Path:
    """A task file path from a bare name (``e1_hallway``, ``e1``) or a path."""
    p = pathlib.Path(env)
    if p.suffix in (".json5", ".json") and p.exists():
        return p
    for cand in (ENV_DIR / f"{env}.json5", *sorted(ENV_DIR.glob(f"{env}_*.json5"))):
        if cand.exists():
            return cand
    known = sorted(q.stem for q in ENV_DIR.glob("*.json5"))
    raise ValueError(f"unknown environment {env!r} (known: {known})")


def load_env(env: str | pathlib.Path) -> EnvSpec:
    """Parse and validate a task file (see module docstring)."""
    path = resolve_env_path(env)
    raw = json5.loads(path.read_text())
    unknown = set(raw) - {"name", "mjcf", "start", "working_areas", "goal", "description"}
    if unknown:
        raise ValueError(f"{path.name}: unknown keys {sorted(unknown)}")
    mjcf = path.parent / str(raw.get("mjcf", path.stem + ".xml"))
    if not mjcf.exists():
        raise ValueError(f"{path.name}.mjcf: file not found ({mjcf})")
    start = raw.get("start", {})
    areas = tuple(_area(a, i) for i, a in enumerate(raw.get("working_areas", [])))
    if not areas:
        raise ValueError(f"{path.name}.working_areas: need at least one")
    goal_raw = raw.get("goal")
    if not isinstance(goal_raw, dict):
        raise ValueError(f"{path.name}.goal: missing")
    goal = Region(
        "goal",
        _pair(goal_raw.get("center"), "goal.center"),
        _pair(goal_raw.get("half_size"), "goal.half_size"),
        float(goal_raw.get("yaw_deg", 0.0)),
    )
    return EnvSpec(
        name=str(raw.get("name", path.stem)),
        mjcf_path=mjcf,
        start_xy=_pair(start.get("xy", [0.0, 0.0]), "start.xy"),
        start_yaw_deg=float(start.get("yaw_deg", 0.0)),
        working_areas=areas,
        goal=goal,
        description=str(raw.get("description", "")),
    )


def list_envs() -> list[str]:
    return sorted(p.stem for p in ENV_DIR.glob("*.json5"))


def _add_marker(spec: mujoco.MjSpec, region: Region, rgba, name: str) -> None:
    yaw = math.radians(region.yaw_deg)
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[region.center[0], region.center[1], MARKER_HALF_HEIGHT_M],
        quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
        size=[region.half_size[0], region.half_size[1], MARKER_HALF_HEIGHT_M],
        rgba=list(rgba),
        contype=0,
        conaffinity=0,
        group=1,
    )


def build_spec(env: EnvSpec, timestep_s: float) -> mujoco.MjSpec:
    """The environment's MJCF with the robot attached and the task markers added."""
    spec = mujoco.MjSpec.from_file(str(env.mjcf_path))
    spec.option.timestep = timestep_s
    robot = mujoco.MjSpec.from_file(str(ROBOT_XML))
    spec.attach(robot, prefix=ROBOT_PREFIX, frame=spec.worldbody.add_frame())
    for area in env.working_areas:
        _add_marker(spec, area, AREA_RGBA, f"marker/{area.name}")
    _add_marker(spec, env.goal, GOAL_RGBA, "marker/goal")
    return spec


def bare_floor_model(timestep_s: float) -> mujoco.MjModel:
    """The robot alone on an infinite floor, for linearisation."""
    spec = mujoco.MjSpec.from_string(
        '<mujoco><worldbody><geom name="floor" type="plane" size="0 0 1"/></worldbody></mujoco>'
    )
    spec.option.timestep = timestep_s
    spec.attach(
        mujoco.MjSpec.from_file(str(ROBOT_XML)),
        prefix=ROBOT_PREFIX,
        frame=spec.worldbody.add_frame(),
    )
    return spec.compile()


@dataclasses.dataclass(frozen=True)
class Obstacle:
    """An obstacle's footprint as oriented boxes/discs (world xy, metres)."""

    name: str
    index: int
    boxes: tuple[tuple[float, float, float, float, float], ...]  # cx, cy, hx, hy, yaw_rad
    discs: tuple[tuple[float, float, float], ...]  # cx, cy, radius
    height_m: float
    rgba: tuple[float, float, float, float]

    def distance_m(self, xy) -> float:
        """Distance in the floor plane from ``xy`` to the footprint (0 inside)."""
        best = math.inf
        for cx, cy, hx, hy, yaw in self.boxes:
            dx, dy = xy[0] - cx, xy[1] - cy
            c, s = math.cos(yaw), math.sin(yaw)
            lx, ly = abs(c * dx + s * dy) - hx, abs(-s * dx + c * dy) - hy
            best = min(best, math.hypot(max(lx, 0.0), max(ly, 0.0)))
        for cx, cy, r in self.discs:
            best = min(best, max(math.hypot(xy[0] - cx, xy[1] - cy) - r, 0.0))
        return best

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "boxes": [list(b) for b in self.boxes],
            "discs": [list(d) for d in self.discs],
            "height_m": self.height_m,
            "rgba": list(self.rgba),
        }


def _top_body(model: mujoco.MjModel, body: int) -> int:
    while model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return body


def classify_geoms(model: mujoco.MjModel):
    """Per-geom labels: ``robot`` mask, ``floor`` id and obstacle index (-1 = none)."""
    robot_root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX + "chassis")
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if floor < 0:
        raise ValueError("environment MJCF needs a geom named 'floor'")
    is_robot = np.zeros(model.ngeom, bool)
    obstacle_of = np.full(model.ngeom, -1, np.int32)
    names: list[str] = []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        top = _top_body(model, body) if body else 0
        if top == robot_root:
            is_robot[g] = True
            continue
        if g == floor or (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0):
            continue
        name = model.body(top).name if top else (model.geom(g).name or f"geom_{g}")
        if name not in names:
            names.append(name)
        obstacle_of[g] = names.index(name)
    return is_robot, floor, obstacle_of, names


def extract_obstacles(model: mujoco.MjModel, data: mujoco.MjData) -> list[Obstacle]:
    """Footprints of all obstacles from the compiled model (after ``mj_forward``)."""
    _, _, obstacle_of, names = classify_geoms(model)
    boxes: list[list[tuple[float, float, float, float, float]]] = [[] for _ in names]
    discs: list[list[tuple[float, float, float]]] = [[] for _ in names]
    top = [0.0] * len(names)
    rgba = [(0.5, 0.5, 0.5, 1.0)] * len(names)
    for g in np.flatnonzero(obstacle_of >= 0):
        k = int(obstacle_of[g])
        pos, rot, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        gtype = model.geom_type[g]
        if gtype == mujoco.mjtGeom.mjGEOM_BOX:
            yaw = math.atan2(rot[1, 0], rot[0, 0])
            boxes[k].append((float(pos[0]), float(pos[1]), float(size[0]), float(size[1]), yaw))
            half_h = float(size[2])
        elif gtype in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
            discs[k].append((float(pos[0]), float(pos[1]), float(size[0])))
            half_h = float(size[1]) + (
                float(size[0]) if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
            )
        else:
            r = float(model.geom_rbound[g])
            discs[k].append((float(pos[0]), float(pos[1]), r))
            half_h = r
        top[k] = max(top[k], float(pos[2]) + half_h)
        mat = model.geom_matid[g]
        c = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
        rgba[k] = (float(c[0]), float(c[1]), float(c[2]), float(c[3]))
    return [
        Obstacle(n, i, tuple(boxes[i]), tuple(discs[i]), top[i], rgba[i])
        for i, n in enumerate(names)
    ]
