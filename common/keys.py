"""Every Zenoh key expression AME uses, built from the robot id.

Services never write literal keys: they take them from :class:`Keys`, so a
second robot on the same network is one ``--robot`` flag away.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "ame"
_ROBOT_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
_SERVICE_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_robot_id(robot: str) -> str:
    if not isinstance(robot, str) or not _ROBOT_RE.match(robot):
        raise ValueError(f"robot: must be 1-64 letters, digits, '_' or '-' (got {robot!r})")
    return robot


def check_service_name(name: str) -> str:
    if not isinstance(name, str) or not _SERVICE_RE.match(name):
        raise ValueError(f"service: must be 1-64 letters, digits, '_' or '-' (got {name!r})")
    return name


@dataclass(frozen=True)
class Keys:
    robot: str = "satyrr"

    def __post_init__(self):
        check_robot_id(self.robot)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    def _k(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    # sensors
    @property
    def camera_rgbd(self) -> str:
        return self._k("camera/rgbd")

    @property
    def odom(self) -> str:
        return self._k("odom")

    # perception and maps
    @property
    def saliency(self) -> str:
        return self._k("saliency")

    @property
    def map_visible(self) -> str:
        return self._k("map/visible")

    @property
    def map_occupancy(self) -> str:
        return self._k("map/occupancy")

    @property
    def map_attentiveness(self) -> str:
        return self._k("map/attentiveness")

    @property
    def operator_gaze(self) -> str:
        return self._k("operator/gaze")

    # haptics and device
    @property
    def haptics_force(self) -> str:
        return self._k("haptics/force")

    @property
    def haptics_mode(self) -> str:
        return self._k("haptics/mode")

    @property
    def device_state(self) -> str:
        return self._k("device/state")

    @property
    def cmd_vel(self) -> str:
        return self._k("cmd_vel")

    # simulation
    @property
    def sim_events(self) -> str:
        return self._k("sim/events")

    @property
    def sim_control(self) -> str:
        return self._k("sim/control")

    # bookkeeping
    def alive(self, service: str) -> str:
        return self._k(f"alive/{check_service_name(service)}")

    @property
    def alive_all(self) -> str:
        return self._k("alive/*")

    def config(self, service: str) -> str:
        return self._k(f"config/{check_service_name(service)}")

    @property
    def config_all(self) -> str:
        return self._k("config/*")

    @property
    def everything(self) -> str:
        return self._k("**")

    def service_of(self, key: str) -> str:
        """The service name at the end of an ``alive/`` or ``config/`` key."""
        return key.rsplit("/", 1)[-1]
