"""Typed configuration for every AME service.

Each service has one dataclass here with defaults (the paper's values where it
gives them). A config file is json5 with three kinds of top-level keys:

``robot``
    the robot id every key is built from (default ``satyrr``);
``zenoh``
    a raw Zenoh configuration object, merged under the command-line flags;
``<section>``
    the service's own parameters, named by the dataclass's ``SECTION``.

Unknown keys anywhere are errors: a typo must not silently fall back to a
default. Every error is a ``ValueError`` whose text starts with the dotted field
name, e.g. ``memory.decay_rate: must be in [0, 1] (got 1.5)``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import json5

from common.params import NON_NEGATIVE, POSITIVE, UNIT, Int, Num, OneOf, Params, param
from services.device.core import DeviceParams
from services.haptics.core import HapticsParams
from services.mapper.core import MapperParams
from services.eyetracker.core import GazeParams
from services.saliency.core import SaliencyParams
from services.memory.core import MemoryParams

# --------------------------------------------------------------------------- checks


def _num_ok(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def check_positive(section: str, name: str, value, allow_zero: bool = False) -> None:
    if not _num_ok(value) or value < 0 or (value == 0 and not allow_zero):
        want = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{section}.{name}: must be a finite {want} number (got {value!r})")


def check_range(section: str, name: str, value, lo: float, hi: float) -> None:
    if not _num_ok(value) or not lo <= value <= hi:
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
    mode: str = "peer"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    zenoh: dict = field(default_factory=dict)
    log_level: str = "INFO"

    def validate(self):
        # imported here: the pure layers (cores, the lockstep study) import this module,
        # and common.keys is the transport's key registry
        from common.keys import check_robot_id

        check_robot_id(self.robot)
        check_choice("runtime", "mode", self.mode, ("peer", "client", "router"))
        check_choice("runtime", "log_level", self.log_level.upper(),
                     ("DEBUG", "INFO", "WARNING", "ERROR"))
        for name in ("connect", "listen"):
            eps = getattr(self, name)
            if not isinstance(eps, list) or not all(isinstance(e, str) and "/" in e for e in eps):
                raise ValueError(f"runtime.{name}: must be a list of endpoints like "
                                 f"'tcp/127.0.0.1:7447' (got {eps!r})")


# --------------------------------------------------------------------------- services


@dataclass(frozen=True)
class SaliencyConfig(SaliencyParams, Section):
    """The saliency service: exactly the core's :class:`SaliencyParams`."""


@dataclass(frozen=True)
class EyetrackerConfig(GazeParams, Section):
    """The eye tracker: the core's :class:`GazeParams` (the fovea, and the saliency
    core's fusion parameters with their checks) plus the gaze sources' fields."""

    SECTION: ClassVar[str] = "eyetracker"
    source: str = param("sim", OneOf(("sim", "csv", "pupil")))
    csv_path: str = ""                # csv rows t,x,y,confidence (norm_pos, origin bottom-left)
    csv_loop: bool = True             # csv source: start again at the end
    pupil_address: str = "127.0.0.1"  # Pupil Capture's Pupil Remote
    pupil_port: int = param(50020, Int(1, 65535))
    surface_name: str = "screen"      # surface tracker surface = the operator's screen
    sim_rate_hz: float = param(120.0, POSITIVE)     # sim source: sample rate
    sim_period_s: float = param(8.0, POSITIVE)      # sim source: one loop of the scan path
    sim_blink_every_s: float = param(0.0, NON_NEGATIVE)  # sim source: a blink this often (0: never)
    sim_blink_s: float = param(0.15, POSITIVE)      # sim source: blink length

    def validate(self) -> None:
        if self.source == "csv" and not self.csv_path:
            raise ValueError(f"{self.SECTION}.csv_path: required when source is 'csv' (got '')")


@dataclass(frozen=True)
class MapperConfig(MapperParams, Section):
    """The mapper service: the core's :class:`MapperParams` plus the node's own fields."""

    join_timeout_s: float = param(0.5, POSITIVE)      # a frame's saliency later than this: drop
    join_buffer: int = param(8, Int(1, 1024))          # unmatched frames / saliency maps held
    occupancy_period_s: float = param(0.5, POSITIVE)   # OccupancyGrid publication (~2 Hz)
    saliency_source: str = ""                          # only SaliencyMaps of this source; "" = any

    def validate(self) -> None:
        self.require(isinstance(self.saliency_source, str) and len(self.saliency_source) <= 64,
                     "saliency_source", "must be a short string")


@dataclass(frozen=True)
class MemoryConfig(MemoryParams, Section):
    """The memory service: the core's :class:`MemoryParams` plus the node's own fields."""

    publish_period_s: float = param(0.1, POSITIVE)    # AttentivenessMap window publication
    snapshot_path: str = ""                           # "" = no persistence
    snapshot_period_s: float = param(10.0, POSITIVE)
    max_query_cells: int = param(12_000_000, Int(1, 16_000_000))  # larger get replies refused


@dataclass(frozen=True)
class HapticsConfig(HapticsParams, Section):
    """The haptics service: the core's :class:`HapticsParams` plus the node's own fields."""

    rate_hz: float = param(1000.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))   # >0: SCHED_FIFO priority (Linux)


def _axis_signs() -> list[float]:
    return [-1.0, -1.0, 1.0]


@dataclass(frozen=True)
class DeviceConfig(DeviceParams, Section):
    """The device service: the core's :class:`DeviceParams` (mapping and safety gate)
    plus the I/O rates and the backends' fields."""

    backend: str = param("sim-falcon", OneOf(("sim-falcon", "nifalcon", "keyboard")))
    rate_hz: float = param(1000.0, POSITIVE)      # device I/O and force rendering
    cmd_rate_hz: float = param(100.0, POSITIVE)   # cmd_vel and device/state
    sim_script: str = param("idle", OneOf(("idle", "forward", "turn", "square")))
    sim_replay_path: str = ""         # CSV t_s,x_m,y_m,z_m; overrides sim_script
    sim_loop: bool = False
    hand_stiffness_npm: float = param(200.0, POSITIVE)
    hand_damping_nspm: float = param(5.0, NON_NEGATIVE)
    hand_mass_kg: float = param(0.3, POSITIVE)
    nifalcon_index: int = param(0, Int(0, 15))
    nifalcon_firmware: str = ""       # path to novint.bin (needed after power-on)
    nifalcon_library: str = ""        # path to libame_falcon.so; "" = search
    nifalcon_z_center_m: float = 0.11
    nifalcon_axis_signs: list[float] = param(factory=_axis_signs)
    keyboard_readout_hz: float = param(5.0, POSITIVE)
    realtime_priority: int = param(0, Int(0, 99))  # >0: SCHED_FIFO for the I/O thread (Linux)

    def validate(self) -> None:
        self.require(len(self.nifalcon_axis_signs) == 3
                     and all(v in (-1.0, 1.0) for v in self.nifalcon_axis_signs),
                     "nifalcon_axis_signs", "must be three of +1/-1")


@dataclass
class SimConfig(Section):
    SECTION: ClassVar[str] = "sim"
    env: str = "e1"
    seed: int = 0
    width_px: int = 640
    height_px: int = 480
    camera_rate_hz: float = 10.0
    odom_rate_hz: float = 200.0
    fovy_deg: float = 55.0
    depth_min_m: float = 0.25
    depth_max_m: float = 9.0
    depth_noise_m: float = 0.0        # depth sigma at 1 m; grows with depth squared
    odom_drift_mps: float = 0.0       # constant odometry drift speed, direction from seed
    odom_yaw_drift_radps: float = 0.0  # constant heading drift, sign from seed
    cmd_stale_s: float = 0.3
    realtime: bool = True             # False: free-running, as fast as the CPU allows
    realtime_factor: float = 1.0
    autostart: bool = True
    timestep_s: float = 0.0025        # physics and LQR step; 1/odom_rate_hz must be a multiple
    fall_pitch_rad: float = 0.8
    collision_debounce_s: float = 0.5
    collision_separation_m: float = 0.1
    max_trial_s: float = 900.0
    max_linear_mps: float = 1.0
    max_angular_radps: float = 1.5
    progress_rate_hz: float = 2.0     # "progress" events (dwell timers); 0 = off

    def validate(self):
        s = self.SECTION
        check_range(s, "width_px", self.width_px, 16, 4096)
        check_range(s, "height_px", self.height_px, 16, 4096)
        for name in ("camera_rate_hz", "odom_rate_hz", "fovy_deg", "depth_min_m", "depth_max_m",
                     "cmd_stale_s", "realtime_factor", "max_trial_s", "max_linear_mps",
                     "max_angular_radps"):
            check_positive(s, name, getattr(self, name))
        for name in ("depth_noise_m", "odom_drift_mps", "odom_yaw_drift_radps",
                     "collision_debounce_s", "collision_separation_m", "progress_rate_hz"):
            check_positive(s, name, getattr(self, name), allow_zero=True)
        check_range(s, "fovy_deg", self.fovy_deg, 10.0, 150.0)
        check_range(s, "timestep_s", self.timestep_s, 1e-4, 0.01)
        check_range(s, "fall_pitch_rad", self.fall_pitch_rad, 0.2, 1.4)
        if self.depth_min_m >= self.depth_max_m:
            raise ValueError(f"{s}.depth_min_m: must be below depth_max_m (got {self.depth_min_m})")
        steps = round(1.0 / (self.odom_rate_hz * self.timestep_s))
        if steps < 1 or abs(steps * self.timestep_s * self.odom_rate_hz - 1.0) > 1e-6:
            raise ValueError(f"{s}.odom_rate_hz: 1/{self.odom_rate_hz} s must be a whole number "
                             f"of timestep_s={self.timestep_s} steps (got {self.odom_rate_hz})")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"{s}.seed: must be a non-negative int (got {self.seed!r})")


_TOKEN_RE = re.compile(r"^[A-Za-z0-9._~+/=-]{12,256}$")   # safe in a cookie and a header


def _browser_device() -> DeviceConfig:
    # The mapping and safety fields are the Falcon's defaults; only the I/O rate is lower:
    # a browser handle has no force to render, 200 Hz is plenty for 100 Hz cmd_vel.
    return DeviceConfig(backend="keyboard", rate_hz=200.0)


@dataclass
class ConsoleConfig(Section):
    SECTION: ClassVar[str] = "console"
    host: str = "127.0.0.1"               # HTTP bind address; loopback unless you mean it
    port: int = 8080                      # 0 = any free port (tests)
    allowed_hosts: list[str] = field(default_factory=list)  # extra Host header names ("*": any)
    token: str = ""                       # off loopback every request needs it; "" = a new one
                                          # each start, printed in the log (loopback: none)
    drive: bool = False                   # the page drives the robot (browser backend)
    input_stale_s: float = 0.25           # browser input older than this -> cmd_vel zero
    keyboard_deflection: float = 0.6      # a held key moves the virtual handle this far (0..1)
    device: DeviceConfig = field(default_factory=_browser_device)  # mapping + cmd_vel safety
    camera_stale_s: float = 1.0           # per-stream "down" thresholds (since last message)
    saliency_stale_s: float = 2.0
    odom_stale_s: float = 0.5
    occupancy_stale_s: float = 3.0
    attentiveness_stale_s: float = 1.5
    force_stale_s: float = 0.5
    device_stale_s: float = 0.5
    cmd_vel_stale_s: float = 0.5
    map_view_m: float = 10.0              # side of the top-down view around the robot
    map_px: int = 480                     # top-down image side
    jpeg_quality: int = 80
    overlay_alpha: float = 0.5            # saliency overlay opacity
    sim_query_period_s: float = 2.0       # ask config/sim for the geometry until it is known

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
        check_range(s, "port", self.port, 0, 65535)
        if self.token and not _TOKEN_RE.match(self.token):
            raise ValueError(f"{s}.token: 12-256 characters from A-Z a-z 0-9 . _ ~ + / = - "
                             f"(got {len(self.token)} characters)")
        check_positive(s, "input_stale_s", self.input_stale_s)
        check_range(s, "keyboard_deflection", self.keyboard_deflection, 0.0, 1.0)
        for name in ("camera_stale_s", "saliency_stale_s", "odom_stale_s", "occupancy_stale_s",
                     "attentiveness_stale_s", "force_stale_s", "device_stale_s",
                     "cmd_vel_stale_s", "map_view_m", "sim_query_period_s"):
            check_positive(s, name, getattr(self, name))
        check_range(s, "map_px", self.map_px, 64, 2048)
        check_range(s, "jpeg_quality", self.jpeg_quality, 10, 100)
        check_range(s, "overlay_alpha", self.overlay_alpha, 0.0, 1.0)


_ROS_NAME_RE = re.compile(r"^/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def check_ros_name(section: str, name: str, value) -> None:
    """A fully qualified ROS 2 topic or namespace name: ``/a/b_c`` (or ``/`` for a namespace)."""
    if not isinstance(value, str) or not (value == "/" and name.endswith("namespace")
                                          or _ROS_NAME_RE.match(value)):
        raise ValueError(f"{section}.{name}: must be a ROS name like '/odom' (got {value!r})")


@dataclass
class Ros2Config(Section):
    """ROS 2 bridge (services/ros2): topic names, distro, domain and mapping mode."""

    SECTION: ClassVar[str] = "ros2"
    mapping: str = "rmw_zenoh"            # rmw_zenoh | ros2dds (zenoh-bridge-ros2dds, key = topic)
    distro: str = "jazzy"                 # type hashes published with: jazzy | kilted | humble
    domain_id: int = 0                    # ROS_DOMAIN_ID (rmw_zenoh keys start with it)
    ros2dds_namespace: str = "/"          # the ros2dds bridge's `namespace` setting
    node_name: str = "ame_bridge"         # as `ros2 node list` shows it
    node_namespace: str = "/"
    # into AME
    odom_topic: str = "/odom"
    color_topic: str = "/camera/camera/color/image_raw"
    depth_topic: str = "/camera/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "/camera/camera/color/camera_info"
    pair_tolerance_s: float = 0.015       # colour and depth stamps closer than this are a pair
    max_frame_rate_hz: float = 10.0       # camera/rgbd at most this often (AME rate); 0 = all
    depth_min_m: float = 0.0              # depth outside [min, max] becomes 0 (no return)
    depth_max_m: float = 20.0
    # out of AME
    cmd_vel_topic: str = "/cmd_vel"
    cmd_vel_type: str = "Twist"           # Twist | TwistStamped
    base_frame_id: str = "base_link"      # frame of TwistStamped and WrenchStamped
    world_frame_id: str = "odom"          # frame of the OccupancyGrids (AME's world = odometry's)
    cmd_stale_s: float = 0.2              # no AME cmd_vel for this long -> one zero Twist
    occupancy_topic: str = "/ame/occupancy"
    attentiveness_topic: str = "/ame/attentiveness"
    map_period_s: float = 0.5             # each grid at most this often (>= 0.5 s: <= 2 Hz)
    force_topic: str = "/ame/haptic_force"
    force_rate_hz: float = 50.0           # WrenchStamped at most this often (haptics runs 1 kHz)
    # a SLAM system's map and pose (docs/ros2.md, "A SLAM system's map and pose")
    map_topic: str = "/map"               # nav_msgs/OccupancyGrid -> map/occupancy; "" = off
    map_resolution_m: float = 0.02        # resampled onto AME cells of this side; 0 = as sent
    max_map_cells: int = 16_000_000       # larger grids (before or after resampling) refused
    map_window_m: float = 20.0            # resampled: only this square around the robot; 0 = all
    pose_source: str = "odom"             # odom: /odom as is | tf: map->base_link from /tf
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"
    map_frame_id: str = "map"             # pose_source tf: the root of the pose and AME's world
    tf_max_age_s: float = 0.5             # a tf link this much older than the rest: no pose

    def validate(self):
        s = self.SECTION
        check_choice(s, "mapping", self.mapping, ("rmw_zenoh", "ros2dds"))
        check_choice(s, "distro", self.distro, ("jazzy", "kilted", "humble"))
        check_range(s, "domain_id", self.domain_id, 0, 232)
        for name in ("ros2dds_namespace", "node_namespace", "odom_topic", "color_topic",
                     "depth_topic", "camera_info_topic", "cmd_vel_topic", "occupancy_topic",
                     "attentiveness_topic", "force_topic"):
            check_ros_name(s, name, getattr(self, name))
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$", self.node_name or ""):
            raise ValueError(f"{s}.node_name: must be a ROS node name like 'ame_bridge' "
                             f"(got {self.node_name!r})")
        check_range(s, "pair_tolerance_s", self.pair_tolerance_s, 1e-4, 1.0)
        check_positive(s, "max_frame_rate_hz", self.max_frame_rate_hz, allow_zero=True)
        check_positive(s, "depth_min_m", self.depth_min_m, allow_zero=True)
        if not _num_ok(self.depth_max_m) or self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m!r})")
        check_choice(s, "cmd_vel_type", self.cmd_vel_type, ("Twist", "TwistStamped"))
        check_range(s, "cmd_stale_s", self.cmd_stale_s, 0.01, 5.0)
        check_range(s, "map_period_s", self.map_period_s, 0.5, 3600.0)
        check_range(s, "force_rate_hz", self.force_rate_hz, 0.1, 1000.0)
        for name in ("base_frame_id", "world_frame_id"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"{s}.{name}: must be a frame name (got {getattr(self, name)!r})")
        self._validate_slam()

    def _validate_slam(self):
        s = self.SECTION
        if self.map_topic != "":
            check_ros_name(s, "map_topic", self.map_topic)
            if self.map_topic in (self.occupancy_topic, self.attentiveness_topic):
                raise ValueError(f"{s}.map_topic: must differ from the topics AME publishes "
                                 f"(got {self.map_topic!r})")
        for name in ("tf_topic", "tf_static_topic"):
            check_ros_name(s, name, getattr(self, name))
        if self.map_resolution_m != 0:
            check_range(s, "map_resolution_m", self.map_resolution_m, 0.002, 1.0)
        check_range(s, "max_map_cells", self.max_map_cells, 1, 64_000_000)
        check_positive(s, "map_window_m", self.map_window_m, allow_zero=True)
        check_choice(s, "pose_source", self.pose_source, ("odom", "tf"))
        if not isinstance(self.map_frame_id, str) or not self.map_frame_id:
            raise ValueError(f"{s}.map_frame_id: must be a frame name (got {self.map_frame_id!r})")
        check_range(s, "tf_max_age_s", self.tf_max_age_s, 0.01, 60.0)

    def ame_world_frame(self) -> str:
        """The frame AME's world is in: the SLAM map (pose_source tf) or the odometry's."""
        return self.map_frame_id if self.pose_source == "tf" else self.world_frame_id


@dataclass
class CameraConfig(Section):
    """RealSense RGB-D camera service (services/camera)."""

    SECTION: ClassVar[str] = "camera"
    backend: str = "realsense"            # realsense (pyrealsense2, extra `ame[realsense]`)
    serial: str = ""                      # a device's serial number; "" = the first one
    width_px: int = 640
    height_px: int = 480
    stream_rate_hz: int = 30              # the sensor's frame rate
    publish_rate_hz: float = 10.0         # camera/rgbd rate (the AME rate)
    depth_min_m: float = 0.0              # depth outside [min, max] becomes 0 (no return)
    depth_max_m: float = 9.0              # L515/D4xx useful range
    frame_timeout_s: float = 1.0          # no frameset for this long -> device lost, retry
    retry_period_s: float = 2.0           # between attempts to reopen a lost device
    playback_path: str = ""               # replay a .bag instead of a device (--playback)
    playback_realtime: bool = True        # replay at the recorded pace
    record_path: str = ""                 # also record the device to this .bag (--record)

    def validate(self):
        s = self.SECTION
        check_choice(s, "backend", self.backend, ("realsense",))
        check_range(s, "width_px", self.width_px, 16, 4096)
        check_range(s, "height_px", self.height_px, 16, 4096)
        check_range(s, "stream_rate_hz", self.stream_rate_hz, 1, 300)
        check_range(s, "publish_rate_hz", self.publish_rate_hz, 0.1, 300.0)
        check_positive(s, "depth_min_m", self.depth_min_m, allow_zero=True)
        if not _num_ok(self.depth_max_m) or self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m!r})")
        check_positive(s, "frame_timeout_s", self.frame_timeout_s)
        check_positive(s, "retry_period_s", self.retry_period_s)
        if self.playback_path and self.record_path:
            raise ValueError(f"{s}.record_path: cannot record while playing back "
                             f"(got playback_path {self.playback_path!r})")


@dataclass
class FoxgloveConfig(Section):
    """``ame foxglove``: the AME keys served live to Foxglove (see docs/foxglove.md)."""

    SECTION: ClassVar[str] = "foxglove"
    host: str = "127.0.0.1"               # WebSocket bind address; loopback unless you mean it
    port: int = 8765                      # Foxglove's default; 0 = any free port (tests)
    camera_format: str = "jpeg"           # jpeg -> CompressedImage, raw -> RawImage rgb8
    jpeg_quality: int = 80
    overlay_alpha: float = 0.5            # saliency blended over the camera frame
    arrow_m_per_n: float = 0.1            # force arrow length in the 3-D view per newton
    camera_max_hz: float = 10.0           # rate bounds per Foxglove channel (newest wins)
    saliency_max_hz: float = 10.0
    map_max_hz: float = 2.0
    force_max_hz: float = 50.0
    tf_max_hz: float = 50.0
    health_period_s: float = 0.5          # /ame/health and "quiet" status messages
    camera_stale_s: float = 1.0           # a stream with no message this long is shown quiet
    saliency_stale_s: float = 2.0
    odom_stale_s: float = 0.5
    occupancy_stale_s: float = 3.0
    attentiveness_stale_s: float = 1.5
    force_stale_s: float = 0.5
    message_backlog: int = 64             # per-client queue; the oldest data is dropped first

    def validate(self):
        s = self.SECTION
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"{s}.host: must be an address such as 127.0.0.1 (got {self.host!r})")
        check_range(s, "port", self.port, 0, 65535)
        check_choice(s, "camera_format", self.camera_format, ("jpeg", "raw"))
        check_range(s, "jpeg_quality", self.jpeg_quality, 10, 100)
        check_range(s, "overlay_alpha", self.overlay_alpha, 0.0, 1.0)
        check_positive(s, "arrow_m_per_n", self.arrow_m_per_n)
        for name in ("camera_max_hz", "saliency_max_hz", "map_max_hz", "force_max_hz",
                     "tf_max_hz", "health_period_s", "camera_stale_s", "saliency_stale_s",
                     "odom_stale_s", "occupancy_stale_s", "attentiveness_stale_s",
                     "force_stale_s"):
            check_positive(s, name, getattr(self, name))
        check_range(s, "message_backlog", self.message_backlog, 1, 100_000)


@dataclass
class RouterConfig(Section):
    SECTION: ClassVar[str] = "router"


@dataclass
class EmptyConfig(Section):
    """For services without parameters of their own (tools, tests)."""

    SECTION: ClassVar[str] = "service"


# --------------------------------------------------------------------------- loading


def _coerce(section: str, name: str, tp, value):
    """Check ``value`` against the annotation ``tp`` (a small, strict subset of typing)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(section, name, args[0], value)
    if dataclasses.is_dataclass(tp):
        return build_section(tp, value, prefix=f"{section}.{name}")
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{section}.{name}: must be true or false (got {value!r})")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{section}.{name}: must be an integer (got {value!r})")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{section}.{name}: must be a number (got {value!r})")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{section}.{name}: must be a string (got {value!r})")
        return value
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{section}.{name}: must be a list (got {value!r})")
        (item_tp,) = typing.get_args(tp) or (Any,)
        if item_tp is Any:
            return list(value)
        return [_coerce(section, f"{name}[{k}]", item_tp, v) for k, v in enumerate(value)]
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{section}.{name}: must be an object (got {value!r})")
        return dict(value)
    return value


def build_section(cls, values: dict | None, prefix: str | None = None):
    """A validated ``cls`` from a plain dict; unknown keys are errors."""
    section = prefix or cls.SECTION
    values = dict(values or {})
    if not isinstance(values, dict):
        raise ValueError(f"{section}: must be an object (got {values!r})")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"{section}.{unknown[0]}: unknown field (known: {sorted(names)})")
    kwargs = {k: _coerce(section, k, hints[k], v) for k, v in values.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{section}: {exc}") from None


def read_json5(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"config: cannot read {path}: {exc.strerror}") from None
    try:
        data = json5.loads(text)
    except ValueError as exc:
        raise ValueError(f"config: {path} is not valid json5: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"config: {path} must hold an object at the top level")
    return data


def load_service_config(cls, path: str | Path | None = None, overrides: dict | None = None,
                        runtime_overrides: dict | None = None):
    """Read a service config file; returns ``(service_cfg, runtime_cfg)``.

    ``overrides`` replace fields of the service section, ``runtime_overrides``
    fields of :class:`RuntimeConfig` (the command-line flags).
    """
    data = read_json5(path) if path else {}
    allowed = {"robot", "zenoh", "runtime", cls.SECTION}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown top-level key in {path} "
                         f"(allowed: {sorted(allowed)})")
    section = dict(data.get(cls.SECTION) or {})
    section.update(overrides or {})
    service_cfg = build_section(cls, section)

    runtime = dict(data.get("runtime") or {})
    if "robot" in data:
        runtime["robot"] = data["robot"]
    if "zenoh" in data:
        runtime["zenoh"] = data["zenoh"]
    runtime.update({k: v for k, v in (runtime_overrides or {}).items() if v is not None})
    return service_cfg, build_section(RuntimeConfig, runtime)
