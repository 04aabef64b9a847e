"""A SLAM system's map and tf pose through the ROS 2 bridge, over real Zenoh sessions, from a
test peer that writes CDR with an independent encoder (pycdr2, tests/ros2_peer.py); and
haptics on that map (the same force as on the grid given directly; stale_map when the
SLAM's map stops)."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the ROS 2 bridge needs rosbags (extra ame[ros2])")

from common.keys import Keys  # noqa: E402
from common.schema import HapticForce, OccupancyGrid, Odometry  # noqa: E402
from services.haptics.config import HapticsConfig  # noqa: E402
from services.haptics.core import HapticsEngine  # noqa: E402
from services.haptics.node import HapticsNode  # noqa: E402
from services.ros2.config import Ros2Config  # noqa: E402
from services.ros2.node import Ros2Bridge  # noqa: E402
from tests import ros2_peer as ros  # noqa: E402
from tests.kit import Putter, start_service_thread, wait_for  # noqa: E402

KEYS = Keys()
SLAM = Ros2Config(pose_source="tf")
MAP_KEY = ros.rmw_key("/map", "OccupancyGrid")
TF_KEY = ros.rmw_key("/tf", "TFMessage")
ODOM_KEY = ros.rmw_key("/odom", "Odometry")
ORIGIN = (-1.0, -2.0)  # RTAB-Map-like 5 cm grid, 4 m x 4 m


class Listener:
    def __init__(self, session, key, cls):
        self.msgs = []
        self._lock = threading.Lock()

        def on(sample):
            with self._lock:
                self.msgs.append(cls.decode(sample.payload.to_bytes()))

        self.sub = session.declare_subscriber(key, on)

    def last(self):
        with self._lock:
            return self.msgs[-1] if self.msgs else None

    def __len__(self):
        with self._lock:
            return len(self.msgs)


def custom(session):
    def one():
        return next(iter(session.get(KEYS.config("ros2") + "?format=json", timeout=3.0)), None)

    rep = wait_for(one, 10.0, what="the bridge's config reply")
    return json.loads(rep.ok.payload.to_bytes())["counters"]["custom"]


def stamp(t):
    return ros.Time(int(t), int(round((t % 1) * 1e9)))


def wall_raster(res):
    """The wall x in [1.0, 1.1), y in [-1, 1) on a grid of ``res`` from ORIGIN."""
    n = int(round(4.0 / res))
    c = ORIGIN[0] + (np.arange(n) + 0.5) * res
    r = ORIGIN[1] + (np.arange(n) + 0.5) * res
    X, Y = np.meshgrid(c, r)
    data = np.where((X >= 1.0) & (X < 1.1) & (Y >= -1.0) & (Y < 1.0), 100, 0).astype(np.int8)
    data[: n // 8] = -1  # an unknown strip
    return data


def ros_map(data, res, t=50.0, frame="map", q=None, origin=ORIGIN):
    h, w = data.shape
    pose = ros.Pose(ros.Point(origin[0], origin[1], 0.0), q or ros.Quaternion())
    return ros.OccupancyGrid(
        header=ros.Header(stamp(t), frame),
        info=ros.MapMetaData(stamp(t), res, w, h, pose),
        data=data.reshape(-1).tolist(),
    )


def tfs(t, *links):
    """TFMessage of (parent, child, x, y, yaw) links at stamp t."""
    out = []
    for parent, child, x, y, yaw in links:
        q = ros.Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        out.append(
            ros.TransformStamped(
                ros.Header(stamp(t), parent), child, ros.Transform(ros.Vector3(x, y, 0.0), q)
            )
        )
    return ros.TFMessage(out)


def ros_odom(t, vx=0.0, wz=0.0):
    return ros.Odometry(
        header=ros.Header(stamp(t), "odom"),
        child_frame_id="base_link",
        twist=ros.TwistWithCovariance(ros.Twist(ros.Vector3(vx, 0, 0), ros.Vector3(0, 0, wz))),
    )


@pytest.fixture
def bridge(zenoh_router, request):
    h = start_service_thread(Ros2Bridge, getattr(request, "param", SLAM), zenoh_router)
    yield h
    h.stop()


@pytest.mark.parametrize(
    "bridge,res_out",
    [(SLAM, 0.02), (Ros2Config(pose_source="tf", map_resolution_m=0), 0.05)],
    indirect=["bridge"],
)
def test_slam_map_with_a_wall_arrives_as_ame_occupancy(bridge, zsession, res_out):
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05, t=50.25).serialize())
    wait_for(lambda: len(occ), 10.0, what="map/occupancy from /map")
    g = occ.last()
    assert g.resolution_m == pytest.approx(res_out)
    assert g.origin == pytest.approx(ORIGIN) and g.stamp == pytest.approx(50.25)
    assert np.array_equal(g.data, wall_raster(res_out))  # wall, free and unknown cells
    assert custom(z).get("map_resampled", 0) == (1 if res_out == 0.02 else 0)


def test_rotated_map_is_resampled_and_a_tilted_one_refused(bridge, zsession):
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    data = np.zeros((2, 4), np.int8)
    data[0, 3] = 100  # grid x in [0.15, 0.2), y in [0, 0.05)
    yaw90 = ros.Quaternion(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    z.put(MAP_KEY, ros_map(data, 0.05, q=yaw90, origin=(0.0, 0.0)).serialize())
    wait_for(lambda: len(occ), 10.0, what="the rotated map")
    g = occ.last()
    occupied = np.argwhere(g.data == 100)
    xs = g.origin[0] + (occupied[:, 1] + 0.5) * 0.02
    ys = g.origin[1] + (occupied[:, 0] + 0.5) * 0.02
    # turned 90 deg: grid +x is world +y, grid +y is world -x
    assert len(occupied) == 6  # centres on a border go to the upper cell
    assert ((xs > -0.05) & (xs < 0) & (ys > 0.15 - 1e-9) & (ys < 0.2)).all()
    tilt = ros.Quaternion(math.sin(0.1), 0.0, 0.0, math.cos(0.1))
    z.put(MAP_KEY, ros_map(data, 0.05, q=tilt).serialize())
    wait_for(lambda: custom(z).get("rejected:/map") == 1, 10.0, what="the tilted map refused")
    assert len(occ) == 1


def test_map_in_another_frame_than_ames_world_is_refused(zenoh_router, zsession):
    h = start_service_thread(Ros2Bridge, Ros2Config(), zenoh_router)  # pose from /odom
    try:
        z = Putter(zsession())
        occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
        z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05).serialize())
        wait_for(lambda: custom(z).get("rejected:/map") == 1, 10.0, what="the map refused")
        assert len(occ) == 0
    finally:
        h.stop()


def tf_has(bridge, parent, child, t):
    """The bridge holds ``parent -> child`` at stamp ``t`` (its /tf handler has run)."""

    def held():
        with bridge.node.lock:
            link = bridge.node.tf._parent.get(child)
        return link is not None and link[0] == parent and link[1].stamp_s == pytest.approx(t)

    wait_for(held, 10.0, what=f"the bridge to hold {parent} -> {child}")


def test_a_map_and_static_tf_latched_before_the_bridge_starts_reach_it(zenoh_router, zsession):
    # Nav2's map_server (or RTAB-Map's latched /map) and a static tf broadcaster publish once,
    # transient local, long before the bridge joins; a volatile subscriber never sees them
    robot = zsession()
    map_pub = ros.latched_publisher(robot, MAP_KEY)
    map_pub.put(
        ros_map(wall_raster(0.05), 0.05, t=7.5).serialize(), attachment=ros.attachment(1, 7)
    )
    static_pub = ros.latched_publisher(robot, ros.rmw_key("/tf_static", "TFMessage"))
    static_pub.put(tfs(0.0, ("map", "odom", 1.0, 2.0, 0.0)).serialize())
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    got = Listener(z, KEYS.odom, Odometry)
    h = start_service_thread(Ros2Bridge, SLAM, zenoh_router)
    try:
        wait_for(lambda: len(occ), 10.0, what="the latched /map as map/occupancy")
        assert occ.last().stamp == 7.5
        assert np.array_equal(occ.last().data, wall_raster(0.02))
        tf_has(h, "map", "odom", 0.0)  # the static link, from the broadcaster's cache
        z.put(TF_KEY, tfs(30.0, ("odom", "base_link", 0.5, 0.0, 0.0)).serialize())
        tf_has(h, "odom", "base_link", 30.0)
        z.put(ODOM_KEY, ros_odom(30.0).serialize())
        wait_for(lambda: len(got), 10.0, what="a pose through the static map -> odom")
        assert got.last().position == pytest.approx((1.5, 2.0, 0.0))
        # the bridge says so in the graph: its /map and /tf_static subscriptions are
        # transient local (durability 1) with tf2's and map_server's depths
        toks = status_tokens(z)
        assert any("/MS/" in t and "%map/" in t and t.endswith("/:1:,1:,:,:,,") for t in toks)
        assert any("%tf_static/" in t and t.endswith("/:1:,100:,:,:,,") for t in toks)
    finally:
        h.stop()


def status_tokens(session):
    def one():
        return next(iter(session.get(KEYS.config("ros2") + "?format=json", timeout=3.0)), None)

    rep = wait_for(one, 10.0, what="the bridge's config reply")
    return json.loads(rep.ok.payload.to_bytes())["ros2"]["tokens"]


def test_tf_chain_gives_the_map_frame_pose_and_a_missing_link_none(bridge, zsession, caplog):
    z = Putter(zsession())
    got = Listener(z, KEYS.odom, Odometry)
    # only odom -> base_link known yet: no pose, a warning
    z.put(TF_KEY, tfs(10.0, ("odom", "base_link", 0.5, 0.0, math.pi / 4)).serialize())
    tf_has(bridge, "odom", "base_link", 10.0)
    z.put(ODOM_KEY, ros_odom(10.0, vx=1.0).serialize())
    wait_for(lambda: custom(z).get("no_tf_pose") == 1, 10.0, what="the missing link counted")
    assert len(got) == 0
    assert any(
        "no pose published" in r.getMessage() and "'odom' has no parent" in r.getMessage()
        for r in caplog.records
    )
    # the SLAM's map -> odom arrives: map -> odom -> base_link composed
    z.put(TF_KEY, tfs(10.0, ("map", "odom", 1.0, 2.0, math.pi / 2)).serialize())
    tf_has(bridge, "map", "odom", 10.0)
    z.put(ODOM_KEY, ros_odom(10.02, vx=1.0, wz=0.3).serialize())
    wait_for(lambda: len(got), 10.0, what="a pose in the map frame")
    m = got.last()
    assert m.stamp == pytest.approx(10.02)
    assert m.position == pytest.approx((1.0, 2.5, 0.0))  # odom's x is map's y
    assert 2 * math.atan2(m.orientation[3], m.orientation[0]) == pytest.approx(3 * math.pi / 4)
    # forward at 1 m/s while heading 135 deg in the map frame
    assert m.linear_velocity == pytest.approx((-math.sqrt(0.5), math.sqrt(0.5), 0.0))
    assert m.angular_velocity == pytest.approx((0.0, 0.0, 0.3))


def test_stale_slam_transform_gives_no_pose(bridge, zsession):
    z = Putter(zsession())
    got = Listener(z, KEYS.odom, Odometry)
    z.put(
        TF_KEY,
        tfs(20.0, ("map", "odom", 1.0, 0.0, 0.0), ("odom", "base_link", 0.0, 0.0, 0.0)).serialize(),
    )
    tf_has(bridge, "odom", "base_link", 20.0)
    z.put(ODOM_KEY, ros_odom(20.0).serialize())
    wait_for(lambda: len(got), 10.0, what="a pose")
    # odometry goes on for 2 s, the SLAM's map -> odom does not
    z.put(TF_KEY, tfs(22.0, ("odom", "base_link", 0.4, 0.0, 0.0)).serialize())
    tf_has(bridge, "odom", "base_link", 22.0)
    z.put(ODOM_KEY, ros_odom(22.0).serialize())
    wait_for(lambda: custom(z).get("no_tf_pose") == 1, 10.0, what="the stale link counted")
    assert len(got) == 1


class RobotStream:
    """/tf (map -> odom -> base_link) and /odom every 20 ms, as a robot with SLAM sends."""

    def __init__(self, session, xy):
        self._z, self.xy = session, xy
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            t = time.time()
            self._z.put(
                TF_KEY,
                tfs(
                    t,
                    ("map", "odom", self.xy[0] - 0.1, self.xy[1], 0.0),
                    ("odom", "base_link", 0.1, 0.0, 0.0),
                ).serialize(),
            )
            self._z.put(ODOM_KEY, ros_odom(t).serialize())
            self._stop.wait(0.02)

    def stop(self):
        self._stop.set()
        self._t.join(2.0)


class MapStream:
    def __init__(self, session, data, res, period_s=0.2):
        self._z, self._data, self._res, self._period = session, data, res, period_s
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            self._z.put(MAP_KEY, ros_map(self._data, self._res, t=time.time()).serialize())
            self._stop.wait(self._period)

    def stop(self):
        self._stop.set()
        self._t.join(2.0)


@pytest.fixture
def haptics(zenoh_router):
    cfg = HapticsConfig(rate_hz=200.0, odom_stale_s=0.3, occupancy_stale_s=0.6)
    h = start_service_thread(HapticsNode, cfg, zenoh_router)
    yield h
    h.stop()


def direct_force(data, res, xy):
    e = HapticsEngine()
    e.update_odometry(xy, 0.0, (0.0, 0.0), 0.0)
    e.update_occupancy(data, ORIGIN, res, 0.0)
    return np.array(e.compute(0.0).force)


def test_haptic_force_on_the_slam_map_equals_the_force_on_the_grid_given_directly(
    bridge, haptics, zsession
):
    z = Putter(zsession())
    forces = Listener(z, KEYS.haptics_force, HapticForce)
    xy = (0.55, 0.2)  # 0.2 m from the wall's face
    robot = RobotStream(z, xy)
    slam_map = MapStream(z, wall_raster(0.05), 0.05)
    try:
        wait_for(
            lambda: (f := forces.last()) is not None and f.status == "ok" and f.n_obstacles > 0,
            15.0,
            what="a force on the SLAM's map",
        )
        got = np.array(forces.last().force)
    finally:
        slam_map.stop()
        robot.stop()
    want = direct_force(wall_raster(0.02), 0.02, xy)  # AME's own 2 cm cells
    assert np.linalg.norm(want) > 5.0
    assert got == pytest.approx(want, abs=1e-6)
    native = direct_force(wall_raster(0.05), 0.05, xy)  # the SLAM's 5 cm cells
    assert np.linalg.norm(native - want) <= 0.05 * np.linalg.norm(want)


def test_external_map_stopping_gives_stale_map_and_the_fail_safe_rules(bridge, haptics, zsession):
    z = Putter(zsession())
    forces = Listener(z, KEYS.haptics_force, HapticForce)
    xy = (0.55, 0.2)
    robot = RobotStream(z, xy)
    try:
        slam_map = MapStream(z, wall_raster(0.05), 0.05)
        wait_for(
            lambda: (f := forces.last()) is not None and f.status == "ok" and f.n_obstacles > 0,
            15.0,
            what="a force on the SLAM's map",
        )
        ok_force = np.array(forces.last().force)
        slam_map.stop()  # the SLAM stops publishing
        wait_for(lambda: forces.last().status == "stale_map", 10.0, what="stale_map")
        stale = forces.last()
        # the last map is kept: the wall is still felt, and said to be stale
        assert stale.n_obstacles > 0
        assert np.array(stale.force) == pytest.approx(ok_force, abs=1e-6)
    finally:
        robot.stop()
    # the pose stops too (no tf, no odom): zero force
    wait_for(lambda: forces.last().status == "stale_odom", 10.0, what="stale_odom")
    assert forces.last().force == (0.0, 0.0)


def test_the_slam_map_seen_by_the_bridge_before_its_put_returns_is_not_sent_back(bridge, zsession):
    """Zenoh may hand our own put to our own subscriber before ``put`` returns (CI saw the
    echo once): the bridge must know the map is the SLAM's before it puts it."""
    node = bridge.node
    pub = node.pub_ext_occ
    real_put = pub._put

    def put_delivering_first(payload):
        node._keep_map(node.cfg.occupancy_topic, OccupancyGrid.decode(payload))
        real_put(payload)

    pub._put = put_delivering_first
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05).serialize())
    wait_for(lambda: len(occ), 10.0, what="map/occupancy from /map")
    with node.lock:
        kept = node._maps.get(node.cfg.occupancy_topic)
    assert kept is None, "the SLAM's own map was kept to be sent back to ROS"


def test_the_slam_map_is_not_sent_back_to_ros_as_ames_occupancy(bridge, zsession):
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    echoed = []
    # transient local, as the bridge publishes it: a grid sent before this matched comes too
    sub = ros.latched_subscriber(
        z, ros.rmw_key("/ame/occupancy", "OccupancyGrid"), lambda s: echoed.append(s)
    )
    z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05).serialize())
    wait_for(lambda: len(occ), 10.0, what="map/occupancy from /map")
    # three map periods (0.5 s) later still nothing on /ame/occupancy
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        assert not echoed, "the bridge sent the SLAM's own map back to ROS"
        time.sleep(0.05)
    # an occupancy grid from AME's own mapper still goes out
    z.put(
        KEYS.map_occupancy,
        OccupancyGrid(
            stamp=1.0, seq=1, resolution_m=0.02, origin=(0.0, 0.0), data=np.zeros((2, 2), np.int8)
        ).encode(),
    )
    wait_for(lambda: echoed, 10.0, what="AME's own grid on /ame/occupancy")
    sub.undeclare()


@pytest.mark.parametrize("bridge", [Ros2Config(pose_source="tf", map_window_m=2.0)], indirect=True)
def test_once_the_pose_is_known_only_the_window_around_the_robot_is_resampled(bridge, zsession):
    z = Putter(zsession())
    occ = Listener(z, KEYS.map_occupancy, OccupancyGrid)
    pose = Listener(z, KEYS.odom, Odometry)
    z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05).serialize())  # no pose yet: whole
    wait_for(lambda: len(occ), 10.0, what="the whole map")
    assert occ.last().data.shape == (200, 200)
    robot = RobotStream(z, (0.55, 0.2))
    try:
        wait_for(lambda: len(pose), 10.0, what="a pose")
        z.put(MAP_KEY, ros_map(wall_raster(0.05), 0.05, t=51.0).serialize())
        wait_for(lambda: len(occ) == 2, 10.0, what="the windowed map")
    finally:
        robot.stop()
    g = occ.last()
    assert g.origin == pytest.approx((-0.46, -0.8)) and g.data.shape == (100, 101)
    whole = wall_raster(0.02)  # the same cells, cut out
    r0, c0 = round((g.origin[1] - ORIGIN[1]) / 0.02), round((g.origin[0] - ORIGIN[0]) / 0.02)
    assert np.array_equal(g.data, whole[r0 : r0 + 100, c0 : c0 + 101])
