"""A ROS 2 test peer written against a second CDR implementation (pycdr2), not rosbags.

The message layouts below are typed in by hand from the ROS 2 .msg definitions
(builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs, nav_msgs), so that a mistake in
the bridge's CDR path (rosbags) cannot be hidden by the same mistake on the test side.
The peer publishes on rmw_zenoh keys built here from the design document's format, not
with services/ros2/wire.py, except where a test says so.
"""

# no `from __future__ import annotations`: pycdr2 reads the field annotations as types

import struct
from dataclasses import dataclass, field

import pytest

pycdr2 = pytest.importorskip(
    "pycdr2", reason="pycdr2 (extra ame[ros2-test]) is the test peer's independent CDR encoder"
)
from pycdr2 import IdlStruct  # noqa: E402
from pycdr2.types import array, float32, float64, int8, int32, sequence, uint8, uint32  # noqa: E402,E501


@dataclass
class Time(IdlStruct, typename="builtin_interfaces/msg/Time"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs/msg/Header"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs/msg/Vector3"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs/msg/Point"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs/msg/Quaternion"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs/msg/Pose"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs/msg/PoseWithCovariance"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs/msg/Twist"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs/msg/TwistStamped"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs/msg/TwistWithCovariance"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs/msg/Odometry"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Image(IdlStruct, typename="sensor_msgs/msg/Image"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs/msg/RegionOfInterest"):
    x_offset: uint32 = 0
    y_offset: uint32 = 0
    height: uint32 = 0
    width: uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs/msg/CameraInfo"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    distortion_model: str = "plumb_bob"
    d: sequence[float64] = field(default_factory=lambda: [0.0] * 5)
    k: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: array[float64, 9] = field(default_factory=lambda: [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])
    p: array[float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: uint32 = 0
    binning_y: uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs/msg/MapMetaData"):
    map_load_time: Time = field(default_factory=Time)
    resolution: float32 = 0.0
    width: uint32 = 0
    height: uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs/msg/OccupancyGrid"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: sequence[int8] = field(default_factory=list)


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs/msg/Wrench"):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs/msg/WrenchStamped"):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs/msg/Transform"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs/msg/TransformStamped"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs/msg/TFMessage"):
    transforms: sequence[TransformStamped] = field(default_factory=list)


# Jazzy hashes as `ros2 topic info -v` prints them (copied from public logs, not from the
# bridge); Humble's rmw_zenoh writes TypeHashNotSupported.
HASH = {
    "Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "CameraInfo": "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    "Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "OccupancyGrid": "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    "WrenchStamped": "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
    "TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}
PKG = {
    "Odometry": "nav_msgs",
    "Image": "sensor_msgs",
    "CameraInfo": "sensor_msgs",
    "Twist": "geometry_msgs",
    "TwistStamped": "geometry_msgs",
    "OccupancyGrid": "nav_msgs",
    "WrenchStamped": "geometry_msgs",
    "TFMessage": "tf2_msgs",
}


def rmw_key(topic: str, type_name: str, domain: int = 0, type_hash: str | None = None) -> str:
    """``<domain>/<topic without leading />/<pkg>::msg::dds_::<Type>_/<hash>``."""
    h = HASH[type_name] if type_hash is None else type_hash
    return f"{domain}/{topic.lstrip('/')}/{PKG[type_name]}::msg::dds_::{type_name}_/{h}"


def attachment(seq: int, stamp_ns: int, gid: bytes = bytes(range(16))) -> bytes:
    """rmw_zenoh's publisher attachment, packed by hand from the design document."""
    return (
        seq.to_bytes(8, "little", signed=True)
        + stamp_ns.to_bytes(8, "little", signed=True)
        + bytes([len(gid)])
        + gid
    )


def _raw(session):
    """The zenoh.Session under tests.kit.Putter (zenoh-ext wants the session itself)."""
    return getattr(session, "_s", session)


def latched_publisher(session, key: str, depth: int = 1):
    """A transient-local, reliable publisher as rmw_zenoh declares one (zenoh-ext
    AdvancedPublisher: a cache of ``depth`` samples, publisher detection, sporadic heartbeat
    every 500 ms): Nav2's map_server, RTAB-Map's latched /map, a static tf broadcaster."""
    import zenoh.ext

    return zenoh.ext.declare_advanced_publisher(
        _raw(session),
        key,
        cache=zenoh.ext.CacheConfig(depth),
        publisher_detection=True,
        sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=0.5),
    )


def latched_subscriber(session, key: str, callback, depth: int = 1):
    """A transient-local, reliable subscription as rmw_zenoh declares one (RViz's map
    display): history of each publisher's last ``depth`` samples, late publishers too."""
    import zenoh.ext

    return zenoh.ext.declare_advanced_subscriber(
        _raw(session),
        key,
        callback,
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=depth),
        recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
        subscriber_detection=True,
    )


def unpack_attachment(raw: bytes) -> tuple[int, int, bytes]:
    seq, ts, n = struct.unpack("<qqB", raw[:17])
    return seq, ts, raw[17 : 17 + n]


# pycdr2 builds a type's (de)serialiser on first use and marks it built before it is:
# a second callback thread decoding at that moment finds no machine (seen as
# "'NoneType' object has no attribute 'deserialize'" with two subscribers). Build them
# all here, on import, in one thread.
for _cls in list(globals().values()):
    if isinstance(_cls, type) and issubclass(_cls, IdlStruct) and _cls is not IdlStruct:
        _cls.__idl__.populate()
