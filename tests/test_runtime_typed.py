"""The key registry and the runtime's typed publishers and subscribers, on loopback."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from common.config import EmptyConfig
from common.keys import REGISTRY, Keys, KeySpec, Qos, decode_mode
from common.runtime import Service
from common.schema import (
    MESSAGE_TYPES,
    HapticForce,
    HapticModeCommand,
    Odometry,
    SchemaError,
    VelocityCommand,
)
from tests.kit import start_service_thread, wait_for

KEYS = Keys("satyrr")


def test_every_registry_key_has_a_keys_property_and_a_contract_type():
    props = {getattr(KEYS, a) for a in dir(Keys) if isinstance(getattr(Keys, a), property)}
    for name, spec in REGISTRY.items():
        assert spec.name == name and KEYS.of(spec) in props, name
        assert MESSAGE_TYPES[spec.message.__name__] is spec.message
        assert spec.message.SCHEMA == f"ame.{spec.message.__name__}/v1"


def test_one_counter_spelling_per_key():
    for form in ("camera/rgbd", KEYS.camera_rgbd, REGISTRY["camera/rgbd"]):
        assert KEYS.counter_name(form) == "ame/satyrr/camera/rgbd"
    assert KEYS.counter_name("/odom") == "/odom"  # a ROS topic is not an AME key
    assert KEYS.spec("ame/other/odom") is None  # nor is another robot's key


def test_qos_names_are_checked():
    with pytest.raises(ValueError, match="priority"):
        Qos(priority="urgent")
    with pytest.raises(ValueError, match="congestion"):
        Qos(congestion="queue")


def test_mode_key_takes_the_message_or_plain_text():
    assert decode_mode(HapticModeCommand(1.0, 3, "lh").encode()).mode == "lh"
    assert decode_mode(b' "GPF" \n').mode == "gpf"
    for bad in (b"fast", b"\xff\xfe", VelocityCommand(0.0, 0, 0.0, 0.0).encode()):
        with pytest.raises(SchemaError, match="HapticModeCommand"):
            decode_mode(bad)


class Typed(Service):
    name = "typed"

    def setup(self):
        self.got: list = []
        self.pub_force = self.publisher(KEYS.haptics_force)
        self.pub_odom = self.publisher("odom")
        self.subscribe(KEYS.cmd_vel, lambda m, _s: self.got.append(m))
        self.subscribe(KEYS.haptics_mode, lambda m, _s: self.got.append(m))


def test_typed_publisher_fills_stamp_seq_schema_and_qos(zenoh_router, zsession):
    s = zsession()
    seen, lock = [], threading.Lock()

    def on(sample):
        with lock:
            seen.append(sample)

    subs = [s.declare_subscriber(KEYS.haptics_force, on), s.declare_subscriber(KEYS.odom, on)]
    h = start_service_thread(Typed, EmptyConfig(), zenoh_router)
    try:
        node = h.node
        t0 = time.time()
        sent = wait_for(
            lambda: node.pub_force.publish(mode="gpf", force=(1.0, 2.0)) and seen, what="a force"
        )
        assert sent
        m1 = node.pub_force.publish(mode="amgpf", force=(0.0, 0.0))
        m2 = node.pub_force.publish(mode="amgpf", force=(0.0, 0.0), stamp=5.0, seq=77)
        assert m1.seq >= 2 and m2.seq == 77 and m2.stamp == 5.0
        assert t0 <= m1.stamp <= time.time()
        node.pub_odom.publish(
            stamp=1.0,
            position=(0.0, 0.0, 0.0),
            orientation=(1.0, 0.0, 0.0, 0.0),
            linear_velocity=(0.0, 0.0, 0.0),
            angular_velocity=(0.0, 0.0, 0.0),
        )
        wait_for(lambda: any(str(x.key_expr) == KEYS.odom for x in seen), what="odometry")
        with lock:
            forces = [x for x in seen if str(x.key_expr) == KEYS.haptics_force]
            odom = [x for x in seen if str(x.key_expr) == KEYS.odom]
        wait_for(
            lambda: len([x for x in seen if str(x.key_expr) == KEYS.haptics_force]) >= 3,
            what="three forces",
        )
        f = HapticForce.decode(forces[0].payload.to_bytes())
        assert f.seq == 1 and f.mode == "gpf"
        assert str(forces[0].encoding) == "application/msgpack;ame.HapticForce/v1"
        assert forces[0].priority == zenoh.Priority.REAL_TIME and forces[0].express
        assert str(odom[0].encoding) == "application/msgpack;ame.Odometry/v1"
        assert Odometry.decode(odom[0].payload.to_bytes()).seq == 1  # its own counter
        assert odom[0].priority == zenoh.Priority.DATA and not odom[0].express
        with pytest.raises(TypeError, match="HapticForce"):
            node.pub_force.send(VelocityCommand(0.0, 0, 0.0, 0.0))
        out = node.counters.snapshot()["outputs"]
        assert out[KEYS.haptics_force] >= 3 and out[KEYS.odom] == 1
    finally:
        h.stop()
        for sub in subs:
            sub.undeclare()


def test_typed_subscriber_decodes_by_the_registry(zenoh_router, zsession):
    h = start_service_thread(Typed, EmptyConfig(), zenoh_router)
    try:
        s = zsession()
        s.put(KEYS.cmd_vel, b"junk")
        s.put(KEYS.cmd_vel, VelocityCommand(1.0, 4, 0.5, 0.0).encode())
        s.put(KEYS.haptics_mode, b"lh")
        s.put(KEYS.haptics_mode, b"sideways")
        wait_for(lambda: len(h.node.got) == 2, what="the command and the mode")
        by_type = {type(m): m for m in h.node.got}
        assert by_type[VelocityCommand].seq == 4 and by_type[HapticModeCommand].mode == "lh"
        ins = wait_for(
            lambda: (lambda i: i if i[KEYS.haptics_mode]["decode_errors"] else None)(
                h.node.counters.snapshot()["inputs"]
            ),
            what="the bad mode counted",
        )
        assert ins[KEYS.cmd_vel]["decode_errors"] == 1 and ins[KEYS.cmd_vel]["received"] == 2
        assert ins[KEYS.haptics_mode]["decode_errors"] == 1
    finally:
        h.stop()


def test_declaring_off_the_registry_or_with_the_wrong_type_fails():
    class Wrong(Service):
        name = "wrong"

        def setup(self):
            self.subscribe(KEYS.cmd_vel, Odometry, lambda m, _s: None)

    class Unknown(Service):
        name = "unknown"

        def setup(self):
            self.publisher(KEYS.prefix + "/not/a/key")

    for cls, err in ((Wrong, TypeError), (Unknown, KeyError)):
        node = cls(EmptyConfig())
        node.runtime.connect, node.runtime.listen = [], ["tcp/127.0.0.1:0"]
        with pytest.raises(err):
            node.start()
        node.close()


def test_a_spec_off_the_registry_is_accepted_as_a_spec():
    spec = KeySpec("probe/x", VelocityCommand)
    assert KEYS.of(spec) == "ame/satyrr/probe/x" and KEYS.counter_name(spec) == KEYS.of(spec)
