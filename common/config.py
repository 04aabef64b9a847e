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

from common.keys import check_robot_id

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


class Section:
    """Mixin for config dataclasses: ``SECTION`` names it, ``validate`` checks it."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:  # overridden where there is more to check
        pass

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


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


@dataclass
class SaliencyConfig(Section):
    SECTION: ClassVar[str] = "saliency"
    k_m: float = 0.5                  # image-saliency weight (paper: 0.5)
    k_d: float = 0.5                  # depth-saliency weight (paper: 0.5)
    depth_min_m: float = 0.25         # L515 valid range
    depth_max_m: float = 9.0
    depth_min_span_m: float = 0.2     # eq. 1 denominator floor: flat depth -> S_d = 0
    start_level: int = 0              # pyramid from the frame resized to this level (0: faithful)
    peak_floor: float = 0.01          # raw S that maps to 1; blank frames stay below it
    orientation_gain: float = 20.0    # fixed orientation conspicuity gain (docs/saliency.md)
    min_map_side_px: int = 24         # small frames are upsampled until the scale-4 map is this big

    def validate(self):
        s = self.SECTION
        check_range(s, "k_m", self.k_m, 0.0, 1.0)
        check_range(s, "k_d", self.k_d, 0.0, 1.0)
        if abs(self.k_m + self.k_d - 1.0) > 1e-9:
            raise ValueError(f"{s}.k_m: k_m + k_d must be 1 (got {self.k_m} + {self.k_d})")
        check_positive(s, "depth_min_m", self.depth_min_m)
        check_positive(s, "depth_max_m", self.depth_max_m)
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m})")
        check_positive(s, "depth_min_span_m", self.depth_min_span_m)
        check_choice(s, "start_level", self.start_level, (0, 1, 2))
        check_positive(s, "peak_floor", self.peak_floor)
        check_positive(s, "orientation_gain", self.orientation_gain)
        check_range(s, "min_map_side_px", self.min_map_side_px, 1, 256)


@dataclass
class EyetrackerConfig(Section):
    SECTION: ClassVar[str] = "eyetracker"
    source: str = "sim"               # sim | csv | pupil | operator (simulated operator's gaze)
    csv_path: str = ""                # csv rows t,x,y,confidence (norm_pos, origin bottom-left)
    csv_loop: bool = True             # csv source: start again at the end
    pupil_address: str = "127.0.0.1"  # Pupil Capture's Pupil Remote
    pupil_port: int = 50020
    surface_name: str = "screen"      # surface tracker surface = the operator's screen
    confidence_min: float = 0.6       # gaze below this confidence counts as lost
    fovea_sigma_deg: float = 2.0      # foveal Gaussian sigma, degrees of visual angle
    gaze_timeout_s: float = 0.2       # no gaze sample newer than this -> gaze lost
    sim_rate_hz: float = 120.0        # sim source: sample rate
    sim_period_s: float = 8.0         # sim source: one loop of the Lissajous scan path
    sim_blink_every_s: float = 0.0    # sim source: a blink this often (0 = never)
    sim_blink_s: float = 0.15         # sim source: blink length
    fuse_depth: bool = False
    k_m: float = 0.5
    k_d: float = 0.5
    depth_min_m: float = 0.25
    depth_max_m: float = 9.0
    depth_min_span_m: float = 0.2

    def validate(self):
        s = self.SECTION
        check_choice(s, "source", self.source, ("sim", "csv", "pupil", "operator"))
        if self.source == "csv" and not self.csv_path:
            raise ValueError(f"{s}.csv_path: required when source is 'csv' (got '')")
        check_range(s, "confidence_min", self.confidence_min, 0.0, 1.0)
        check_range(s, "fovea_sigma_deg", self.fovea_sigma_deg, 1e-3, 90.0)
        check_positive(s, "gaze_timeout_s", self.gaze_timeout_s)
        check_range(s, "pupil_port", self.pupil_port, 1, 65535)
        check_positive(s, "sim_rate_hz", self.sim_rate_hz)
        check_positive(s, "sim_period_s", self.sim_period_s)
        check_positive(s, "sim_blink_every_s", self.sim_blink_every_s, allow_zero=True)
        check_positive(s, "sim_blink_s", self.sim_blink_s)
        check_range(s, "k_m", self.k_m, 0.0, 1.0)
        check_range(s, "k_d", self.k_d, 0.0, 1.0)
        if abs(self.k_m + self.k_d - 1.0) > 1e-9:
            raise ValueError(f"{s}.k_m: k_m + k_d must be 1 (got {self.k_m} + {self.k_d})")
        check_positive(s, "depth_min_m", self.depth_min_m)
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError(f"{s}.depth_max_m: must exceed depth_min_m (got {self.depth_max_m})")
        check_positive(s, "depth_min_span_m", self.depth_min_span_m)


@dataclass
class MapperConfig(Section):
    SECTION: ClassVar[str] = "mapper"
    resolution_m: float = 0.02                    # beta (paper: 2 cm)
    floor_tolerance_m: float = 0.03               # points below this height count as floor
    min_height_m: float = 0.0                     # ground plane
    max_height_m: float = 1.2                     # robot height
    base_T_camera: list[float] = field(default_factory=lambda: [
        0.0, 0.0, 1.0, 0.08,
        -1.0, 0.0, 0.0, 0.0,
        0.0, -1.0, 0.0, 0.9,
        0.0, 0.0, 0.0, 1.0])                      # base->camera extrinsic, row-major 4x4
    odom_gap_max_s: float = 0.1
    join_timeout_s: float = 0.5
    join_buffer: int = 8
    occupancy_period_s: float = 0.5
    log_odds_hit: float = 0.85
    log_odds_miss: float = -0.4
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    occupied_threshold: float = 0.6
    free_threshold: float = -0.4
    max_ray_m: float = 9.0                        # depth beyond this is ignored
    min_range_m: float = 0.05                     # depth below this is "no return"
    max_rays: int = 256                           # free-space rays traced per frame
    occupancy_window_m: float = 20.0              # side of the published window; 0 = whole map
    max_query_cells: int = 12_000_000             # larger get replies are refused
    max_extent_m: float = 2000.0                  # largest side of the mapped area
    saliency_source: str = ""                     # only SaliencyMaps of this source; "" = any
    clock_jump_back_s: float = 1.0                # a frame this far before the last = clock reset
    occupancy_source: str = "mapper"              # mapper: built here | external: a SLAM's
                                                  # map (ROS 2 bridge); no occupancy from here

    def validate(self):
        s = self.SECTION
        check_range(s, "resolution_m", self.resolution_m, 0.002, 1.0)
        check_positive(s, "floor_tolerance_m", self.floor_tolerance_m, allow_zero=True)
        if self.max_height_m <= self.min_height_m + self.floor_tolerance_m:
            raise ValueError(f"{s}.max_height_m: must exceed min_height_m + floor_tolerance_m "
                             f"(got {self.max_height_m})")
        if len(self.base_T_camera) != 16 or not all(_num_ok(v) for v in self.base_T_camera):
            raise ValueError(f"{s}.base_T_camera: must be 16 finite numbers (row-major 4x4)")
        check_positive(s, "odom_gap_max_s", self.odom_gap_max_s)
        check_positive(s, "join_timeout_s", self.join_timeout_s)
        check_range(s, "join_buffer", self.join_buffer, 1, 1024)
        check_positive(s, "occupancy_period_s", self.occupancy_period_s)
        check_positive(s, "max_ray_m", self.max_ray_m)
        check_positive(s, "min_range_m", self.min_range_m)
        if self.max_ray_m <= self.min_range_m:
            raise ValueError(f"{s}.max_ray_m: must exceed min_range_m (got {self.max_ray_m})")
        check_range(s, "max_rays", self.max_rays, 0, 100_000)
        check_positive(s, "occupancy_window_m", self.occupancy_window_m, allow_zero=True)
        check_range(s, "max_query_cells", self.max_query_cells, 1, 16_000_000)
        check_positive(s, "max_extent_m", self.max_extent_m)
        check_positive(s, "clock_jump_back_s", self.clock_jump_back_s)
        if not isinstance(self.saliency_source, str) or len(self.saliency_source) > 64:
            raise ValueError(f"{s}.saliency_source: must be a short string "
                             f"(got {self.saliency_source!r})")
        check_choice(s, "occupancy_source", self.occupancy_source, ("mapper", "external"))


@dataclass
class MemoryConfig(Section):
    SECTION: ClassVar[str] = "memory"
    encoding_scale: float = 50.0      # c (paper: 50), per step_s
    decay_rate: float = 0.04          # D (paper: 0.04), per step_s
    step_s: float = 0.1               # the paper's 10 Hz step
    publish_period_s: float = 0.1
    window_m: float = 8.0             # side of the published window around the robot
    snapshot_path: str = ""           # "" = no persistence
    snapshot_period_s: float = 10.0
    resolution_m: float = 0.02        # beta; VisibleCells of another resolution are rejected
    max_encode_dt_s: float = 0.5      # encoding interval cap for one update (after a pause)
    clock_jump_back_s: float = 1.0    # a stamp this far before map time = source clock reset
    position_source: str = "auto"     # robot position: "visible" (camera_xy), "odom", "auto"
    max_query_cells: int = 12_000_000 # larger get replies are refused
    max_extent_m: float = 2000.0      # largest side of the explored area

    def validate(self):
        s = self.SECTION
        check_positive(s, "encoding_scale", self.encoding_scale, allow_zero=True)
        check_range(s, "decay_rate", self.decay_rate, 0.0, 1.0)
        check_positive(s, "step_s", self.step_s)
        check_positive(s, "publish_period_s", self.publish_period_s)
        check_positive(s, "window_m", self.window_m)
        check_positive(s, "snapshot_period_s", self.snapshot_period_s)
        check_range(s, "resolution_m", self.resolution_m, 0.002, 1.0)
        check_positive(s, "max_encode_dt_s", self.max_encode_dt_s)
        check_positive(s, "clock_jump_back_s", self.clock_jump_back_s)
        check_choice(s, "position_source", self.position_source, ("auto", "visible", "odom"))
        check_range(s, "max_query_cells", self.max_query_cells, 1, 16_000_000)
        check_positive(s, "max_extent_m", self.max_extent_m)


@dataclass
class HapticsConfig(Section):
    SECTION: ClassVar[str] = "haptics"
    mode: str = "amgpf"
    gamma: float = 0.65               # paper: 0.65
    n: float = 1.0                    # risk emphasis (paper: 1)
    t_safe_s: float = 2.0
    d_safe_m: float = 1.0
    alpha: float = 0.3                # calibrated: GPF ~10 N at a working-area centre
    gain: float = 1.5                 # G (see docs/haptics.md, calibration)
    force_scale_n: float = 19.67      # ame calibrate: GPF 10 N at the areas (calibration.json)
    footprint_radius_m: float = 0.25  # robot footprint: a disc (wheels at +-0.24 m)
    min_distance_m: float = 0.01      # d_i lower bound (cells inside the footprint)
    obstacle_radius_m: float = 1.5    # O: occupied cells within this of the robot
    occupied_threshold: int = 50      # occupancy value counted as an obstacle
    extraction_margin_m: float = 0.5  # extra radius extracted per map, re-extract after margin/2
    cap_amgpf_to_gpf: bool = False    # bound |AMGPF| by |GPF| (not in the paper)
    rate_hz: float = 1000.0
    realtime_priority: int = 0        # >0: SCHED_FIFO priority for the loop thread (Linux)
    odom_stale_s: float = 0.1
    attentiveness_stale_s: float = 0.5
    occupancy_stale_s: float = 2.0

    def validate(self):
        s = self.SECTION
        check_choice(s, "mode", self.mode, ("amgpf", "gpf", "lh"))
        if not _num_ok(self.gamma) or not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"{s}.gamma: must be in [0, 1] (got {self.gamma!r})")
        check_positive(s, "n", self.n, allow_zero=True)
        for name in ("t_safe_s", "d_safe_m", "gain", "force_scale_n", "obstacle_radius_m",
                     "rate_hz", "odom_stale_s", "attentiveness_stale_s", "occupancy_stale_s",
                     "min_distance_m", "extraction_margin_m"):
            check_positive(s, name, getattr(self, name))
        check_positive(s, "alpha", self.alpha, allow_zero=True)
        check_positive(s, "footprint_radius_m", self.footprint_radius_m, allow_zero=True)
        check_range(s, "occupied_threshold", self.occupied_threshold, 1, 100)
        check_range(s, "realtime_priority", self.realtime_priority, 0, 99)


@dataclass
class DeviceConfig(Section):
    SECTION: ClassVar[str] = "device"
    backend: str = "sim-falcon"       # sim-falcon | nifalcon | keyboard
    rate_hz: float = 1000.0
    cmd_rate_hz: float = 100.0
    deadband_m: float = 0.005
    workspace_m: float = 0.05
    max_linear_mps: float = 0.6
    max_angular_radps: float = 1.0
    max_force_n: float = 9.0
    centering_stiffness_npm: float = 60.0   # LH averages 2.4 N (paper), docs/study.md
    centering_damping_nspm: float = 2.0
    z_damping_nspm: float = 20.0
    repulsion_gain: float = 1.0       # robot-frame repulsion (N) -> device axes (N)
    force_stale_s: float = 0.1
    device_stale_s: float = 0.05
    require_force: bool = True        # cmd_vel stays 0 without a fresh force stream
    unsafe_force_status: list[str] = field(default_factory=lambda: ["no_odom", "stale_odom"])
    sim_script: str = "idle"          # sim-falcon operator: idle | forward | turn | square
    sim_replay_path: str = ""         # CSV t_s,x_m,y_m,z_m; overrides sim_script
    sim_loop: bool = False
    hand_stiffness_npm: float = 200.0
    hand_damping_nspm: float = 5.0
    hand_mass_kg: float = 0.3
    nifalcon_index: int = 0
    nifalcon_firmware: str = ""       # path to novint.bin (needed after power-on)
    nifalcon_library: str = ""        # path to libame_falcon.so; "" = search
    nifalcon_z_center_m: float = 0.11
    nifalcon_axis_signs: list[float] = field(default_factory=lambda: [-1.0, -1.0, 1.0])
    keyboard_readout_hz: float = 5.0
    realtime_priority: int = 0        # >0: SCHED_FIFO priority for the I/O thread (Linux)

    def validate(self):
        s = self.SECTION
        check_choice(s, "backend", self.backend, ("sim-falcon", "nifalcon", "keyboard"))
        for name in ("rate_hz", "cmd_rate_hz", "workspace_m", "max_linear_mps",
                     "max_angular_radps", "max_force_n", "force_stale_s", "device_stale_s",
                     "hand_stiffness_npm", "hand_mass_kg", "keyboard_readout_hz"):
            check_positive(s, name, getattr(self, name))
        for name in ("deadband_m", "centering_stiffness_npm", "centering_damping_nspm",
                     "z_damping_nspm", "repulsion_gain", "hand_damping_nspm"):
            check_positive(s, name, getattr(self, name), allow_zero=True)
        if self.deadband_m >= self.workspace_m:
            raise ValueError(f"{s}.deadband_m: must be below workspace_m (got {self.deadband_m})")
        check_choice(s, "sim_script", self.sim_script, ("idle", "forward", "turn", "square"))
        check_range(s, "nifalcon_index", self.nifalcon_index, 0, 15)
        check_range(s, "realtime_priority", self.realtime_priority, 0, 99)
        if len(self.nifalcon_axis_signs) != 3 or any(v not in (-1.0, 1.0)
                                                     for v in self.nifalcon_axis_signs):
            raise ValueError(f"{s}.nifalcon_axis_signs: must be three of +1/-1 "
                             f"(got {self.nifalcon_axis_signs!r})")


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
