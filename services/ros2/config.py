"""The ROS 2 bridge's section (``ros2``): topic names, distro, domain and mapping
mode.

Registered in :data:`common.config.SECTIONS` when imported; ``ame/sections.py``
lists this module, so the CLI finds the section by its name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

from common.config import Section, check_range, register
from common.params import NON_NEGATIVE, Int, Num, OneOf, param

_ROS_NAME_RE = re.compile(r"^/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def check_ros_name(section: str, name: str, value) -> None:
    """A fully qualified ROS 2 topic or namespace name: ``/a/b_c`` (or ``/`` for a namespace)."""
    if not isinstance(value, str) or not (
        value == "/" and name.endswith("namespace") or _ROS_NAME_RE.match(value)
    ):
        raise ValueError(f"{section}.{name}: must be a ROS name like '/odom' (got {value!r})")


@register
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
