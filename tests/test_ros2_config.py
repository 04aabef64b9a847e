"""The shipped ROS 2 / camera configs and the robot-ros2 profile load, and bad values name
their field."""

from __future__ import annotations

import json

import pytest

from ame.launcher import load_profile, resolve_profile_path
from common import config as C
from services.camera.config import CameraConfig
from services.device.config import DeviceConfig
from services.haptics.config import HapticsConfig
from services.mapper.config import MapperConfig
from services.memory.config import MemoryConfig
from services.ros2.config import Ros2Config
from services.saliency.config import SaliencyConfig

ROOT = C.Path(__file__).resolve().parent.parent


def test_shipped_configs_are_the_defaults():
    assert C.load_service_config(Ros2Config, ROOT / "deploy/config/ros2.json5")[0] == Ros2Config()
    assert (
        C.load_service_config(CameraConfig, ROOT / "deploy/config/camera.json5")[0]
        == CameraConfig()
    )
    for cls in (Ros2Config, CameraConfig):
        assert C.build_section(cls, cls().to_dict()) == cls()


@pytest.mark.parametrize(
    "cls,values,needle",
    [
        (Ros2Config, {"mapping": "dds"}, "ros2.mapping"),
        (Ros2Config, {"distro": "iron"}, "ros2.distro"),
        (Ros2Config, {"odom_topic": "odom"}, "ros2.odom_topic"),
        (Ros2Config, {"cmd_vel_topic": "/a//b"}, "ros2.cmd_vel_topic"),
        (Ros2Config, {"map_period_s": 0.2}, "ros2.map_period_s"),  # > 2 Hz refused
        (Ros2Config, {"domain_id": 300}, "ros2.domain_id"),
        (Ros2Config, {"cmd_vel_type": "Twist3"}, "ros2.cmd_vel_type"),
        (Ros2Config, {"node_name": "ame-bridge"}, "ros2.node_name"),
        (CameraConfig, {"publish_rate_hz": 0}, "camera.publish_rate_hz"),
        (CameraConfig, {"playback_path": "a.bag", "record_path": "b.bag"}, "camera.record_path"),
    ],
)
def test_errors_name_the_field(cls, values, needle):
    with pytest.raises(ValueError, match=needle):
        C.build_section(cls, values)


def test_robot_ros2_profile_loads_and_every_service_config_is_valid():
    prof = load_profile(resolve_profile_path("robot-ros2"))
    names = [s.name for s in prof.services]
    assert names == ["router", "ros2", "saliency", "mapper", "memory", "haptics", "device"]
    classes = {
        "ros2": Ros2Config,
        "saliency": SaliencyConfig,
        "mapper": MapperConfig,
        "memory": MemoryConfig,
        "haptics": HapticsConfig,
        "device": DeviceConfig,
    }
    for s in prof.services[1:]:
        cmd = s.command
        module = cmd[cmd.index("-m") + 1]
        assert (ROOT / module.replace(".", "/")).is_dir(), module
        over = {}
        for k, arg in enumerate(cmd):
            if arg == "--set":
                name, _, value = cmd[k + 1].partition("=")
                try:  # as parse_service_args reads it
                    over[name] = json.loads(value)
                except json.JSONDecodeError:
                    over[name] = value
        cfg, _ = C.load_service_config(classes[s.name], cmd[cmd.index("--config") + 1], over)
        if s.name == "device":
            assert cfg.backend == "nifalcon"
    ros2 = prof.services[1].command
    assert ros2.count("--connect") == 2  # AME's router and the robot's


def test_robot_ros2_slam_profile_takes_map_and_pose_from_the_slam():
    prof = load_profile(resolve_profile_path("robot-ros2-slam"))
    assert [s.name for s in prof.services] == [
        "router",
        "ros2",
        "saliency",
        "mapper",
        "memory",
        "haptics",
        "device",
    ]
    by_name = {s.name: s.command for s in prof.services}
    classes = {"ros2": Ros2Config, "mapper": MapperConfig, "haptics": HapticsConfig}
    cfgs = {}
    for name, cls in classes.items():
        cmd = by_name[name]
        over = {}
        for k, arg in enumerate(cmd):
            if arg == "--set":
                key, _, value = cmd[k + 1].partition("=")
                try:
                    over[key] = json.loads(value)
                except json.JSONDecodeError:
                    over[key] = value
        cfgs[name], _ = C.load_service_config(cls, cmd[cmd.index("--config") + 1], over)
    assert cfgs["ros2"].pose_source == "tf" and cfgs["ros2"].map_topic == "/map"
    assert cfgs["ros2"].ame_world_frame() == "map"
    assert cfgs["ros2"].map_resolution_m == cfgs["mapper"].resolution_m
    assert cfgs["mapper"].occupancy_source == "external"


@pytest.mark.parametrize(
    "values,needle",
    [
        ({"map_topic": "/ame/occupancy"}, "ros2.map_topic"),
        ({"map_topic": "map"}, "ros2.map_topic"),
        ({"pose_source": "amcl"}, "ros2.pose_source"),
        ({"map_resolution_m": 5.0}, "ros2.map_resolution_m"),
        ({"tf_topic": "tf"}, "ros2.tf_topic"),
        ({"tf_max_age_s": 0}, "ros2.tf_max_age_s"),
        ({"map_frame_id": ""}, "ros2.map_frame_id"),
    ],
)
def test_slam_fields_name_themselves_when_wrong(values, needle):
    with pytest.raises(ValueError, match=needle):
        C.build_section(Ros2Config, values)
    assert C.build_section(Ros2Config, {"map_topic": ""}).map_topic == ""
    with pytest.raises(ValueError, match="mapper.occupancy_source"):
        C.build_section(MapperConfig, {"occupancy_source": "slam"})
