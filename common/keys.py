"""Every Zenoh key expression AME uses, built from the robot id, and what travels on it.

Services never write literal keys: they take them from :class:`Keys`, so a
second robot on the same network is one ``--robot`` flag away.

:data:`REGISTRY` says, for every data key, its message type, its QoS and whether it is a
frame stream (a subscriber keeps only the newest message). The runtime's typed
publishers and subscribers (``Service.publisher`` / ``Service.subscribe``) read it, so a
node names a key and gets the right type, encoding schema, priority and congestion
control; the counters on the config key use the full key expression, one spelling per key.
No Zenoh here (cores may import this module): QoS is written as names the runtime maps.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from common.schema import (
    HAPTIC_MODES,
    AttentivenessMap,
    DeviceState,
    GazePoint,
    HapticForce,
    HapticModeCommand,
    Message,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    SaliencyMap,
    SchemaError,
    SimCommand,
    SimEvent,
    VelocityCommand,
    VisibleCells,
)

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


# --------------------------------------------------------------------------- registry

PRIORITIES = (
    "real_time",
    "interactive_high",
    "interactive_low",
    "data_high",
    "data",
    "data_low",
    "background",
)
CONGESTION = ("drop", "block")


@dataclass(frozen=True)
class Qos:
    """How a publisher sends: Zenoh priority and congestion control by name, express."""

    priority: str = "data"
    congestion: str = "drop"
    express: bool = False

    def __post_init__(self):
        if self.priority not in PRIORITIES:
            raise ValueError(f"Qos.priority: one of {list(PRIORITIES)} (got {self.priority!r})")
        if self.congestion not in CONGESTION:
            raise ValueError(f"Qos.congestion: one of {list(CONGESTION)} (got {self.congestion!r})")


DEFAULT_QOS = Qos()
FRAME_QOS = Qos(congestion="block")  # MB-sized: never dropped by congestion
HAPTIC_QOS = Qos(priority="real_time", express=True)  # 1 kHz, small: no batching


@dataclass(frozen=True)
class KeySpec:
    """One data key: its name under ``ame/{robot}/``, message type and QoS.

    ``frame_stream``: subscribers handle only the newest message by default (older ones
    are dropped and counted ``dropped_stale``). ``decoder`` replaces ``message.decode``
    where a key accepts more than the message (``haptics/mode`` takes plain text too).
    """

    name: str
    message: type[Message]
    qos: Qos = DEFAULT_QOS
    frame_stream: bool = False
    decoder: Callable[[bytes], Message] | None = None

    def decode(self, payload: bytes) -> Message:
        """The message in ``payload``, or :class:`SchemaError`."""
        if self.decoder is not None:
            return self.decoder(payload)
        return self.message.decode(payload)


def decode_mode(payload: bytes) -> HapticModeCommand:
    """A HapticModeCommand, or the plain UTF-8 text ``amgpf`` / ``gpf`` / ``lh`` (quotes,
    case and surrounding space ignored) as one with stamp 0 and seq 0."""
    try:
        return HapticModeCommand.decode(payload)
    except SchemaError:
        pass
    try:
        text = bytes(payload).decode("utf-8").strip().strip('"').lower()
    except UnicodeDecodeError:
        text = None
    if text not in HAPTIC_MODES:
        raise SchemaError(
            f"not a HapticModeCommand nor one of {list(HAPTIC_MODES)}: {bytes(payload[:40])!r}"
        )
    return HapticModeCommand(stamp=0.0, seq=0, mode=text)


REGISTRY: dict[str, KeySpec] = {
    spec.name: spec
    for spec in (
        # sensors
        KeySpec("camera/rgbd", RgbdFrame, FRAME_QOS, frame_stream=True),
        KeySpec("odom", Odometry),
        # perception and maps (VisibleCells: every one is a memory update, none may be skipped)
        KeySpec("saliency", SaliencyMap, FRAME_QOS, frame_stream=True),
        KeySpec("map/visible", VisibleCells, FRAME_QOS),
        KeySpec("map/occupancy", OccupancyGrid, FRAME_QOS, frame_stream=True),
        KeySpec("map/attentiveness", AttentivenessMap, FRAME_QOS, frame_stream=True),
        # haptics and device
        KeySpec("haptics/force", HapticForce, HAPTIC_QOS),
        KeySpec("haptics/mode", HapticModeCommand, decoder=decode_mode),
        KeySpec("device/state", DeviceState),
        KeySpec("cmd_vel", VelocityCommand),
        # the simulated operator's gaze (ame/operator_device.py), for the eye tracker
        KeySpec("operator/gaze", GazePoint),
        # simulation
        KeySpec("sim/events", SimEvent),
        KeySpec("sim/control", SimCommand),
    )
}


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

    def of(self, spec: KeySpec | str) -> str:
        """The full key of a registry entry (or of a registry name such as ``"odom"``)."""
        return self._k(spec.name if isinstance(spec, KeySpec) else spec)

    def spec(self, key: str) -> KeySpec | None:
        """The registry entry of a full key of this robot (or of a bare name); None if
        the key is not a data key of the registry."""
        name = key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key
        return REGISTRY.get(name)

    def counter_name(self, key: str | KeySpec) -> str:
        """How counters spell a key: the full key for every registry key, in whatever
        form it was given (full, bare name, spec); other names (ROS topics) as given."""
        if isinstance(key, KeySpec):
            return self.of(key)
        spec = self.spec(key)
        return self.of(spec) if spec is not None else key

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
