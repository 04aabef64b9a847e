"""CDR for the bridge's ROS 2 messages through rosbags' typestores (Humble, Jazzy, Kilted).

No serialiser is written here: ``rosbags`` (pure Python, the extra ``ame[ros2]``) holds the
standard message definitions and does the CDR. This module only checks the 4-byte
encapsulation header, wraps every failure in one :class:`CdrError`, and builds the
outgoing messages from plain values.
"""

from __future__ import annotations

import numpy as np

try:
    from rosbags.typesys import Stores, get_typestore
except ImportError as exc:  # pragma: no cover - exercised where rosbags is missing
    raise ImportError("the ROS 2 bridge needs rosbags: pip install 'ame[ros2]'") from exc

# Encapsulation kinds (OMG DDS-XTypes 7.6.3.1.2) ROS 2 messages use: plain CDR, big or
# little endian. Parameter lists and XCDR2 are not what a ROS 2 publisher sends.
CDR_BE, CDR_LE = b"\x00\x00", b"\x00\x01"
MAX_CDR_BYTES = 64 * 1024 * 1024

_STORES = {"jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED, "humble": Stores.ROS2_HUMBLE}


class CdrError(ValueError):
    """A payload that is not a CDR-encoded message of the expected type."""


class Codec:
    """Decode and encode ROS 2 messages of one distro."""

    def __init__(self, distro: str = "jazzy"):
        if distro not in _STORES:
            raise ValueError(f"distro {distro!r}: expected one of {sorted(_STORES)}")
        self.distro = distro
        self.store = get_typestore(_STORES[distro])
        self.T = self.store.types

    def decode(self, ros_type: str, payload: bytes):
        if len(payload) < 4:
            raise CdrError(f"{ros_type}: {len(payload)} bytes, shorter than the CDR header")
        if len(payload) > MAX_CDR_BYTES:
            raise CdrError(f"{ros_type}: {len(payload)} bytes is too large")
        head = bytes(payload[:2])
        if head not in (CDR_BE, CDR_LE):
            raise CdrError(
                f"{ros_type}: encapsulation 0x{head.hex()} is not plain CDR (0x0000 or 0x0001)"
            )
        try:
            return self.store.deserialize_cdr(bytes(payload), ros_type)
        except Exception as exc:  # rosbags raises several types for bad bytes
            raise CdrError(f"{ros_type}: {exc.__class__.__name__}: {exc}") from None

    def encode(self, ros_type: str, msg) -> bytes:
        return bytes(self.store.serialize_cdr(msg, ros_type))

    # -- builders of the outgoing messages
    def header(self, sec: int, nanosec: int, frame_id: str):
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int(nanosec)),
            frame_id=frame_id,
        )

    def vector3(self, x=0.0, y=0.0, z=0.0):
        return self.T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def twist(self, v: float, w: float):
        return self.T["geometry_msgs/msg/Twist"](linear=self.vector3(v), angular=self.vector3(z=w))

    def twist_stamped(self, v: float, w: float, sec: int, nanosec: int, frame_id: str):
        return self.T["geometry_msgs/msg/TwistStamped"](
            header=self.header(sec, nanosec, frame_id), twist=self.twist(v, w)
        )

    def wrench_stamped(self, fx: float, fy: float, sec: int, nanosec: int, frame_id: str):
        return self.T["geometry_msgs/msg/WrenchStamped"](
            header=self.header(sec, nanosec, frame_id),
            wrench=self.T["geometry_msgs/msg/Wrench"](
                force=self.vector3(fx, fy), torque=self.vector3()
            ),
        )

    def occupancy_grid(self, grid, sec: int, nanosec: int, frame_id: str):
        T = self.T
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=grid.origin_xy[0], y=grid.origin_xy[1], z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        info = T["nav_msgs/msg/MapMetaData"](
            map_load_time=T["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int(nanosec)),
            resolution=float(grid.resolution_m),
            width=int(grid.width),
            height=int(grid.height),
            origin=pose,
        )
        return T["nav_msgs/msg/OccupancyGrid"](
            header=self.header(sec, nanosec, frame_id),
            info=info,
            data=np.asarray(grid.data, dtype=np.int8),
        )
