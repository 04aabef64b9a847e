"""Typed configuration for every AME service.

Each service has one dataclass here with defaults (the paper's values where it
gives them) and the limits of each field declared on the field
(:mod:`common.params`). A service with a pure core *is* its core's parameter
dataclass plus the node's own fields (``MemoryConfig(MemoryParams, Section)``),
so a parameter has one name, one default and one check from the file to the
core. A config file is json5 with three kinds of top-level keys:

``robot``
    the robot id every key is built from (default ``satyrr``);
``zenoh``
    a raw Zenoh configuration object, merged under the command-line flags;
``<section>``
    the service's own parameters, named by the dataclass's ``SECTION``.

Unknown keys anywhere are errors: a typo must not silently fall back to a
default. Every error the loader raises is a :class:`ConfigError` (a ``ValueError``)
whose text starts with the dotted field name, e.g. ``memory.decay_rate: must be in
[0, 1] (got 1.5)``, or, for a file that cannot be read as json5 at all (missing,
binary, malformed, nested too deeply), names the file.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import json5

from common.params import (
    NON_NEGATIVE,
    POSITIVE,
    UNIT,
    ConfigError,
    Int,
    Num,
    OneOf,
    Params,
    finite_number,
    param,
)
from services.device.core import DeviceParams
from services.eyetracker.core import GazeParams
from services.haptics.core import HapticsParams
from services.mapper.core import MapperParams
from services.memory.core import MemoryParams
from services.saliency.core import SaliencyParams
from services.sim.control import DriveParams
from services.sim.core import SimParams
from services.sim.render import SimCameraParams

# --------------------------------------------------------------------------- checks


def check_range(section: str, name: str, value, lo: float, hi: float) -> None:
    """For a limit that only applies in some cases (fixed limits go on the field)."""
    if not finite_number(value) or not lo <= value <= hi:
        raise ValueError(f"{section}.{name}: must be in [{lo}, {hi}] (got {value!r})")


def check_choice(section: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{section}.{name}: must be one of {list(choices)} (got {value!r})")


class Section(Params):
    """Base of config dataclasses: ``SECTION`` names it; the limits declared on its
    fields (:func:`common.params.param`) and ``validate`` check it at construction.

    A service with a pure core derives its section from the core's parameter
    dataclass, so each parameter is declared once, in the core.
    """


# --------------------------------------------------------------------------- runtime


@dataclass
class RuntimeConfig(Section):
    """How a service joins the Zenoh network. Flags override the file."""

    SECTION: ClassVar[str] = "runtime"
    robot: str = "satyrr"
    mode: str = param("peer", OneOf(("peer", "client", "router")))
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    zenoh: dict = field(default_factory=dict)
    log_level: str = "INFO"

    def validate(self):
        # imported here: the pure layers (cores, the lockstep study) import this module,
        # and common.keys is the transport's key registry
        from common.keys import check_robot_id

        check_robot_id(self.robot)
        check_choice(
            "runtime", "log_level", self.log_level.upper(), ("DEBUG", "INFO", "WARNING", "ERROR")
        )
        for name in ("connect", "listen"):
            eps = getattr(self, name)
            if not isinstance(eps, list) or not all(isinstance(e, str) and "/" in e for e in eps):
                raise ValueError(
                    f"runtime.{name}: must be a list of endpoints like "
                    f"'tcp/127.0.0.1:7447' (got {eps!r})"
                )


# --------------------------------------------------------------------------- services


@dataclass(frozen=True)
class SaliencyConfig(SaliencyParams, Section):
    """The saliency service: exactly the core's :class:`SaliencyParams`."""


@dataclass(frozen=True)
class EyetrackerConfig(GazeParams, Section):
    """The eye tracker: the core's :class:`GazeParams` (the fovea, and the saliency
    core's fusion parameters with their checks) plus the gaze sources' fields."""

    SECTION: ClassVar[str] = "eyetracker"
    source: str = param(
        "sim", OneOf(("sim", "csv", "pupil", "operator"))
    )  # operator: the simulated operator's gaze
    csv_path: str = ""  # csv rows t,x,y,confidence (norm_pos, origin bottom-left)
    csv_loop: bool = True  # csv source: start again at the end
    pupil_address: str = "127.0.0.1"  # Pupil Capture's Pupil Remote
    pupil_port: int = param(50020, Int(1, 65535))
    surface_name: str = "screen"  # surface tracker surface = the operator's screen
    sim_rate_hz: float = param(120.0, POSITIVE)  # sim source: sample rate
    sim_period_s: float = param(8.0, POSITIVE)  # sim source: one loop of the scan path
    sim_blink_every_s: float = param(0.0, NON_NEGATIVE)  # sim source: a blink this often (0: never)
    sim_blink_s: float = param(0.15, POSITIVE)  # sim source: blink length

    def validate(self) -> None:
        if self.source == "csv" and not self.csv_path:
            raise ValueError(f"{self.SECTION}.csv_path: required when source is 'csv' (got '')")


@dataclass(frozen=True)
class MapperConfig(MapperParams, Section):
    """The mapper service: the core's :class:`MapperParams` plus the node's own fields."""

    join_timeout_s: float = param(0.5, POSITIVE)  # a frame's saliency later than this: drop
    join_buffer: int = param(8, Int(1, 1024))  # unmatched frames / saliency maps held
    occupancy_period_s: float = param(0.5, POSITIVE)  # OccupancyGrid publication (~2 Hz)
    saliency_source: str = ""  # only SaliencyMaps of this source; "" = any

    def validate(self) -> None:
        self.require(
            isinstance(self.saliency_source, str) and len(self.saliency_source) <= 64,
            "saliency_source",
            "must be a short string",
        )


@dataclass(frozen=True)
class MemoryConfig(MemoryParams, Section):
    """The memory service: the core's :class:`MemoryParams` plus the node's own fields."""

    publish_period_s: float = param(0.1, POSITIVE)  # AttentivenessMap window publication
    snapshot_path: str = ""  # "" = no persistence
    snapshot_period_s: float = param(10.0, POSITIVE)
    max_query_cells: int = param(12_000_000, Int(1, 16_000_000))  # larger get replies refused


@dataclass(frozen=True)
class HapticsConfig(HapticsParams, Section):
    """The haptics service: the core's :class:`HapticsParams` plus the node's own fields."""

    rate_hz: float = param(1000.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))  # >0: SCHED_FIFO priority (Linux)


def _axis_signs() -> list[float]:
    return [-1.0, -1.0, 1.0]


@dataclass(frozen=True)
class DeviceConfig(DeviceParams, Section):
    """The device service: the core's :class:`DeviceParams` (mapping and safety gate)
    plus the I/O rates and the backends' fields."""

    backend: str = param("sim-falcon", OneOf(("sim-falcon", "nifalcon", "keyboard")))
    rate_hz: float = param(1000.0, POSITIVE)  # device I/O and force rendering
    cmd_rate_hz: float = param(100.0, POSITIVE)  # cmd_vel and device/state
    sim_script: str = param("idle", OneOf(("idle", "forward", "turn", "square")))
    sim_replay_path: str = ""  # CSV t_s,x_m,y_m,z_m; overrides sim_script
    sim_loop: bool = False
    hand_stiffness_npm: float = param(200.0, POSITIVE)
    hand_damping_nspm: float = param(5.0, NON_NEGATIVE)
    hand_mass_kg: float = param(0.3, POSITIVE)
    nifalcon_index: int = param(0, Int(0, 15))
    nifalcon_firmware: str = ""  # path to novint.bin (needed after power-on)
    nifalcon_library: str = ""  # path to libame_falcon.so; "" = search
    nifalcon_z_center_m: float = 0.11
    nifalcon_axis_signs: list[float] = param(factory=_axis_signs)
    keyboard_readout_hz: float = param(5.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))  # >0: SCHED_FIFO for the I/O thread (Linux)

    def validate(self) -> None:
        self.require(
            len(self.nifalcon_axis_signs) == 3
            and all(v in (-1.0, 1.0) for v in self.nifalcon_axis_signs),
            "nifalcon_axis_signs",
            "must be three of +1/-1",
        )


@dataclass(frozen=True)
class SimConfig(SimParams, SimCameraParams, DriveParams, Section):
    """The simulator: the core's :class:`SimParams`, the camera's :class:`SimCameraParams`
    and the drive limits' :class:`DriveParams` (each declared once, in the core), plus
    the scenario and the pacing."""

    env: str = "e1"
    seed: int = param(0, Int(0))
    cmd_stale_s: float = param(0.3, POSITIVE)
    realtime: bool = True  # False: free-running, as fast as the CPU allows
    realtime_factor: float = param(1.0, POSITIVE)
    progress_rate_hz: float = param(2.0, NON_NEGATIVE)  # "progress" events (dwell timers); 0 = off


_TOKEN_RE = re.compile(r"^[A-Za-z0-9._~+/=-]{12,256}$")  # safe in a cookie and a header


def _browser_device() -> DeviceConfig:
    # The mapping and safety fields are the Falcon's defaults; only the I/O rate is lower:
    # a browser handle has no force to render, 200 Hz is plenty for 100 Hz cmd_vel.
    return DeviceConfig(backend="keyboard", rate_hz=200.0)


@dataclass
class ConsoleConfig(Section):
    SECTION: ClassVar[str] = "console"
    host: str = "127.0.0.1"  # HTTP bind address; loopback unless you mean it
    port: int = param(8080, Int(0, 65535))  # 0 = any free port (tests)
    allowed_hosts: list[str] = field(default_factory=list)  # extra Host header names ("*": any)
    token: str = ""  # off loopback every request needs it; "" = a new one
    # each start, printed in the log (loopback: none)
    drive: bool = False  # the page drives the robot (browser backend)
    input_stale_s: float = param(0.25, POSITIVE)  # browser input older than this -> cmd_vel 0
    keyboard_deflection: float = param(0.6, UNIT)  # a held key moves the handle this far (0..1)
    device: DeviceConfig = field(default_factory=_browser_device)  # mapping + cmd_vel safety
    camera_stale_s: float = param(1.0, POSITIVE)  # per-stream "down" thresholds (since last)
    saliency_stale_s: float = param(2.0, POSITIVE)
    odom_stale_s: float = param(0.5, POSITIVE)
    occupancy_stale_s: float = param(3.0, POSITIVE)
    attentiveness_stale_s: float = param(1.5, POSITIVE)
    force_stale_s: float = param(0.5, POSITIVE)
    device_stale_s: float = param(0.5, POSITIVE)
    cmd_vel_stale_s: float = param(0.5, POSITIVE)
    map_view_m: float = param(10.0, POSITIVE)  # side of the top-down view around the robot
    map_px: int = param(480, Int(64, 2048))  # top-down image side
    jpeg_quality: int = param(80, Int(10, 100))
    overlay_alpha: float = param(0.5, UNIT)  # saliency overlay opacity
    sim_query_period_s: float = param(2.0, POSITIVE)  # ask config/sim for the geometry until known

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
        if self.token and not _TOKEN_RE.match(self.token):
            raise ValueError(
                f"{s}.token: 12-256 characters from A-Z a-z 0-9 . _ ~ + / = - "
                f"(got {len(self.token)} characters)"
            )


_ROS_NAME_RE = re.compile(r"^/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def check_ros_name(section: str, name: str, value) -> None:
    """A fully qualified ROS 2 topic or namespace name: ``/a/b_c`` (or ``/`` for a namespace)."""
    if not isinstance(value, str) or not (
        value == "/" and name.endswith("namespace") or _ROS_NAME_RE.match(value)
    ):
        raise ValueError(f"{section}.{name}: must be a ROS name like '/odom' (got {value!r})")


@dataclass
class Ros2Config(Section):
    """ROS 2 bridge (services/ros2): topic names, distro, domain and mapping mode."""

    SECTION: ClassVar[str] = "ros2"
    mapping: str = param("rmw_zenoh", OneOf(("rmw_zenoh", "ros2dds")))
    # rmw_zenoh | ros2dds (zenoh-bridge-ros2dds, key = topic)
    distro: str = param("jazzy", OneOf(("jazzy", "kilted", "humble")))  # type hashes published with
    domain_id: int = param(0, Int(0, 232))  # ROS_DOMAIN_ID (rmw_zenoh keys start with it)
    ros2dds_namespace: str = "/"  # the ros2dds bridge's `namespace` setting
    node_name: str = "ame_bridge"  # as `ros2 node list` shows it
    node_namespace: str = "/"
    # into AME
    odom_topic: str = "/odom"
    color_topic: str = "/camera/camera/color/image_raw"
    depth_topic: str = "/camera/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "/camera/camera/color/camera_info"
    pair_tolerance_s: float = param(0.015, Num(1e-4, 1.0))  # colour/depth stamps closer: a pair
    max_frame_rate_hz: float = param(10.0, NON_NEGATIVE)  # camera/rgbd at most this often; 0 = all
    depth_min_m: float = param(0.0, NON_NEGATIVE)  # depth outside [min, max] becomes 0 (no return)
    depth_max_m: float = param(20.0, Num())
    # out of AME
    cmd_vel_topic: str = "/cmd_vel"
    cmd_vel_type: str = param("Twist", OneOf(("Twist", "TwistStamped")))
    # TwistStamped's stamp: host (AME host's clock; the clocks must agree, docs/ros2.md) |
    # odom (host clock + the robot-minus-host offset seen on /odom) | zero (ros2_controllers
    # stamp a zero stamp on arrival with their own clock)
    cmd_vel_stamp: str = param("host", OneOf(("host", "odom", "zero")))
    base_frame_id: str = "base_link"  # frame of TwistStamped and WrenchStamped
    world_frame_id: str = "odom"  # frame of the OccupancyGrids (AME's world = odometry's)
    cmd_stale_s: float = param(0.2, Num(0.01, 5.0))  # no AME cmd_vel this long -> one zero Twist
    occupancy_topic: str = "/ame/occupancy"
    attentiveness_topic: str = "/ame/attentiveness"
    map_period_s: float = param(0.5, Num(0.5, 3600.0))  # each grid at most this often (<= 2 Hz)
    force_topic: str = "/ame/haptic_force"
    force_rate_hz: float = param(50.0, Num(0.1, 1000.0))  # WrenchStamped at most this often
    # a SLAM system's map and pose (docs/ros2.md, "A SLAM system's map and pose")
    map_topic: str = "/map"  # nav_msgs/OccupancyGrid -> map/occupancy; "" = off
    map_resolution_m: float = 0.02  # resampled onto AME cells of this side; 0 = as sent
    max_map_cells: int = param(16_000_000, Int(1, 64_000_000))  # larger grids refused
    map_window_m: float = param(20.0, NON_NEGATIVE)  # resampled: only this square around the
    # robot; 0 = all
    pose_source: str = param("odom", OneOf(("odom", "tf")))  # odom: /odom as is | tf: from /tf
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"
    map_frame_id: str = "map"  # pose_source tf: the root of the pose and AME's world
    tf_max_age_s: float = param(0.5, Num(0.01, 60.0))  # a tf link this much older: no pose

    def validate(self):
        s = self.SECTION
        for name in (
            "ros2dds_namespace",
            "node_namespace",
            "odom_topic",
            "color_topic",
            "depth_topic",
            "camera_info_topic",
            "cmd_vel_topic",
            "occupancy_topic",
            "attentiveness_topic",
            "force_topic",
        ):
            check_ros_name(s, name, getattr(self, name))
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$", self.node_name or ""):
            raise ValueError(
                f"{s}.node_name: must be a ROS node name like 'ame_bridge' (got {self.node_name!r})"
            )
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m!r})")
        for name in ("base_frame_id", "world_frame_id"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"{s}.{name}: must be a frame name (got {getattr(self, name)!r})")
        self._validate_slam()

    def _validate_slam(self):
        s = self.SECTION
        if self.map_topic != "":
            check_ros_name(s, "map_topic", self.map_topic)
            if self.map_topic in (self.occupancy_topic, self.attentiveness_topic):
                raise ValueError(
                    f"{s}.map_topic: must differ from the topics AME publishes "
                    f"(got {self.map_topic!r})"
                )
        for name in ("tf_topic", "tf_static_topic"):
            check_ros_name(s, name, getattr(self, name))
        if self.map_resolution_m != 0:
            check_range(s, "map_resolution_m", self.map_resolution_m, 0.002, 1.0)
        if not isinstance(self.map_frame_id, str) or not self.map_frame_id:
            raise ValueError(f"{s}.map_frame_id: must be a frame name (got {self.map_frame_id!r})")

    def ame_world_frame(self) -> str:
        """The frame AME's world is in: the SLAM map (pose_source tf) or the odometry's."""
        return self.map_frame_id if self.pose_source == "tf" else self.world_frame_id


@dataclass
class CameraConfig(Section):
    """RealSense RGB-D camera service (services/camera)."""

    SECTION: ClassVar[str] = "camera"
    backend: str = param("realsense", OneOf(("realsense",)))  # pyrealsense2, `ame[realsense]`
    serial: str = ""  # a device's serial number; "" = the first one
    width_px: int = param(640, Int(16, 4096))
    height_px: int = param(480, Int(16, 4096))
    stream_rate_hz: int = param(30, Int(1, 300))  # the sensor's frame rate
    publish_rate_hz: float = param(10.0, Num(0.1, 300.0))  # camera/rgbd rate (the AME rate)
    depth_min_m: float = param(0.0, NON_NEGATIVE)  # depth outside [min, max] becomes 0 (no return)
    depth_max_m: float = param(9.0, Num())  # L515/D4xx useful range
    frame_timeout_s: float = param(1.0, POSITIVE)  # no frameset for this long -> lost, retry
    retry_period_s: float = param(2.0, POSITIVE)  # between attempts to reopen a lost device
    playback_path: str = ""  # replay a .bag instead of a device (--playback)
    playback_realtime: bool = True  # replay at the recorded pace
    record_path: str = ""  # also record the device to this .bag (--record)

    def validate(self):
        s = self.SECTION
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m!r})")
        if self.playback_path and self.record_path:
            raise ValueError(
                f"{s}.record_path: cannot record while playing back "
                f"(got playback_path {self.playback_path!r})"
            )


@dataclass
class FoxgloveConfig(Section):
    """``ame foxglove``: the AME keys served live to Foxglove (see docs/foxglove.md)."""

    SECTION: ClassVar[str] = "foxglove"
    host: str = "127.0.0.1"  # WebSocket bind address; loopback unless you mean it
    port: int = param(8765, Int(0, 65535))  # Foxglove's default; 0 = any free port (tests)
    camera_format: str = param("jpeg", OneOf(("jpeg", "raw")))  # CompressedImage | RawImage rgb8
    jpeg_quality: int = param(80, Int(10, 100))
    overlay_alpha: float = param(0.5, UNIT)  # saliency blended over the camera frame
    arrow_m_per_n: float = param(0.1, POSITIVE)  # force arrow length in the 3-D view per newton
    camera_max_hz: float = param(10.0, POSITIVE)  # rate bounds per Foxglove channel (newest wins)
    saliency_max_hz: float = param(10.0, POSITIVE)
    map_max_hz: float = param(2.0, POSITIVE)
    force_max_hz: float = param(50.0, POSITIVE)
    tf_max_hz: float = param(50.0, POSITIVE)
    health_period_s: float = param(0.5, POSITIVE)  # /ame/health and "quiet" status messages
    camera_stale_s: float = param(1.0, POSITIVE)  # a stream with no message this long is quiet
    saliency_stale_s: float = param(2.0, POSITIVE)
    odom_stale_s: float = param(0.5, POSITIVE)
    occupancy_stale_s: float = param(3.0, POSITIVE)
    attentiveness_stale_s: float = param(1.5, POSITIVE)
    force_stale_s: float = param(0.5, POSITIVE)
    message_backlog: int = param(64, Int(1, 100_000))  # per-client queue; oldest dropped first

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")


@dataclass
class RouterConfig(Section):
    SECTION: ClassVar[str] = "router"


@dataclass
class EmptyConfig(Section):
    """For services without parameters of their own (tools, tests)."""

    SECTION: ClassVar[str] = "service"


# --------------------------------------------------------------------------- loading


def _is_bool(value) -> bool:
    return isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_str(value) -> bool:
    return isinstance(value, str)


# annotation -> (accepts the value, what the error says it must be, conversion)
_SCALARS: dict[type, tuple[Callable[[Any], bool], str, Callable[[Any], Any]]] = {
    bool: (_is_bool, "must be true or false", lambda v: v),
    int: (_is_int, "must be an integer", lambda v: v),
    float: (_is_number, "must be a number", float),
    str: (_is_str, "must be a string", lambda v: v),
}


def _coerce_list(section: str, name: str, tp, value) -> list:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{section}.{name}: must be a list (got {_short(value)})")
    (item_tp,) = typing.get_args(tp) or (Any,)
    if item_tp is Any:
        return list(value)
    return [_coerce(section, f"{name}[{k}]", item_tp, v) for k, v in enumerate(value)]


def _coerce(section: str, name: str, tp, value):
    """Check ``value`` against the annotation ``tp`` (a small, strict subset of typing)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(section, name, args[0], value)
    if dataclasses.is_dataclass(tp):
        return build_section(tp, value, prefix=f"{section}.{name}")
    if tp in _SCALARS:
        accepts, must, convert = _SCALARS[tp]
        if not accepts(value):
            raise ConfigError(f"{section}.{name}: {must} (got {_short(value)})")
        return convert(value)
    if origin is list:
        return _coerce_list(section, name, tp, value)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{section}.{name}: must be an object (got {_short(value)})")
        return dict(value)
    return value


def build_section(cls, values: dict | None, prefix: str | None = None):
    """A validated ``cls`` from a plain dict; unknown keys are errors."""
    section = prefix or cls.SECTION
    if not isinstance(values, (dict, type(None))):
        raise ConfigError(f"{section}: must be an object (got {_short(values)})")
    values = dict(values or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{section}.{unknown[0]}: unknown field (known: {sorted(names)})")
    kwargs = {k: _coerce(section, k, hints[k], v) for k, v in values.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:  # a field's limit or a cross-field check: it names the field
        raise ConfigError(str(exc)) from None
    except TypeError as exc:
        raise ConfigError(f"{section}: {exc}") from None


def _short(value, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a value may be a whole file's worth)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_json5(path: str | Path) -> dict:
    """A json5 file holding an object. Every way it can fail is a :class:`ConfigError`
    naming the file: unreadable, not UTF-8 text, not json5, nested too deeply."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config: cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config: {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
            f"a config file is json5"
        ) from None
    try:
        data = json5.loads(text)
    except RecursionError:
        raise ConfigError(f"config: {path} is nested too deeply to read") from None
    except ValueError as exc:
        raise ConfigError(f"config: {path} is not valid json5: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config: {path} must hold an object at the top level")
    return data


def _file_section(data: dict, key: str, path) -> dict:
    """A top-level section of a config file: an object, or absent."""
    value = data.get(key)
    if value is not None and not isinstance(value, dict):
        raise ConfigError(f"{key}: must be an object (got {_short(value)}) in {path}")
    return dict(value or {})


def load_service_config(
    cls,
    path: str | Path | None = None,
    overrides: dict | None = None,
    runtime_overrides: dict | None = None,
):
    """Read a service config file; returns ``(service_cfg, runtime_cfg)``.

    ``overrides`` replace fields of the service section, ``runtime_overrides``
    fields of :class:`RuntimeConfig` (the command-line flags).
    """
    data = read_json5(path) if path else {}
    allowed = {"robot", "zenoh", "runtime", cls.SECTION}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"{unknown[0]}: unknown top-level key in {path} (allowed: {sorted(allowed)})"
        )
    section = _file_section(data, cls.SECTION, path)
    section.update(overrides or {})
    service_cfg = build_section(cls, section)

    runtime = _file_section(data, "runtime", path)
    if "robot" in data:
        runtime["robot"] = data["robot"]
    if "zenoh" in data:
        runtime["zenoh"] = _file_section(data, "zenoh", path)
    runtime.update({k: v for k, v in (runtime_overrides or {}).items() if v is not None})
    return service_cfg, build_section(RuntimeConfig, runtime)
