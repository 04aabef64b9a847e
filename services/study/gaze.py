"""Where the simulated operator looks on its screen: a seeded scan path of fixations,
saccades and blinks, as an eye tracker would report it.

Pure Python and numpy, no clocks. The operator's screen shows the robot's camera
image, so gaze is a point on that image, in the eye tracker's convention
(``services.eyetracker.core``: Pupil's ``norm_pos``, x, y in [0, 1], origin at
the bottom-left). What it looks at comes from the operator's task
(:meth:`SimulatedOperator.attended_obstacles`): the obstacle of the working area
it approaches, works at or backs out of; the obstacles it steers around; the path
ahead on the floor; now and then another obstacle in view (scanning).

The timeline is a sequence of fixations, each on a world point (so the eye stays
on the object while the camera moves, as the vestibulo-ocular reflex and smooth
pursuit keep it), joined by saccades whose duration follows the main sequence
(21 ms + 2.2 ms per degree). Blinks come as a Poisson process independent of the
fixations; during a blink the tracker reports nothing. Every duration is drawn
from the subject's traits (:data:`GAZE_TRAIT_RANGES`, with their sources), and
one random stream drawn from the trial seed, so the same seed and the same calls
give the same scan path.

What it is not: a model of visual search or of what catches the eye (that is what
the saliency model is for); the targets follow the task, which is the premise of
the gaze-driven condition.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from services.eyetracker.core import GazeSample
from services.study.traits import draw, trait, trait_ranges

SACCADE_BASE_S = 0.021  # main sequence: duration ~ 21 ms + 2.2 ms per degree
SACCADE_PER_DEG_S = 0.0022  # (Carpenter 1988); 30-120 ms for the amplitudes on a screen
MIN_FIXATION_S = 0.10  # the shortest fixation drawn (gamma, shape 4, floored)
FIXATION_SHAPE = 4.0
TRACKER_RATE_HZ = 120.0  # Pupil Core's gaze rate
CONFIDENCE = 0.95  # a tracked pupil


# Per-subject traits (docs/study.md): the default, the range each is drawn from
# (uniform) and the source of that range.
@dataclass(frozen=True)
class GazeModelParams:
    """The eyes of a simulated subject (the eye tracker's own parameters are
    ``services.eyetracker.core.GazeParams``)."""

    fixation_mean_s: float = trait(
        0.30,
        0.25,
        0.40,
        "mean fixation in scene viewing ~0.3 s (Rayner 1998; "
        "Nuthmann 2017); a fixation lasts at least ~0.2 s "
        "(Salthouse & Ellis 1980)",
    )
    blink_rate_per_min: float = trait(
        12.0,
        5.0,
        18.0,
        "spontaneous blink rate 8-21/min in primary gaze, "
        "1.4-14.4/min reading (Doughty 2001); 17/min at rest,"
        " 4.5/min reading (Bentivoglio et al. 1997)",
    )
    blink_mean_s: float = trait(
        0.15,
        0.10,
        0.30,
        "a blink lasts 100-400 ms, most 100-150 ms "
        "(trackers count 80-900 ms as blinks: Ehinger et al. "
        "2019)",
    )
    path_share: float = trait(
        0.35,
        0.25,
        0.45,
        "model: of the fixations not on the attended obstacle, the share on the path ahead",
    )
    task_share: float = trait(
        0.70, 0.55, 0.80, "model: share of fixations on the attended obstacle when there is one"
    )
    path_ahead_m: float = trait(
        2.0,
        1.5,
        3.0,
        "model: look-ahead fixations 1-2 s ahead when driving "
        "or walking (Land & Horwood 1995; Land 2006)",
    )
    gaze_noise_deg: float = trait(
        0.6, 0.3, 1.0, "fixation offset and tracker error; Pupil Core's accuracy ~0.6 deg"
    )

    @classmethod
    def from_seed(cls, seed: int, study_seed: int | None = None) -> "GazeModelParams":
        """The eyes of simulated subject ``seed`` (a stream apart from its other traits)."""
        key = [int(seed), 7412] if study_seed is None else [int(seed), 7412, int(study_seed)]
        return draw(cls, np.random.default_rng(key))

    def to_dict(self) -> dict:
        return asdict(self)


GAZE_TRAIT_RANGES = trait_ranges(GazeModelParams)  # {trait: ((lo, hi), source)}


@dataclass(frozen=True)
class Camera:
    """What the screen shows: the frame's size, intrinsics and camera pose (optical);
    with the frame's depth, which surfaces are in sight (what the operator sees)."""

    width: int
    height: int
    K: tuple
    T_world_camera: np.ndarray
    depth: np.ndarray | None = None

    def shows(self, p_world, tolerance_m: float = 0.12) -> bool:
        """The point is on the screen and not hidden (the depth there reaches it)."""
        xy = self.project(p_world)
        if xy is None:
            return False
        if self.depth is None:
            return True
        T = self.T_world_camera
        z = float((T[:3, :3].T @ (np.asarray(p_world, float) - T[:3, 3]))[2])
        c = min(int(xy[0] * self.width), self.width - 1)
        r = min(int((1.0 - xy[1]) * self.height), self.height - 1)
        d = float(self.depth[r, c])
        return d > 0 and abs(d - z) < tolerance_m

    def project(self, p_world) -> tuple[float, float] | None:
        """norm_pos of a world point, or None behind the camera / off the image."""
        T = self.T_world_camera
        pc = T[:3, :3].T @ (np.asarray(p_world, float) - T[:3, 3])
        if pc[2] < 0.2:
            return None
        fx, fy, cx, cy = self.K
        u, v = fx * pc[0] / pc[2] + cx, fy * pc[1] / pc[2] + cy
        x, y = (u + 0.5) / self.width, 1.0 - (v + 0.5) / self.height
        return (x, y) if 0.0 <= x <= 1.0 and 0.0 <= y <= 1.0 else None

    def ray_deg(self, a, b) -> float:
        """Angle between the rays through two norm_pos points (degrees)."""
        fx, fy, cx, cy = self.K

        def ray(p):
            u, v = p[0] * self.width - 0.5, (1.0 - p[1]) * self.height - 0.5
            r = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
            return r / np.linalg.norm(r)

        return math.degrees(math.acos(min(1.0, float(ray(a) @ ray(b)))))


@dataclass
class Fixation:
    start_s: float
    end_s: float
    target: str  # "obstacle:<name>", "path", "scan:<name>", "centre"
    obstacle: int  # obstacle index, -1 for the path or the screen centre
    point: np.ndarray  # world point fixated
    offset: tuple[float, float]  # norm_pos error of this fixation (noise)
    saccade_s: float = 0.0  # the saccade that leads into it (part of [start, start + s))
    from_xy: tuple[float, float] | None = None


class GazeModel:
    """The scan path of one operator in one trial. Call :meth:`sample` with increasing
    times; it advances the timeline, choosing each new fixation with the camera and the
    operator's state at that moment."""

    def __init__(
        self, operator, params: GazeModelParams, seed: int, rate_hz: float = TRACKER_RATE_HZ
    ):
        self.op, self.p, self.rate_hz = operator, params, float(rate_hz)
        self.rng = np.random.default_rng([int(seed), 4711])
        pts = [o.points() for o in operator.task.obstacles]
        self._pts = pts
        self._heights = [o.height_m for o in operator.task.obstacles]
        self.fix: Fixation | None = None
        self.next_blink_s = self._blink_gap()
        self.blink = (math.inf, math.inf)  # current / next blink [start, end)
        self.log: list[Fixation] = []
        self.keep_log = False
        self.counts = {
            "fixations": 0,
            "obstacle": 0,
            "path": 0,
            "scan": 0,
            "centre": 0,
            "blinks": 0,
        }
        self._t = -math.inf

    @property
    def current(self) -> Fixation:
        """The fixation now (there is one from the first sample on)."""
        if self.fix is None:
            raise RuntimeError("no fixation before the first sample")
        return self.fix

    # -- timeline
    def _blink_gap(self) -> float:
        return float(self.rng.exponential(60.0 / self.p.blink_rate_per_min))

    def _fixation_s(self) -> float:
        scale = self.p.fixation_mean_s / FIXATION_SHAPE
        return max(MIN_FIXATION_S, float(self.rng.gamma(FIXATION_SHAPE, scale)))

    def blinking(self, t_s: float) -> bool:
        return self.blink[0] <= t_s < self.blink[1]

    def _advance(self, t_s: float, cam: Camera) -> None:
        if t_s < self._t:
            raise ValueError(f"gaze time went back ({t_s} < {self._t}); make a new model")
        if self.fix is None:
            self.next_blink_s += t_s
            self._new_fixation(t_s, cam, None)
        while self.current.end_s <= t_s:
            prev = self._xy(self.current, cam) or (0.5, 0.5)
            self._new_fixation(self.current.end_s, cam, prev)
        if self.current.start_s < t_s and self._xy(self.current, cam) is None:
            # what it looked at has left the screen (the robot turned): look elsewhere now,
            # from the screen's edge where the point left it
            self._new_fixation(t_s, cam, self._edge_xy(self.current, cam))
        while self.next_blink_s <= t_s:
            dur = max(0.05, float(self.rng.normal(self.p.blink_mean_s, 0.25 * self.p.blink_mean_s)))
            self.blink = (self.next_blink_s, self.next_blink_s + dur)
            self.counts["blinks"] += 1
            self.next_blink_s = self.blink[1] + self._blink_gap()
        self._t = t_s

    def _new_fixation(self, t0: float, cam: Camera, from_xy) -> None:
        target, k, point = self._choose(cam)
        sd = self.p.gaze_noise_deg * cam.K[1] / cam.height / 57.2958  # deg -> norm units
        off = (
            float(self.rng.normal(0, sd)) * cam.height / cam.width,
            float(self.rng.normal(0, sd)),
        )
        fix = Fixation(t0, 0.0, target, k, point, off, from_xy=from_xy)
        to_xy = self._xy(fix, cam)
        if from_xy is not None and to_xy is not None:
            fix.saccade_s = SACCADE_BASE_S + SACCADE_PER_DEG_S * cam.ray_deg(from_xy, to_xy)
        fix.end_s = t0 + fix.saccade_s + self._fixation_s()
        self.fix = fix
        self.counts["fixations"] += 1
        self.counts[target.split(":")[0]] += 1
        if self.keep_log:
            self.log.append(fix)

    # -- what to look at
    def _choose(self, cam: Camera):
        """(label, obstacle index, world point) of the next fixation: with an obstacle
        to attend, that obstacle (``task_share``); otherwise the path ahead
        (``path_share``) or another obstacle in view; the path, then the screen's
        centre, when nothing else shows."""
        attended = [k for k in self.op.attended_obstacles() if k >= 0]
        if attended and self.rng.random() < self.p.task_share:
            k = attended[int(self.rng.integers(len(attended)))]
            p = self._obstacle_point(k, cam)
            if p is not None:
                return f"obstacle:{self.op.task.obstacles[k].name}", k, p
        if self.rng.random() >= self.p.path_share:
            k = self._scan_obstacle(cam)
            p = None if k is None else self._obstacle_point(k, cam)
            if p is not None:
                return f"scan:{self.op.task.obstacles[k].name}", k, p
        p = self._path_point(cam)
        if p is not None:
            return "path", -1, p
        return "centre", -1, self._centre_point(cam)

    def _camera_xy(self, cam: Camera) -> np.ndarray:
        return cam.T_world_camera[:2, 3]

    def _obstacle_point(self, k: int, cam: Camera):
        """A point of the obstacle that shows on the screen: one of its outline points
        nearest the camera, at a random height, that is in sight (a desk's top, not the
        empty space under it)."""
        pts = self._pts[k]
        if not len(pts):
            return None
        c = self._camera_xy(cam)
        d = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])
        order = np.argsort(d)[:16]
        h = min(self._heights[k], 1.6)
        for j in self.rng.choice(order, size=24):
            z = float(self.rng.uniform(0.1, 0.95)) * h
            p = np.array([pts[j, 0], pts[j, 1], z])
            if cam.shows(p):
                return p
        return None

    def _path_point(self, cam: Camera):
        """The floor on the route ``path_ahead_m`` ahead of the robot (or its target)."""
        op = self.op
        c = self._camera_xy(cam)
        target = op._target()
        s = op.route.project(c)
        ahead = self.p.path_ahead_m * float(self.rng.uniform(0.8, 1.2))
        p2 = op.route.at(s + ahead) if math.hypot(*(target - c)) > ahead else target
        for z in (0.0, 0.3):  # the floor, or just above it when that is off-screen
            p = np.array([p2[0], p2[1], z])
            if cam.project(p) is not None:
                return p
        return None

    def _scan_obstacle(self, cam: Camera):
        """Another obstacle on the screen, the nearer the likelier."""
        c = self._camera_xy(cam)
        ks, w = [], []
        for k, pts in enumerate(self._pts):
            if not len(pts):
                continue
            d = float(np.min(np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])))
            if d < self.op.p.view_range_m and any(
                cam.project((x, y, 0.5 * min(self._heights[k], 1.6))) is not None
                for x, y in pts[np.argsort(np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]))[:3]]
            ):
                ks.append(k)
                w.append(1.0 / max(d, 0.3))
        if not ks:
            return None
        share = np.asarray(w) / sum(w)
        return ks[int(self.rng.choice(len(ks), p=share))]

    @staticmethod
    def _centre_point(cam: Camera) -> np.ndarray:
        T = cam.T_world_camera
        return T[:3, 3] + 3.0 * T[:3, 2]  # 3 m along the optical axis

    # -- samples
    @staticmethod
    def _edge_xy(fix: Fixation, cam: Camera) -> tuple[float, float]:
        """Where a point that left the image was last headed: clipped onto the screen."""
        T = cam.T_world_camera
        pc = T[:3, :3].T @ (np.asarray(fix.point, float) - T[:3, 3])
        if pc[2] <= 1e-6:
            return (0.5, 0.5)
        fx, fy, cx, cy = cam.K
        x = (fx * pc[0] / pc[2] + cx + 0.5) / cam.width
        y = 1.0 - (fy * pc[1] / pc[2] + cy + 0.5) / cam.height
        return (min(max(x, 0.0), 1.0), min(max(y, 0.0), 1.0))

    def _xy(self, fix: Fixation, cam: Camera):
        p = cam.project(fix.point)
        if p is None:
            return None
        return (min(max(p[0] + fix.offset[0], 0.0), 1.0), min(max(p[1] + fix.offset[1], 0.0), 1.0))

    def position(self, t_s: float, cam: Camera) -> tuple[float, float] | None:
        """The eye's point on the screen at ``t_s`` (during a saccade, on its way);
        None when it looks off the screen (nothing it could fixate shows)."""
        self._advance(t_s, cam)
        fix = self.current
        to_xy = self._xy(fix, cam)
        if to_xy is None or fix.from_xy is None or t_s >= fix.start_s + fix.saccade_s:
            return to_xy
        a = (t_s - fix.start_s) / max(fix.saccade_s, 1e-9)
        return (
            fix.from_xy[0] + a * (to_xy[0] - fix.from_xy[0]),
            fix.from_xy[1] + a * (to_xy[1] - fix.from_xy[1]),
        )

    def sample(self, t_s: float, cam: Camera) -> GazeSample | None:
        """What the tracker reports at ``t_s``: None during a blink (nothing is sent);
        gaze off the screen is sent with ``on_surface`` false."""
        xy = self.position(t_s, cam)
        if self.blinking(t_s):
            return None
        if xy is None:
            return GazeSample(t_s=t_s, x=-1.0, y=-1.0, confidence=CONFIDENCE, on_surface=False)
        return GazeSample(t_s=t_s, x=xy[0], y=xy[1], confidence=CONFIDENCE)

    def latest(self, t_s: float, cam: Camera) -> GazeSample | None:
        """The newest sample a tracker streaming at ``rate_hz`` has delivered by ``t_s``:
        during a blink, the last one before it (the eye-tracker core's timeout decides
        whether it is still usable). The lockstep study's gaze source."""
        t_grid = math.floor(t_s * self.rate_hz + 1e-6) / self.rate_hz
        s = self.sample(t_s, cam)
        if s is not None:
            return GazeSample(
                t_s=t_grid, x=s.x, y=s.y, confidence=s.confidence, on_surface=s.on_surface
            )
        before = math.ceil(self.blink[0] * self.rate_hz - 1e-6) / self.rate_hz - 1.0 / self.rate_hz
        xy = self._xy(self.current, cam)
        if xy is None:
            return GazeSample(t_s=before, x=-1.0, y=-1.0, confidence=CONFIDENCE, on_surface=False)
        return GazeSample(t_s=before, x=xy[0], y=xy[1], confidence=CONFIDENCE)
