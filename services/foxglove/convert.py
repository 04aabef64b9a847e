"""AME messages -> Foxglove well-known schemas. The one conversion module.

Used by the live bridge (``ame foxglove``), by ``ame record --foxglove`` and by
``ame export``, so a live view and a recording show the same channels built the same
way. It builds ``foxglove.messages`` objects (the SDK's typed schemas) and plain dicts for
the JSON plot channels; it does no I/O. The geometry is in core.py.

Topics (the robot id is not in them, so one layout fits every robot):

==========================  =======================  ==================================
topic                       schema                   from
==========================  =======================  ==================================
/camera/image               CompressedImage (jpeg)   camera/rgbd ``rgb``
                            or RawImage (rgb8)
/camera/depth               RawImage (32FC1, metres) camera/rgbd ``depth``
/camera/calibration         CameraCalibration        camera/rgbd ``K``, size
/saliency                   RawImage (32FC1, 0..1)   saliency
/saliency/heat              RawImage (rgba8)         saliency as a heat image the size of
                                                     its frame, alpha = s: the Image
                                                     panel's overlay on /camera/image
/saliency/overlay           CompressedImage (jpeg)   saliency blended over its own frame
                                                     (for viewers without overlays)
/map/occupancy              Grid (int8 occupancy)    map/occupancy
/map/attentiveness          Grid (float32 m)         map/attentiveness
/tf                         FrameTransforms          odom: world -> base_link;
                                                     camera/rgbd: base_link -> camera
                                                     (the frame's own pose, else the
                                                     mapper's base_T_camera)
/haptics/force              SceneUpdate (arrows)     haptics/force (rendered and GPF)
/haptics/stats              JSON                     haptics/force + m under the robot
/sim/events                 Log                      sim/events
/camera/annotations         ImageAnnotations         live only: "camera quiet" written on
                                                     the last picture while no frame comes
==========================  =======================  ==================================

Every Foxglove timestamp is the message's log time (when it reached the bridge or the
recorder): one clock for every channel, so the 3-D panel can join transforms, maps and
images even though the sim stamps in sim time and the haptics in wall time. The AME
``stamp`` and ``seq`` stay visible in the JSON channels.
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from foxglove import messages as fm

from common.geometry import camera_mount, yaw_quaternion
from common.schema import (
    AttentivenessMap,
    HapticForce,
    Message,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SaliencyMap,
    SimEvent,
)
from services.foxglove import core

WORLD, BASE, CAMERA = "world", "base_link", "camera"

T_IMAGE = "/camera/image"
T_DEPTH = "/camera/depth"
T_CALIB = "/camera/calibration"
T_SALIENCY = "/saliency"
T_HEAT = "/saliency/heat"
T_OVERLAY = "/saliency/overlay"
T_OCCUPANCY = "/map/occupancy"
T_ATTENTIVENESS = "/map/attentiveness"
T_TF = "/tf"
T_FORCE = "/haptics/force"
T_STATS = "/haptics/stats"
T_EVENTS = "/sim/events"
T_NOTICE = "/camera/annotations"
T_HEALTH = "/ame/health"

GRID_Z_M = {T_OCCUPANCY: 0.0, T_ATTENTIVENESS: 0.01}  # m just above occupancy: no z-fight
ARROW_Z_M = 0.3  # arrows drawn above the chassis
MODE_CODES = {"lh": 0, "gpf": 1, "amgpf": 2}
MODE_COLOURS = {
    "amgpf": (1.0, 0.55, 0.0, 1.0),
    "gpf": (0.2, 0.5, 1.0, 1.0),
    "lh": (0.6, 0.6, 0.6, 1.0),
}
GPF_COLOUR = (1.0, 1.0, 1.0, 0.45)
EVENT_WARNINGS = ("collision",)
MAX_LOG_CHARS = 2000

_num_or_null = {"type": ["number", "null"]}
STATS_SCHEMA = {
    "type": "object",
    "title": "ame.HapticStats",
    "properties": {
        "stamp_s": {"type": "number"},
        "seq": {"type": "integer"},
        "mode": {"type": "string"},
        "mode_code": {"type": "integer"},
        "status": {"type": "string"},
        "status_ok": {"type": "integer"},
        "force_n": {"type": "number"},
        "force_x_n": {"type": "number"},
        "force_y_n": {"type": "number"},
        "force_gpf_n": _num_or_null,
        "force_gpf_x_n": _num_or_null,
        "force_gpf_y_n": _num_or_null,
        "force_ratio": _num_or_null,
        "m": _num_or_null,
        "attentiveness_ok": {"type": "boolean"},
        "n_obstacles": {"type": "integer"},
    },
}
HEALTH_SCHEMA = {
    "type": "object",
    "title": "ame.BridgeHealth",
    "properties": {
        "streams": {"type": "object"},
        "services": {"type": "array", "items": {"type": "string"}},
    },
}
JSON_SCHEMAS = {T_STATS: STATS_SCHEMA, T_HEALTH: HEALTH_SCHEMA}


@dataclass(frozen=True)
class ConvertParams:
    camera_format: str = "jpeg"  # jpeg | raw
    jpeg_quality: int = 80
    overlay_alpha: float = 0.5
    arrow_m_per_n: float = 0.1
    odom_match_s: float = 0.05  # camera pose: odometry this close in stamp, else newest

    @classmethod
    def from_config(cls, cfg) -> "ConvertParams":
        return cls(
            camera_format=cfg.camera_format,
            jpeg_quality=cfg.jpeg_quality,
            overlay_alpha=cfg.overlay_alpha,
            arrow_m_per_n=cfg.arrow_m_per_n,
        )


# --------------------------------------------------------------------------- small builders


def timestamp(log_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=int(log_ns // 1_000_000_000), nsec=int(log_ns % 1_000_000_000))


def _vec3(x, y, z) -> fm.Vector3:
    return fm.Vector3(x=float(x), y=float(y), z=float(z))


def _quat(q_wxyz) -> fm.Quaternion:
    w, x, y, z = q_wxyz
    return fm.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _colour(rgba) -> fm.Color:
    r, g, b, a = rgba
    return fm.Color(r=r, g=g, b=b, a=a)


def _transform(ts, parent, child, t4: np.ndarray) -> fm.FrameTransform:
    return fm.FrameTransform(
        timestamp=ts,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=_vec3(*t4[:3, 3]),
        rotation=_quat(core.matrix_to_quat_wxyz(t4[:3, :3])),
    )


def raw_image(ts, frame_id: str, a: np.ndarray, encoding: str) -> fm.RawImage:
    a = np.ascontiguousarray(a)
    h, w = a.shape[:2]
    return fm.RawImage(
        timestamp=ts,
        frame_id=frame_id,
        width=w,
        height=h,
        encoding=encoding,
        step=int(a.strides[0]),
        data=a.tobytes(),
    )


def jpeg_image(ts, frame_id: str, rgb: np.ndarray, quality: int) -> fm.CompressedImage:
    return fm.CompressedImage(
        timestamp=ts, frame_id=frame_id, format="jpeg", data=core.encode_jpeg(rgb, quality)
    )


def grid(ts, msg: OccupancyGrid | AttentivenessMap, z_m: float) -> fm.Grid:
    """A grid in the world frame: cell (0, 0)'s corner at ``origin``, columns along x."""
    if isinstance(msg, OccupancyGrid):
        data = np.ascontiguousarray(msg.data, dtype=np.int8)
        fld = fm.PackedElementField(
            name="occupancy", offset=0, type=fm.PackedElementFieldNumericType.Int8
        )
    else:
        data = np.ascontiguousarray(msg.data, dtype="<f4")
        fld = fm.PackedElementField(
            name="m", offset=0, type=fm.PackedElementFieldNumericType.Float32
        )
    _, w = data.shape
    ox, oy = msg.origin
    return fm.Grid(
        timestamp=ts,
        frame_id=WORLD,
        pose=fm.Pose(position=_vec3(ox, oy, z_m), orientation=_quat((1, 0, 0, 0))),
        column_count=w,
        cell_size=fm.Vector2(x=msg.resolution_m, y=msg.resolution_m),
        row_stride=w * data.itemsize,
        cell_stride=data.itemsize,
        fields=[fld],
        data=data.tobytes(),
    )


def calibration(ts, frame: RgbdFrame) -> fm.CameraCalibration:
    fx, fy, cx, cy = frame.K
    return fm.CameraCalibration(
        timestamp=ts,
        frame_id=CAMERA,
        width=frame.width,
        height=frame.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _arrow(length_m: float, yaw: float, rgba) -> fm.ArrowPrimitive:
    return fm.ArrowPrimitive(
        pose=fm.Pose(position=_vec3(0.0, 0.0, ARROW_Z_M), orientation=_quat(yaw_quaternion(yaw))),
        shaft_length=0.75 * length_m,
        head_length=0.25 * length_m,
        shaft_diameter=0.03,
        head_diameter=0.08,
        color=_colour(rgba),
    )


def _entity(ts, ident: str, arrow, meta: dict) -> fm.SceneEntity:
    return fm.SceneEntity(
        timestamp=ts,
        frame_id=BASE,
        id=ident,
        frame_locked=True,
        arrows=[arrow] if arrow is not None else [],
        metadata=[fm.KeyValuePair(key=k, value=str(v)) for k, v in meta.items()],
    )


def forces_cleared() -> fm.SceneUpdate:
    """Removes both force arrows (the haptics went quiet: no frozen arrow)."""
    return fm.SceneUpdate(
        deletions=[
            fm.SceneEntityDeletion(type=fm.SceneEntityDeletionType.MatchingId, id=i)
            for i in ("force", "force_gpf")
        ]
    )


def camera_notice(ts, text: str | None) -> fm.ImageAnnotations:
    """A notice written on the camera picture (None: clear it)."""
    if text is None:
        return fm.ImageAnnotations(timestamp=ts)
    return fm.ImageAnnotations(
        timestamp=ts,
        texts=[
            fm.TextAnnotation(
                timestamp=ts,
                position=fm.Point2(x=8.0, y=24.0),
                text=text,
                font_size=18.0,
                text_color=_colour((1.0, 1.0, 1.0, 1.0)),
                background_color=_colour((0.8, 0.0, 0.0, 0.8)),
            )
        ],
    )


def log_text(event: SimEvent) -> str:
    text = event.kind + " " + json.dumps(event.data, default=str, separators=(",", ":"))
    return text if len(text) <= MAX_LOG_CHARS else text[: MAX_LOG_CHARS - 3] + "..."


def _same_frame(f: RgbdFrame, s: SaliencyMap) -> bool:
    """A saliency map carries its frame's seq and stamp (services/saliency)."""
    return f.seq == s.seq and abs(f.stamp - s.stamp) <= 1e-6


def _mag(v) -> float:
    return math.hypot(float(v[0]), float(v[1]))


# --------------------------------------------------------------------------- the converter


class Converter:
    """Turns AME messages into ``(topic, foxglove message or dict)`` pairs.

    ``observe`` keeps the state other conversions need (odometry history for the camera's
    place on the robot and for m under the robot, the newest attentiveness map, recent
    frames to pair a saliency map with its own frame); call it for every message, also
    those a rate bound will not send. ``convert`` builds the outputs for one message; its
    ``wanted(topic)`` skips work for topics nobody watches. Thread-safe.
    """

    def __init__(
        self,
        opts: ConvertParams | None = None,
        odom_keep: int = 512,
        frames_keep: int = 16,
        saliency_hold: int = 4,
    ):
        self.opts = opts or ConvertParams()
        self._lock = threading.Lock()
        self._odom: deque = deque(maxlen=odom_keep)  # (stamp, T_world_base)
        self._frames: deque = deque(maxlen=frames_keep)  # RgbdFrame by arrival
        self._attn: AttentivenessMap | None = None
        # saliency maps that came before their frame: (map, ts, wanted), oldest first
        self._held: deque = deque()
        self._hold_max = int(saliency_hold)
        self._joined: list[tuple[SaliencyMap, fm.Timestamp, Callable]] = []  # frame came
        self.unpaired = 0  # saliency maps whose frame never came (no heat, no overlay)
        self._mount: np.ndarray | None = None  # base_T_camera, the mapper's

    def set_camera_mount(self, base_T_camera) -> None:
        """The camera's place on the robot for frames that carry no pose of their own
        (16 numbers or a 4x4; None forgets it). ``ValueError`` for a non-rigid one."""
        mount = None if base_T_camera is None else camera_mount(base_T_camera)
        with self._lock:
            self._mount = mount

    @property
    def camera_mount(self) -> np.ndarray | None:
        with self._lock:
            return self._mount

    # -- state
    def observe(self, msg: Message) -> None:
        if isinstance(msg, Odometry):
            t = core.pose_matrix(msg.position, msg.orientation)
            with self._lock:
                self._odom.append((msg.stamp, t))
        elif isinstance(msg, RgbdFrame):
            with self._lock:
                self._frames.append(msg)
                self._release_held(msg)
        elif isinstance(msg, AttentivenessMap):
            with self._lock:
                self._attn = msg

    def _base_pose(self, stamp: float | None):
        """T_world_base nearest ``stamp`` (within odom_match_s), else the newest; or None."""
        with self._lock:
            if not self._odom:
                return None
            if stamp is not None:
                best = min(self._odom, key=lambda o: abs(o[0] - stamp))
                if abs(best[0] - stamp) <= self.opts.odom_match_s:
                    return best[1]
            return self._odom[-1][1]

    def _frame_for(self, s: SaliencyMap):
        with self._lock:
            for f in reversed(self._frames):
                if _same_frame(f, s):
                    return f
        return None

    def _hold(self, s: SaliencyMap, ts, wanted) -> None:
        """Keep a saliency map that came before its frame (at most ``saliency_hold``)."""
        with self._lock:
            for f in reversed(self._frames):  # the frame came meanwhile (another thread)
                if _same_frame(f, s):
                    self._joined.append((s, ts, wanted))
                    return
            self._held.append((s, ts, wanted))
            while len(self._held) > self._hold_max:
                self._held.popleft()
                self.unpaired += 1

    def _release_held(self, f: RgbdFrame) -> None:
        """A frame came: its held saliency map is due; ones for older frames never will be."""
        keep: deque = deque()
        for item in self._held:
            s = item[0]
            if _same_frame(f, s):
                self._joined.append(item)
            elif s.stamp < f.stamp:  # a newer frame went by: that map's frame was lost
                self.unpaired += 1
            else:
                keep.append(item)
        self._held = keep

    def has_joined(self) -> bool:
        with self._lock:
            return bool(self._joined)

    def take_joined(self) -> list[tuple[str, object, int]]:
        """``(topic, message, log_ns)`` of the heat and overlay of every saliency map whose
        frame came after it; their log time is the saliency map's own."""
        with self._lock:
            joined, self._joined = self._joined, []
        out: list[tuple[str, object, int]] = []
        for s, ts, wanted in joined:
            log_ns = ts.sec * 1_000_000_000 + ts.nsec
            frame = self._frame_for(s)
            if frame is not None:
                out.extend((t, m, log_ns) for t, m in self._heat(s, frame, ts, wanted))
        return out

    def m_under_robot(self) -> float | None:
        """The attentiveness m in the cell under the newest robot position, if known."""
        with self._lock:
            attn = self._attn
            pose = self._odom[-1][1] if self._odom else None
        if attn is None or pose is None:
            return None
        return core.cell_value(attn.data, attn.origin, attn.resolution_m, pose[0, 3], pose[1, 3])

    # -- outputs
    def convert(self, msg: Message, log_ns: int, wanted=None) -> list[tuple[str, object]]:
        wanted = wanted or (lambda _topic: True)
        ts = timestamp(log_ns)
        fn = self._BY_TYPE.get(type(msg))
        return [] if fn is None else fn(self, msg, ts, wanted)

    def _camera(self, f: RgbdFrame, ts, wanted):
        out: list[tuple[str, object]] = []
        if wanted(T_IMAGE):
            if self.opts.camera_format == "jpeg":
                out.append((T_IMAGE, jpeg_image(ts, CAMERA, f.rgb, self.opts.jpeg_quality)))
            else:
                out.append((T_IMAGE, raw_image(ts, CAMERA, f.rgb, "rgb8")))
        if wanted(T_DEPTH):
            out.append((T_DEPTH, raw_image(ts, CAMERA, f.depth.astype("<f4"), "32FC1")))
        if wanted(T_CALIB):
            out.append((T_CALIB, calibration(ts, f)))
        if wanted(T_TF):
            base = None if f.T_world_camera is None else self._base_pose(f.stamp)
            t_bc = core.camera_in_base(f.T_world_camera, base, self.camera_mount)
            if t_bc is not None:  # with every frame, so a late viewer has it at once
                out.append(
                    (T_TF, fm.FrameTransforms(transforms=[_transform(ts, BASE, CAMERA, t_bc)]))
                )
        return out

    def _saliency(self, s: SaliencyMap, ts, wanted):
        out: list[tuple[str, object]] = []
        if wanted(T_SALIENCY):
            out.append((T_SALIENCY, raw_image(ts, CAMERA, s.saliency.astype("<f4"), "32FC1")))
        if not (wanted(T_HEAT) or wanted(T_OVERLAY)):
            return out
        frame = self._frame_for(s)
        if frame is None:  # it can come a few ms after its saliency map: wait for it
            self._hold(s, ts, wanted)
            return out
        return out + self._heat(s, frame, ts, wanted)

    def _heat(self, s: SaliencyMap, frame: RgbdFrame, ts, wanted):
        out: list[tuple[str, object]] = []
        if wanted(T_HEAT):
            heat = core.saliency_heat_rgba(s.saliency, frame.height, frame.width)
            out.append((T_HEAT, raw_image(ts, CAMERA, heat, "rgba8")))
        if wanted(T_OVERLAY):
            rgb = core.saliency_blend(frame.rgb, s.saliency, self.opts.overlay_alpha)
            out.append((T_OVERLAY, jpeg_image(ts, CAMERA, rgb, self.opts.jpeg_quality)))
        return out

    def _grid(self, g, ts, wanted):
        topic = T_OCCUPANCY if isinstance(g, OccupancyGrid) else T_ATTENTIVENESS
        return [(topic, grid(ts, g, GRID_Z_M[topic]))] if wanted(topic) else []

    def _odom_tf(self, o: Odometry, ts, wanted):
        if not wanted(T_TF):
            return []
        t = core.pose_matrix(o.position, o.orientation)
        return [(T_TF, fm.FrameTransforms(transforms=[_transform(ts, WORLD, BASE, t)]))]

    def _force(self, h: HapticForce, ts, wanted):
        out: list[tuple[str, object]] = []
        if wanted(T_FORCE):
            meta = {"mode": h.mode, "status": h.status}
            a = core.force_arrow(h.force, self.opts.arrow_m_per_n)
            arrow = None if a is None else _arrow(a[0], a[1], MODE_COLOURS[h.mode])
            ents = [_entity(ts, "force", arrow, meta)]
            if h.force_gpf is not None:
                g = core.force_arrow(h.force_gpf, self.opts.arrow_m_per_n)
                ents.append(
                    _entity(
                        ts, "force_gpf", None if g is None else _arrow(g[0], g[1], GPF_COLOUR), meta
                    )
                )
            out.append((T_FORCE, fm.SceneUpdate(entities=ents)))
        if wanted(T_STATS):
            out.append((T_STATS, self.stats(h)))
        return out

    def stats(self, h: HapticForce) -> dict:
        f_n = _mag(h.force)
        gpf = h.force_gpf
        g_n = None if gpf is None else _mag(gpf)
        return {
            "stamp_s": h.stamp,
            "seq": h.seq,
            "mode": h.mode,
            "mode_code": MODE_CODES[h.mode],
            "status": h.status,
            "status_ok": int(h.status == "ok"),
            "force_n": f_n,
            "force_x_n": float(h.force[0]),
            "force_y_n": float(h.force[1]),
            "force_gpf_n": g_n,
            "force_gpf_x_n": None if gpf is None else float(gpf[0]),
            "force_gpf_y_n": None if gpf is None else float(gpf[1]),
            "force_ratio": None if not g_n else f_n / g_n,
            "m": self.m_under_robot(),
            "attentiveness_ok": h.attentiveness_ok,
            "n_obstacles": h.n_obstacles,
        }

    def _event(self, e: SimEvent, ts, wanted):
        if not wanted(T_EVENTS):
            return []
        level = fm.LogLevel.Warning if e.kind in EVENT_WARNINGS else fm.LogLevel.Info
        return [(T_EVENTS, fm.Log(timestamp=ts, level=level, message=log_text(e), name="sim"))]

    _BY_TYPE: dict[type, Callable[..., list[tuple[str, object]]]] = {
        RgbdFrame: _camera,
        SaliencyMap: _saliency,
        OccupancyGrid: _grid,
        AttentivenessMap: _grid,
        Odometry: _odom_tf,
        HapticForce: _force,
        SimEvent: _event,
    }


def converted_types() -> tuple[type[Message], ...]:
    return tuple(Converter._BY_TYPE)
