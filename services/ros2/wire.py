"""How ROS 2 topics look on Zenoh: key expressions, liveliness tokens, attachments, type hashes.

Pure strings and bytes (no Zenoh session here). Written from rmw_zenoh's design document
(``ros2/rmw_zenoh``, ``docs/design.md``, "Topic and Service name mapping to Zenoh key
expressions", "Graph Cache", "Publishers") and from zenoh-plugin-ros2dds' name mapping:

rmw_zenoh data key
    ``<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>``, the name without its
    leading ``/``, the type as DDS names it (``nav_msgs::msg::dds_::Odometry_``), the hash
    RIHS01 (REP-2016) on Jazzy and later; Humble's rmw_zenoh writes ``TypeHashNotSupported``.
rmw_zenoh liveliness token of a node
    ``@ros2_lv/<domain_id>/<session_id>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node>``
rmw_zenoh liveliness token of a publisher (MP) or subscription (MS)
    ``@ros2_lv/<domain_id>/<session_id>/<node_id>/<entity_id>/<kind>/<enclave>/<namespace>/
    <node>/<mangled_topic>/<type_name>/<type_hash>/<qos>``; mangled = every ``/`` as ``%``;
    an unset enclave or namespace is ``%``.
rmw_zenoh attachment of every published sample (33 bytes)
    int64 LE sequence number, int64 LE source timestamp (ns since the Unix epoch), one byte
    GID length (16), the 16 GID bytes (XXH3-128 of the entity's liveliness token).
zenoh-bridge-ros2dds ("plain") key
    the bridge's namespace (without its leading ``/``, if not ``/``) then the topic name
    without its leading ``/``; the payload is the same CDR.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
HUMBLE_HASH = "TypeHashNotSupported"
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

# RIHS01 type hashes of the Jazzy message definitions this bridge carries. Each agrees with
# rosbags' Typestore.hash_rihs01 (tests/test_ros2_wire.py) and with `ros2 topic info -v`
# output seen in public repositories; std_msgs/String is the design document's example.
JAZZY_HASHES = {
    "nav_msgs/msg/Odometry": (
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
    ),
    "sensor_msgs/msg/Image": (
        "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
    ),
    "sensor_msgs/msg/CameraInfo": (
        "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"
    ),
    "geometry_msgs/msg/Twist": (
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    ),
    "geometry_msgs/msg/TwistStamped": (
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
    ),
    "nav_msgs/msg/OccupancyGrid": (
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
    ),
    "geometry_msgs/msg/WrenchStamped": (
        "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"
    ),
    "tf2_msgs/msg/TFMessage": (
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
    ),
    "std_msgs/msg/String": (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    ),
}

# rmw QoS enums (rmw/types.h): reliability 1 reliable, 2 best effort; durability 1 transient
# local, 2 volatile; history 1 keep last, 2 keep all. rmw_zenoh writes a field only where it
# differs from its default (reliable, volatile, keep last, depth 42, infinite durations).
_DEFAULT_QOS = {"reliability": 1, "durability": 2, "history": 1, "depth": 42}


class WireError(ValueError):
    """A name, key or attachment that does not follow the formats above."""


def dds_type_name(ros_type: str) -> str:
    """``nav_msgs/msg/Odometry`` -> ``nav_msgs::msg::dds_::Odometry_``."""
    pkg, kind, name = _split_type(ros_type)
    return f"{pkg}::{kind}::dds_::{name}_"


def _split_type(ros_type: str) -> tuple[str, str, str]:
    parts = ros_type.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv") or not all(parts):
        raise WireError(f"type {ros_type!r}: expected 'package/msg/Name'")
    return parts[0], parts[1], parts[2]


def type_hash(ros_type: str, distro: str) -> str:
    """The hash a publisher of ``distro`` puts in its key and token."""
    if distro == "humble":
        return HUMBLE_HASH
    if distro not in ("jazzy", "kilted"):  # Kilted's definitions hash as Jazzy's (tested)
        raise WireError(f"distro {distro!r}: expected jazzy, kilted or humble")
    try:
        return JAZZY_HASHES[ros_type]
    except KeyError:
        raise WireError(f"{ros_type}: no type hash known for it") from None


def mangle(name: str) -> str:
    return name.replace("/", "%")


def strip_name(name: str) -> str:
    """A fully qualified ROS name as a key expression: no leading ``/``."""
    if not name.startswith("/") or name == "/" or "//" in name or name.endswith("/"):
        raise WireError(f"ROS name {name!r}: expected a fully qualified name like '/odom'")
    return name[1:]


def qos_string(depth: int = 10, best_effort: bool = False, transient_local: bool = False) -> str:
    """rmw_zenoh's compact QoS: ``reliability:durability:history,depth:deadline:lifespan:
    liveliness`` with each default left empty (the design's ``::,10:,:,:,,``)."""
    rel = "2" if best_effort else ""
    dur = "1" if transient_local else ""
    dep = "" if depth == _DEFAULT_QOS["depth"] else str(int(depth))
    return f"{rel}:{dur}:,{dep}:,:,:,,"


@dataclass(frozen=True)
class Topic:
    """One ROS 2 topic as the bridge sees it."""

    name: str  # fully qualified: /camera/camera/color/image_raw
    ros_type: str  # nav_msgs/msg/Odometry


def data_key(
    topic: Topic,
    mapping: str,
    domain_id: int = 0,
    distro: str = "jazzy",
    ros2dds_namespace: str = "/",
    wildcard_hash: bool = False,
) -> str:
    """The key expression a sample of ``topic`` travels on.

    ``wildcard_hash`` (rmw_zenoh only) matches publishers of every distro: ``*`` in place of
    the hash.
    """
    name = strip_name(topic.name)
    if mapping == "ros2dds":
        if ros2dds_namespace == "/":
            return name
        return f"{strip_name(ros2dds_namespace)}/{name}"
    if mapping != "rmw_zenoh":
        raise WireError(f"mapping {mapping!r}: expected rmw_zenoh or ros2dds")
    h = "*" if wildcard_hash else type_hash(topic.ros_type, distro)
    return f"{int(domain_id)}/{name}/{dds_type_name(topic.ros_type)}/{h}"


def node_token(
    domain_id: int,
    session_id: str,
    node_id: int,
    node: str,
    namespace: str = "/",
    enclave: str = "/",
) -> str:
    """The liveliness token that makes ``node`` show in ``ros2 node list``."""
    return "/".join(
        [
            ADMIN_SPACE,
            str(domain_id),
            session_id,
            str(node_id),
            str(node_id),
            "NN",
            _mangled_or_empty(enclave),
            _mangled_or_empty(namespace),
            node,
        ]
    )


def entity_token(
    kind: str,
    domain_id: int,
    session_id: str,
    node_id: int,
    entity_id: int,
    node: str,
    topic: Topic,
    distro: str,
    qos: str,
    namespace: str = "/",
    enclave: str = "/",
) -> str:
    """The liveliness token of a publisher (``MP``) or subscription (``MS``)."""
    if kind not in ("MP", "MS"):
        raise WireError(f"entity kind {kind!r}: expected MP or MS")
    strip_name(topic.name)
    return "/".join(
        [
            ADMIN_SPACE,
            str(domain_id),
            session_id,
            str(node_id),
            str(entity_id),
            kind,
            _mangled_or_empty(enclave),
            _mangled_or_empty(namespace),
            node,
            mangle(topic.name),
            dds_type_name(topic.ros_type),
            type_hash(topic.ros_type, distro),
            qos,
        ]
    )


def _mangled_or_empty(name: str) -> str:
    return "%" if name in ("", "/") else mangle(name)


def gid_for(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh gives the entity of this liveliness token.

    rmw_zenoh (``liveliness_utils.cpp``, ``Entity::Entity``) hashes the whole token with
    XXH3-128 (seed 0) and copies the hash's low 64 bits, then its high 64 bits, each in
    little-endian order: the 128-bit value as 16 little-endian bytes. So ``ros2 topic info
    -v`` and a subscriber's ``message_info.publisher_gid`` show the GID the attachment
    carries.
    """
    import xxhash  # extra ame[ros2]; imported here so the key formats need no extension

    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise WireError(f"attachment gid: expected {GID_SIZE} bytes, got {len(self.gid)}")
        return struct.pack(
            "<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE
        ) + bytes(self.gid)

    @classmethod
    def decode(cls, raw: bytes) -> "Attachment":
        if len(raw) != ATTACHMENT_SIZE:
            raise WireError(f"attachment of {len(raw)} bytes, expected {ATTACHMENT_SIZE}")
        seq, ts, n = struct.unpack_from("<qqB", raw)
        if n != GID_SIZE:
            raise WireError(f"attachment gid length {n}, expected {GID_SIZE}")
        return cls(seq, ts, bytes(raw[17 : 17 + GID_SIZE]))
