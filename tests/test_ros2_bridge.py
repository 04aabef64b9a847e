"""The ROS 2 bridge through real Zenoh sessions, against a test peer that writes and reads CDR
with an independent implementation (pycdr2, tests/ros2_peer.py) on rmw_zenoh-format keys."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the ROS 2 bridge needs rosbags (extra ame[ros2])")

from common.keys import Keys  # noqa: E402
from common.schema import (  # noqa: E402
    AttentivenessMap,
    HapticForce,
    OccupancyGrid,
    Odometry,
    RgbdFrame,
    VelocityCommand,
)
from services.ros2.config import Ros2Config  # noqa: E402
from services.ros2.node import Ros2Bridge  # noqa: E402
from tests import ros2_peer as ros  # noqa: E402
from tests.kit import Putter, interrupt, service_process, start_service_thread, wait_for  # noqa: E402,E501

KEYS = Keys()
YAW90 = ros.Quaternion(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))


class Listener:
    """Every sample on ``key``, decoded; ``latched``: as a transient-local ROS subscription
    (the last sample a publisher cached before this listener joined comes too)."""

    def __init__(self, session, key, decode, latched=False):
        self.msgs, self.atts = [], []
        self._lock = threading.Lock()

        def on(sample):
            with self._lock:
                self.msgs.append(decode(sample.payload.to_bytes()))
                att = sample.attachment
                self.atts.append(None if att is None else att.to_bytes())

        if latched:
            self.sub = ros.latched_subscriber(session, key, on)
        else:
            self.sub = session.declare_subscriber(key, on)

    def __len__(self):
        with self._lock:
            return len(self.msgs)


def status(session, service="ros2"):
    def one():
        return next(iter(session.get(KEYS.config(service) + "?format=json", timeout=3.0)), None)

    rep = wait_for(one, 10.0, what="the bridge's config reply")
    return json.loads(rep.ok.payload.to_bytes())


@pytest.fixture
def bridge(zenoh_router, request):
    cfg = getattr(request, "param", None) or Ros2Config()
    h = start_service_thread(Ros2Bridge, cfg, zenoh_router)
    yield h
    h.stop()


def odom(stamp_s=12.5, q=YAW90, x=1.0, vx=1.0, wz=0.5):
    sec, ns = int(stamp_s), int(round((stamp_s % 1) * 1e9))
    return ros.Odometry(
        header=ros.Header(ros.Time(sec, ns), "odom"),
        child_frame_id="base_link",
        pose=ros.PoseWithCovariance(ros.Pose(ros.Point(x, 2.0, 0.0), q)),
        twist=ros.TwistWithCovariance(ros.Twist(ros.Vector3(vx, 0, 0), ros.Vector3(0, 0, wz))),
    )


def image(stamp_s, h, w, encoding, pixels: np.ndarray):
    raw = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
    sec, ns = int(stamp_s), int(round((stamp_s % 1) * 1e9))
    return ros.Image(
        ros.Header(ros.Time(sec, ns), "camera_color_optical_frame"),
        h,
        w,
        encoding,
        0,
        raw.size // h if h else 0,
        raw.tolist(),
    )


def camera_info(h, w, fx=50.0, fy=51.0, cx=3.5, cy=2.5):
    return ros.CameraInfo(height=h, width=w, k=[fx, 0, cx, 0, fy, cy, 0, 0, 1])


def test_odometry_of_any_distro_becomes_world_frame_odom(bridge, zsession):
    z = Putter(zsession())
    got = Listener(z, KEYS.odom, Odometry.decode)
    key = ros.rmw_key("/odom", "Odometry")
    z.put(key, odom(12.5).serialize())  # no attachment
    wait_for(lambda: len(got) == 1, 10.0, what="odom")
    pub = z.declare_publisher(ros.rmw_key("/odom", "Odometry", type_hash="TypeHashNotSupported"))
    pub.put(odom(13.0, x=3.0).serialize(), attachment=ros.attachment(1, 13_000_000_000))
    wait_for(lambda: len(got) == 2, 10.0, what="odom from a Humble publisher")
    m = got.msgs[0]
    assert m.stamp == pytest.approx(12.5) and m.position == pytest.approx((1.0, 2.0, 0.0))
    assert m.orientation == pytest.approx((YAW90.w, 0.0, 0.0, YAW90.z))
    assert m.linear_velocity == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)  # forward = world +y
    assert m.angular_velocity == pytest.approx((0.0, 0.0, 0.5))
    assert got.msgs[1].position[0] == 3.0


def test_colour_depth_and_camera_info_become_rgbd_frames(bridge, zsession):
    z = Putter(zsession())
    got = Listener(z, KEYS.camera_rgbd, RgbdFrame.decode)
    h, w = 6, 8
    rgb = np.random.default_rng(1).integers(0, 255, (h, w, 3), dtype=np.uint8)
    mm = np.full((h, w), 1500, "<u2")
    mm[0, 0] = 0
    z.put(
        ros.rmw_key("/camera/camera/color/camera_info", "CameraInfo"), camera_info(h, w).serialize()
    )
    wait_for(
        lambda: (
            status(z)["counters"]["inputs"]
            .get("/camera/camera/color/camera_info", {})
            .get("received")
        ),
        10.0,
        what="camera info",
    )
    z.put(
        ros.rmw_key("/camera/camera/color/image_raw", "Image"),
        image(5.0, h, w, "bgr8", rgb[:, :, ::-1]).serialize(),
    )
    z.put(
        ros.rmw_key("/camera/camera/aligned_depth_to_color/image_raw", "Image"),
        image(5.004, h, w, "16UC1", mm).serialize(),
    )  # 4 ms apart: a pair
    wait_for(lambda: len(got) == 1, 10.0, what="camera/rgbd")
    f = got.msgs[0]
    assert (f.width, f.height) == (w, h) and f.K == (50.0, 51.0, 3.5, 2.5)
    assert f.stamp == pytest.approx(5.004) and f.T_world_camera is None
    assert np.array_equal(f.rgb, rgb)
    assert f.depth[0, 0] == 0.0 and np.allclose(f.depth[1:, 1:], 1.5)
    # a 32FC1 depth in metres, 0.2 s later (beyond the 10 Hz limit)
    metres = np.full((h, w), 2.25, "<f4")
    z.put(
        ros.rmw_key("/camera/camera/aligned_depth_to_color/image_raw", "Image"),
        image(5.2, h, w, "32FC1", metres).serialize(),
    )
    z.put(
        ros.rmw_key("/camera/camera/color/image_raw", "Image"),
        image(5.2, h, w, "rgb8", rgb).serialize(),
    )
    wait_for(lambda: len(got) == 2, 10.0, what="the second frame")
    assert np.allclose(got.msgs[1].depth, 2.25) and np.array_equal(got.msgs[1].rgb, rgb)


def _twists(session, type_name="Twist"):
    cls = ros.Twist if type_name == "Twist" else ros.TwistStamped
    return Listener(session, ros.rmw_key("/cmd_vel", type_name), cls.deserialize)


def test_cmd_vel_becomes_a_twist_then_one_zero_after_the_stale_threshold(bridge, zsession):
    z = Putter(zsession())
    twists = _twists(z)
    wait_for(
        lambda: bridge.node.ros_cmd.pub.matching_status.matching,
        10.0,
        what="the bridge's Twist publisher to see the test's subscriber",
    )
    for k in range(3):
        z.put(KEYS.cmd_vel, VelocityCommand(stamp=k, seq=k, linear=0.4, angular=-0.2).encode())

    def moving():
        return [m for m in twists.msgs if (m.linear.x, m.angular.z) != (0.0, 0.0)]

    wait_for(lambda: len(moving()) >= 3, 10.0, what="three Twists")
    t = twists.msgs[0]
    assert (t.linear.x, t.linear.y, t.angular.z) == (0.4, 0.0, -0.2)
    seqs = [ros.unpack_attachment(a)[0] for a in twists.atts[:3]]
    # a loaded machine may hold a command back past the 0.2 s threshold: the bridge then
    # (rightly) sends a zero in between, which takes a seq of its own
    assert seqs == sorted(seqs) and seqs[0] == 1
    _, stamp_ns, gid = ros.unpack_attachment(twists.atts[0])
    assert len(gid) == 16 and abs(stamp_ns / 1e9 - time.time()) < 60
    # the GID rmw_zenoh would give this publisher: XXH3-128 of its token, low64 then high64
    xxhash = pytest.importorskip("xxhash")
    (token,) = [t for t in status(z)["ros2"]["tokens"] if "/MP/" in t and "%cmd_vel/" in t]
    h = xxhash.xxh3_128(token.encode())
    assert gid == (h.intdigest() & (1 << 64) - 1).to_bytes(8, "little") + (
        h.intdigest() >> 64
    ).to_bytes(8, "little")
    last = max(i for i, m in enumerate(twists.msgs) if (m.linear.x, m.angular.z) != (0.0, 0.0))
    wait_for(lambda: len(twists) == last + 2, 5.0, what="the zero Twist after 0.2 s")
    z4 = twists.msgs[last + 1]
    assert (z4.linear.x, z4.angular.z) == (0.0, 0.0)
    # then nothing: three stale thresholds later still one zero after the last command
    n = len(twists)
    deadline = time.monotonic() + 0.6
    while time.monotonic() < deadline:
        assert len(twists) == n, "the bridge republished after its one zero Twist"
        time.sleep(0.05)
    zeros = len(twists) - len(moving())
    assert status(z)["counters"]["custom"]["cmd_zero_stale"] == zeros


@pytest.mark.parametrize(
    "bridge",
    [Ros2Config(cmd_vel_type="TwistStamped", base_frame_id="base_footprint")],
    indirect=True,
)
def test_cmd_vel_as_twist_stamped(bridge, zsession):
    z = Putter(zsession())
    twists = _twists(z, "TwistStamped")
    wait_for(lambda: bridge.node.ros_cmd.pub.matching_status.matching, 10.0, what="a match")
    m = _send_until_stamped_twist(z, twists)
    assert m.header.frame_id == "base_footprint" and m.twist.linear.x == 0.3
    assert abs(m.header.stamp.sec - time.time()) < 60


ROBOT_BEHIND_S = 1000.0  # the robot's clock, 1000 s behind the AME host's


def _stamped_cmd(bridge, z):
    twists = _twists(z, "TwistStamped")
    wait_for(lambda: bridge.node.ros_cmd.pub.matching_status.matching, 10.0, what="a match")
    t = _send_until_stamped_twist(z, twists).header.stamp
    return t.sec + t.nanosec * 1e-9


def _send_until_stamped_twist(z, twists):
    """Put the command until its TwistStamped arrives, and return that one: a publisher that
    already matches another subscriber may not match the test's yet, and the zero Twist the
    bridge sends 0.2 s after a lost command is not the command."""

    def moving():
        return [m for m in twists.msgs if m.twist.linear.x != 0.0]

    deadline = time.monotonic() + 10.0
    while not moving():
        assert time.monotonic() < deadline, "timed out waiting for a TwistStamped"
        z.put(KEYS.cmd_vel, VelocityCommand(stamp=0, seq=0, linear=0.3, angular=0.1).encode())
        again = time.monotonic() + 0.5  # no Twist by then: put it again
        wait_for(lambda a=again: moving() or time.monotonic() > a, 1.0)
    return moving()[0]


@pytest.mark.parametrize(
    "bridge", [Ros2Config(cmd_vel_type="TwistStamped", cmd_vel_stamp="odom")], indirect=True
)
def test_twist_stamped_on_the_robots_clock_from_odom(bridge, zsession):
    z = Putter(zsession())
    key = ros.rmw_key("/odom", "Odometry")
    for _ in range(5):  # odometry stamped on the robot's clock, as it leaves the robot
        z.put(key, odom(time.time() - ROBOT_BEHIND_S).serialize())
    wait_for(lambda: bridge.node._robot_clock_ahead() is not None, 10.0, what="the offset")
    stamp = _stamped_cmd(bridge, z)
    # on the robot's clock, early by at most the smallest /odom delay; a 0.5 s
    # cmd_vel_timeout would have dropped a host-clock stamp 1000 s in its future
    assert -0.5 < stamp - (time.time() - ROBOT_BEHIND_S) <= 0.0
    assert status(z)["ros2"]["robot_clock_ahead_s"] == pytest.approx(-ROBOT_BEHIND_S, abs=0.5)


@pytest.mark.parametrize(
    "bridge", [Ros2Config(cmd_vel_type="TwistStamped", cmd_vel_stamp="odom")], indirect=True
)
def test_twist_stamped_without_odom_falls_back_to_the_host_clock(bridge, zsession):
    z = Putter(zsession())
    assert abs(_stamped_cmd(bridge, z) - time.time()) < 5.0
    assert custom(z)["cmd_stamp_no_odom"] >= 1


@pytest.mark.parametrize(
    "bridge", [Ros2Config(cmd_vel_type="TwistStamped", cmd_vel_stamp="zero")], indirect=True
)
def test_twist_stamped_zero_for_the_controller_to_stamp(bridge, zsession):
    # ros2_controllers (diff_drive_controller and others) stamp a zero stamp with their own
    # clock on arrival, so no clock needs to agree
    assert _stamped_cmd(bridge, Putter(zsession())) == 0.0


@pytest.mark.parametrize("bridge", [Ros2Config(distro="humble", domain_id=7)], indirect=True)
def test_humble_distro_publishes_with_humbles_placeholder_hash(bridge, zsession):
    z = Putter(zsession())
    key = ros.rmw_key("/cmd_vel", "Twist", domain=7, type_hash="TypeHashNotSupported")
    twists = Listener(z, key, ros.Twist.deserialize)
    wait_for(lambda: bridge.node.ros_cmd.pub.matching_status.matching, 10.0, what="a match")
    z.put(KEYS.cmd_vel, VelocityCommand(stamp=0, seq=0, linear=0.2, angular=0.0).encode())
    wait_for(lambda: len(twists), 10.0, what="a Twist on the Humble key of domain 7")
    got = Listener(z, KEYS.odom, Odometry.decode)
    z.put(ros.rmw_key("/odom", "Odometry", domain=7), odom().serialize())  # a Jazzy publisher
    wait_for(lambda: len(got), 10.0, what="odom of domain 7")


def _grids(session, topic):
    # transient local, as the bridge publishes its grids: no need to wait for a match
    return Listener(
        session, ros.rmw_key(topic, "OccupancyGrid"), ros.OccupancyGrid.deserialize, latched=True
    )


def test_maps_become_occupancy_grids(bridge, zsession):
    z = Putter(zsession())
    occ = _grids(z, "/ame/occupancy")
    attn = _grids(z, "/ame/attentiveness")
    grid = np.array([[-1, 0, 100], [0, 100, -1]], np.int8)  # 2 rows (y) x 3 cols (x)
    z.put(
        KEYS.map_occupancy,
        OccupancyGrid(
            stamp=100.25, seq=1, resolution_m=0.02, origin=(1.0, -2.0), data=grid
        ).encode(),
    )
    a = np.array([[0.0, 0.25], [0.5, 1.0]], np.float32)
    z.put(
        KEYS.map_attentiveness,
        AttentivenessMap(stamp=101.0, seq=1, resolution_m=0.02, origin=(0.5, 0.5), data=a).encode(),
    )
    wait_for(lambda: len(occ) and len(attn), 10.0, what="both OccupancyGrids")
    g = occ.msgs[0]
    assert (g.info.width, g.info.height) == (3, 2)
    assert g.info.resolution == pytest.approx(0.02)
    assert (g.info.origin.position.x, g.info.origin.position.y) == (1.0, -2.0)
    assert g.info.origin.orientation.w == 1.0 and g.header.frame_id == "odom"
    assert (g.header.stamp.sec, g.header.stamp.nanosec) == (100, 250_000_000)
    assert g.data == [-1, 0, 100, 0, 100, -1]  # row-major: data[y * width + x]
    assert attn.msgs[0].data == [0, 25, 50, 100]


def test_a_ros_stamp_comes_back_to_ros_exactly_on_the_maps_derived_from_its_frame(bridge, zsession):
    # camera stamps with nanoseconds that no float64 near 1.7e9 s holds; the maps AME
    # derives from a frame carry the frame's (float) stamp, as the mapper and memory do
    z = Putter(zsession())
    frames = Listener(z, KEYS.camera_rgbd, RgbdFrame.decode)
    occ = _grids(z, "/ame/occupancy")
    attn = _grids(z, "/ame/attentiveness")
    h, w = 2, 2
    z.put(
        ros.rmw_key("/camera/camera/color/camera_info", "CameraInfo"), camera_info(h, w).serialize()
    )
    wait_for(lambda: bridge.node._info is not None, 10.0, what="camera info")
    wait_for(lambda: bridge.node.pub_rgbd.pub.matching_status.matching, 10.0, what="a match")
    stamps = [(1_700_000_001, 123_456_789), (1_700_000_002, 750_000_001)]
    for n, (sec, ns) in enumerate(stamps, start=1):
        for topic, enc, px in (
            ("color/image_raw", "rgb8", np.zeros((h, w, 3), np.uint8)),
            ("aligned_depth_to_color/image_raw", "16UC1", np.full((h, w), 900, "<u2")),
        ):
            msg = image(0.0, h, w, enc, px)
            msg.header.stamp = ros.Time(sec, ns)
            z.put(ros.rmw_key(f"/camera/camera/{topic}", "Image"), msg.serialize())
        wait_for(lambda n=n: len(frames) == n, 10.0, what="camera/rgbd")
        stamp = frames.msgs[-1].stamp
        data = np.zeros((1, 1), np.int8)
        z.put(
            KEYS.map_occupancy,
            OccupancyGrid(stamp=stamp, seq=n, resolution_m=0.02, origin=(0, 0), data=data).encode(),
        )
        z.put(
            KEYS.map_attentiveness,
            AttentivenessMap(
                stamp=stamp, seq=n, resolution_m=0.02, origin=(0, 0), data=np.zeros((1, 1), "f4")
            ).encode(),
        )
        wait_for(lambda n=n: len(occ) == n and len(attn) == n, 10.0, what="both grids")
        for got in (occ.msgs[-1], attn.msgs[-1]):
            assert (got.header.stamp.sec, got.header.stamp.nanosec) == (sec, ns)


def test_a_ros_subscription_that_joins_later_gets_the_last_grid(bridge, zsession):
    # AME's maps go out transient local, as rmw_zenoh does it: RViz's map display or a
    # planner started after the bridge sent its last grid still gets that grid
    z = Putter(zsession())
    early = _grids(z, "/ame/occupancy")
    data = np.array([[0, 100]], np.int8)
    z.put(
        KEYS.map_occupancy,
        OccupancyGrid(stamp=7.0, seq=1, resolution_m=0.05, origin=(0, 0), data=data).encode(),
    )
    wait_for(lambda: len(early), 10.0, what="the grid")
    late = _grids(zsession(), "/ame/occupancy")  # a new session, after the grid went out
    wait_for(lambda: len(late), 10.0, what="the cached grid for the late subscription")
    assert late.msgs[0].data == [0, 100] and late.msgs[0].header.stamp.sec == 7
    seq, _, gid = ros.unpack_attachment(late.atts[0])
    assert seq == 1 and gid == ros.unpack_attachment(early.atts[0])[2]
    toks = [t for t in status(z)["ros2"]["tokens"] if "/MP/" in t and "OccupancyGrid_" in t]
    assert len(toks) == 2 and all(t.endswith("/:1:,1:,:,:,,") for t in toks)  # durability 1


def test_haptic_force_becomes_a_wrench(bridge, zsession):
    z = Putter(zsession())
    wr = Listener(
        z, ros.rmw_key("/ame/haptic_force", "WrenchStamped"), ros.WrenchStamped.deserialize
    )
    wait_for(lambda: bridge.node.ros_force.pub.matching_status.matching, 10.0, what="a match")
    z.put(
        KEYS.haptics_force, HapticForce(stamp=3.5, seq=1, mode="amgpf", force=(-2.0, 1.5)).encode()
    )
    wait_for(lambda: len(wr), 10.0, what="a WrenchStamped")
    m = wr.msgs[0]
    assert (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) == (-2.0, 1.5, 0.0)
    assert m.header.frame_id == "base_link" and m.header.stamp.sec == 3


def custom(session):
    return status(session)["counters"]["custom"]


def ros_tokens(session):
    return [
        str(r.ok.key_expr)
        for r in session.liveliness().get("@ros2_lv/0/**", timeout=2.0)
        if r.ok is not None
    ]


def test_liveliness_tokens_show_the_node_and_its_topics(bridge, zsession):
    z = zsession()
    toks = wait_for(
        lambda: [t for t in ros_tokens(z) if "/ame_bridge" in t],
        10.0,
        what="the bridge's liveliness tokens",
    )
    zid = str(bridge.node.session.info.zid())
    assert f"@ros2_lv/0/{zid}/0/0/NN/%/%/ame_bridge" in toks
    pubs = {t.split("/")[9]: t for t in toks if t.split("/")[5] == "MP"}
    subs = {t.split("/")[9]: t for t in toks if t.split("/")[5] == "MS"}
    assert set(pubs) == {"%cmd_vel", "%ame%occupancy", "%ame%attentiveness", "%ame%haptic_force"}
    assert set(subs) == {
        "%odom",
        "%map",
        "%camera%camera%color%image_raw",
        "%camera%camera%aligned_depth_to_color%image_raw",
        "%camera%camera%color%camera_info",
    }
    assert pubs["%cmd_vel"].endswith(
        f"/geometry_msgs::msg::dds_::Twist_/{ros.HASH['Twist']}/::,10:,:,:,,"
    )
    ids = [t.split("/")[4] for t in toks]
    assert len(set(ids)) == len(ids)  # one entity id each


def test_bad_input_is_counted_and_dropped_and_the_bridge_keeps_running(bridge, zsession):
    z = Putter(zsession())
    got_odom = Listener(z, KEYS.odom, Odometry.decode)
    got_rgbd = Listener(z, KEYS.camera_rgbd, RgbdFrame.decode)
    okey = ros.rmw_key("/odom", "Odometry")
    ckey = ros.rmw_key("/camera/camera/color/image_raw", "Image")
    dkey = ros.rmw_key("/camera/camera/aligned_depth_to_color/image_raw", "Image")
    good = odom().serialize()
    z.put(okey, good[: len(good) // 2])  # truncated CDR
    z.put(okey, b"\x00\x03\x00\x00" + good[4:])  # wrong encapsulation
    z.put(okey, b"")  # empty
    z.put(okey, odom(x=math.nan).serialize())  # NaN pose
    z.put(okey, odom(q=ros.Quaternion(0, 0, 0, 0)).serialize())  # zero quaternion
    # image topics keep only their newest image (a busy bridge drops older ones as stale):
    # each bad image goes in once the one before it has been dealt with
    z.put(ckey, image(1.0, 0, 0, "rgb8", np.zeros(0, np.uint8)).serialize())  # 0x0 image
    wait_for(lambda: custom(z).get("rejected:/camera/camera/color/image_raw") == 1, 10.0)
    z.put(
        ros.rmw_key("/camera/camera/color/camera_info", "CameraInfo"), camera_info(6, 8).serialize()
    )
    z.put(ckey, image(2.0, 6, 8, "rgb8", np.zeros((6, 8, 3), np.uint8)).serialize())
    z.put(dkey, image(2.0, 3, 4, "16UC1", np.ones((3, 4), "<u2")).serialize())  # sizes differ
    wait_for(lambda: custom(z).get(f"rejected:{KEYS.camera_rgbd}") == 1, 10.0)
    bad_rgb = image(3.0, 6, 8, "rgb8", np.zeros((6, 8, 3), np.uint8))
    bad_rgb.data = bad_rgb.data[:-5]  # data shorter than h*step
    z.put(ckey, bad_rgb.serialize())
    pub = z.declare_publisher(okey)
    pub.put(good, attachment=b"\x01\x02")  # odd attachment: kept
    wait_for(lambda: len(got_odom) == 1, 10.0, what="the good odometry after the bad")

    def counted():
        st = status(z)
        ins, custom = st["counters"]["inputs"], st["counters"]["custom"]
        return (
            ins["/odom"]["decode_errors"] == 3
            and custom.get("rejected:/odom") == 2
            and custom.get("rejected:/camera/camera/color/image_raw") == 2
            and custom.get(f"rejected:{KEYS.camera_rgbd}") == 1
            and custom.get("bad_attachment:/odom") == 1
        ) and st

    st = wait_for(counted, 10.0, what="every bad input counted")
    assert st["counters"]["inputs"]["/odom"]["received"] == 6  # 5 bad, 1 good
    assert len(got_rgbd) == 0
    # still running: a good pair goes through
    rgb = np.zeros((6, 8, 3), np.uint8)
    z.put(ckey, image(4.0, 6, 8, "rgb8", rgb).serialize())
    z.put(dkey, image(4.0, 6, 8, "16UC1", np.full((6, 8), 800, "<u2")).serialize())
    wait_for(lambda: len(got_rgbd) == 1, 10.0, what="a good frame after the bad ones")
    assert np.allclose(got_rgbd.msgs[0].depth, 0.8)


@pytest.mark.parametrize("bridge", [Ros2Config(mapping="ros2dds")], indirect=True)
def test_ros2dds_mapping_uses_the_topic_name_as_key(bridge, zsession):
    z = Putter(zsession())
    got = Listener(z, KEYS.odom, Odometry.decode)
    twists = Listener(z, "cmd_vel", ros.Twist.deserialize)
    wait_for(lambda: bridge.node.ros_cmd.pub.matching_status.matching, 10.0, what="a match")
    z.put("odom", odom().serialize())
    wait_for(lambda: len(got), 10.0, what="odom from the plain key")
    z.put(KEYS.cmd_vel, VelocityCommand(stamp=0, seq=0, linear=0.2, angular=0.0).encode())
    wait_for(lambda: len(twists), 10.0, what="a Twist on the plain key")
    assert twists.msgs[0].linear.x == 0.2 and twists.atts[0] is None
    assert not [t for t in ros_tokens(z) if "ame_bridge" in t]


def test_process_sends_a_zero_twist_on_sigint(zenoh_router, zsession):
    z = Putter(zsession())
    twists = _twists(z)
    with service_process(
        "services.ros2", "--connect", zenoh_router, "--set", "cmd_stale_s=5.0"
    ) as proc:
        wait_for(lambda: status(z)["service"] == "ros2", 20.0, what="the bridge process")
        z.put(KEYS.cmd_vel, VelocityCommand(stamp=0, seq=0, linear=0.5, angular=0.0).encode())
        wait_for(lambda: len(twists) == 1, 10.0, what="the command's Twist")
        assert interrupt(proc) == 0
        wait_for(lambda: len(twists) == 2, 5.0, what="the zero Twist on shutdown")
    assert (twists.msgs[1].linear.x, twists.msgs[1].angular.z) == (0.0, 0.0)


def test_bridge_joins_the_robots_router_and_ames(zenoh_router):
    """The robot-ros2 profile's topology: ROS 2 on the robot's router, AME on its own; the
    bridge connects to both (two --connect), the two routers know nothing of each other."""
    import zenoh

    from tests.kit import ServiceThread, client_config, free_port, router_config, runtime_for

    robot_ep = f"tcp/127.0.0.1:{free_port()}"
    robot_router = zenoh.open(router_config(robot_ep))
    rt = runtime_for(zenoh_router)
    rt.connect = [zenoh_router, robot_ep]
    h = ServiceThread(Ros2Bridge(Ros2Config(), rt)).start()
    ros_side = zenoh.open(client_config(robot_ep))
    ame_side = zenoh.open(client_config(zenoh_router))
    try:
        got = Listener(ame_side, KEYS.odom, Odometry.decode)
        twists = _twists(ros_side)
        Putter(ros_side).put(ros.rmw_key("/odom", "Odometry"), odom().serialize())
        wait_for(lambda: len(got), 10.0, what="robot odometry on the AME router")
        wait_for(lambda: h.node.ros_cmd.pub.matching_status.matching, 10.0, what="a match")
        Putter(ame_side).put(
            KEYS.cmd_vel, VelocityCommand(stamp=0, seq=0, linear=0.1, angular=0.0).encode()
        )
        wait_for(lambda: len(twists), 10.0, what="the Twist on the robot's router")
        assert [t for t in ros_tokens(ros_side) if "/NN/%/%/ame_bridge" in t]
    finally:
        h.stop()
        ame_side.close()
        ros_side.close()
        robot_router.close()
