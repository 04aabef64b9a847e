"""ROS 2 bridge: a robot's ROS 2 graph (over rmw_zenoh or zenoh-bridge-ros2dds) <-> AME keys.

No ROS 2 installation is needed: ROS 2's Zenoh middleware puts every topic on Zenoh as CDR
bytes (key formats in services/ros2/wire.py); rosbags does the CDR (services/ros2/cdr.py).

ROS 2 topics read (rmw_zenoh: any type hash, with or without the attachment)
    ``odom_topic``         nav_msgs/msg/Odometry    -> ``ame/{robot}/odom`` (twist rotated
                                                      from the child frame to the world)
    ``color_topic``        sensor_msgs/msg/Image    rgb8/bgr8/rgba8/bgra8/mono8
    ``depth_topic``        sensor_msgs/msg/Image    16UC1 (mm) or 32FC1 (m), aligned to colour
    ``camera_info_topic``  sensor_msgs/msg/CameraInfo  K of the colour image
                            colour + depth paired by stamp within ``pair_tolerance_s``
                            -> ``ame/{robot}/camera/rgbd`` (no T_world_camera: the mapper
                            composes odometry with its ``base_T_camera``), at most
                            ``max_frame_rate_hz``
A SLAM system's map and pose (docs/ros2.md, "A SLAM system's map and pose")
    ``map_topic``          nav_msgs/msg/OccupancyGrid (default ``/map``; "" = off)
                            -> ``ame/{robot}/map/occupancy`` when its frame is AME's world
                            frame; resampled onto ``map_resolution_m`` cells (a yaw origin
                            turned, a tilted one refused), only ``map_window_m`` around the
                            robot once its pose is known; newest only
    ``tf_topic``, ``tf_static_topic``  tf2_msgs/msg/TFMessage (``pose_source: tf`` only):
                            every ``/odom`` then publishes ``map_frame_id -> base_frame_id``
                            composed from the tf tree, with the odometry's twist rotated into
                            that frame, as ``ame/{robot}/odom``; a missing or stale link:
                            a warning (rate-limited), ``custom.no_tf_pose``, no odom
ROS 2 topics written (Jazzy or Humble type hashes, rmw_zenoh attachment on every sample)
    ``cmd_vel_topic``      geometry_msgs/msg/Twist or TwistStamped <- ``ame/{robot}/cmd_vel``;
                            one zero Twist after ``cmd_stale_s`` without an AME command,
                            then nothing; a zero Twist on shutdown; TwistStamped stamped
                            as ``cmd_vel_stamp`` says (host clock, robot's via /odom, zero)
    ``occupancy_topic``    nav_msgs/msg/OccupancyGrid <- ``ame/{robot}/map/occupancy``
    ``attentiveness_topic`` nav_msgs/msg/OccupancyGrid <- ``ame/{robot}/map/attentiveness``
                            (round(100 m)); each grid at most every ``map_period_s``
    ``force_topic``        geometry_msgs/msg/WrenchStamped <- ``ame/{robot}/haptics/force``
                            at most ``force_rate_hz``
Graph (rmw_zenoh mapping): liveliness tokens ``@ros2_lv/...`` for the node ``node_name``,
its publishers (MP) and subscriptions (MS), so ``ros2 node list`` / ``ros2 topic list``
on the robot show the bridge.

Every ROS 2 input is counted per topic on ``config/ros2``: ``received``, ``decode_errors``
(undecodable CDR, wrong encapsulation), ``custom.rejected:<topic>`` (decoded but unusable:
NaN, 0x0 image, mismatched sizes); bad input is logged (rate-limited) and dropped.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh
import zenoh.ext

from common.geometry import quat_rotate
from common.runtime import LatestSlot, Service
from common.schema import AttentivenessMap, HapticForce, VelocityCommand
from services.ros2 import wire
from services.ros2.cdr import CdrError, Codec
from services.ros2.config import Ros2Config
from services.ros2.core import (
    ClockOffset,
    CommandGate,
    InputError,
    RgbdPairer,
    RosStamps,
    Throttle,
    attentiveness_to_ros,
    color_to_rgb,
    depth_to_metres,
    intrinsics,
    join_stamp,
    occupancy_to_ros,
    odometry_to_ame,
    split_stamp,
)
from services.ros2.slam import TfTree, grid_from_ros, transform_from_ros

ODOMETRY = "nav_msgs/msg/Odometry"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
GRID = "nav_msgs/msg/OccupancyGrid"
WRENCH = "geometry_msgs/msg/WrenchStamped"
TF = "tf2_msgs/msg/TFMessage"
STALE_CHECK_S = 0.02
QOS = wire.qos_string(depth=10)
# Transient local ("latched"), as rmw_zenoh does it (rmw_publisher_data.cpp,
# rmw_subscription_data.cpp): the publisher keeps its last `depth` samples in a zenoh-ext
# AdvancedPublisher cache and announces itself (publisher detection); the subscription is an
# AdvancedSubscriber that queries every such publisher's cache when it starts and whenever a
# new one appears (detect_late_publishers), with heartbeat recovery of a missed last sample.
MAP_DEPTH = 1  # nav2 map_server, RTAB-Map, slam_toolbox: /map keep last 1
TF_STATIC_DEPTH = 100  # tf2_ros' static transform listener
HEARTBEAT_S = 0.5  # rmw_zenoh's SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD (500 ms)


class _RosPub:
    """One ROS 2 publisher: Zenoh publisher, GID, sequence number."""

    def __init__(self, topic: wire.Topic, pub, gid: bytes | None):
        self.topic, self.pub, self.gid = topic, pub, gid
        self.seq = 0
        self.lock = threading.Lock()


class Ros2Bridge(Service):
    """ROS 2 topics <-> AME keys, speaking rmw_zenoh's (or zenoh-bridge-ros2dds') format."""

    name = "ros2"

    def __init__(self, cfg: Ros2Config, runtime=None):
        super().__init__(cfg, runtime)
        self.codec = Codec(cfg.distro)
        self.gate = CommandGate(cfg.cmd_stale_s)
        period = 1.0 / cfg.max_frame_rate_hz if cfg.max_frame_rate_hz > 0 else 0.0
        self.pairer = RgbdPairer(cfg.pair_tolerance_s, period)
        self.force_throttle = Throttle(1.0 / cfg.force_rate_hz)
        self.stamps = RosStamps()  # the exact ROS stamps behind AME's float stamps
        self.robot_clock = ClockOffset()  # robot minus host clock, from /odom (cmd_vel_stamp)
        self.lock = threading.Lock()  # pairer, camera info, gate, maps
        self._info = None  # ((fx, fy, cx, cy), width, height)
        self._maps: dict[str, object] = {}  # newest AME grid per ROS topic
        self._maps_sent: dict[str, int] = {}  # seq of the last one sent
        self._ext_sent: tuple | None = None  # (seq, stamp) of the last SLAM map sent
        self.tf = TfTree(cfg.tf_max_age_s)  # pose_source tf: /tf and /tf_static
        self.world_frame = cfg.ame_world_frame()
        self._robot_xy: tuple | None = None  # newest pose sent, for map_window_m
        self._entity_ids = iter(range(1, 1 << 30))
        self.ros_keys: dict[str, str] = {}  # ROS topic -> data key (for status)
        self.tokens: list[str] = []

    # ------------------------------------------------------------------ setup

    def setup(self) -> None:
        cfg = self.cfg
        self.zid = str(self.session.info.zid())
        if cfg.mapping == "rmw_zenoh":
            self._token(
                wire.node_token(cfg.domain_id, self.zid, 0, cfg.node_name, cfg.node_namespace)
            )
        self.pub_odom = self.publisher(self.keys.odom)
        self.pub_rgbd = self.publisher(self.keys.camera_rgbd)
        cmd_type = f"geometry_msgs/msg/{cfg.cmd_vel_type}"
        self.ros_cmd = self._ros_pub(wire.Topic(cfg.cmd_vel_topic, cmd_type))
        self.ros_grids = {
            t: self._ros_pub(wire.Topic(t, GRID), frame=True, latched=MAP_DEPTH)
            for t in (cfg.occupancy_topic, cfg.attentiveness_topic)
        }
        self.ros_force = self._ros_pub(wire.Topic(cfg.force_topic, WRENCH))
        self._ros_sub(wire.Topic(cfg.odom_topic, ODOMETRY), self.on_odom)
        self._ros_sub(wire.Topic(cfg.color_topic, IMAGE), self.on_color, latest=True)
        self._ros_sub(wire.Topic(cfg.depth_topic, IMAGE), self.on_depth, latest=True)
        self._ros_sub(wire.Topic(cfg.camera_info_topic, CAMERA_INFO), self.on_camera_info)
        self.subscribe(self.keys.cmd_vel, self.on_cmd_vel)
        # maps: every one (cheap to keep; publish_maps sends the newest at map_period_s)
        self.subscribe(
            self.keys.map_occupancy,
            lambda m, _s: self._keep_map(cfg.occupancy_topic, m),
            newest_only=False,
        )
        self.subscribe(
            self.keys.map_attentiveness,
            lambda m, _s: self._keep_map(cfg.attentiveness_topic, m),
            newest_only=False,
        )
        self.subscribe(self.keys.haptics_force, self.on_force)
        self.every(STALE_CHECK_S, self.check_stale, name="ros2:stale")
        self.every(cfg.map_period_s, self.publish_maps, name="ros2:maps")
        self._setup_slam()
        self.log.info(
            "bridging %s (%s, domain %d) as node %s",
            cfg.mapping,
            cfg.distro,
            cfg.domain_id,
            cfg.node_name,
        )

    def teardown(self) -> None:
        with self.lock:
            v, w = self.gate.shutdown()
        self._send_cmd(v, w)
        self.count("cmd_zero_shutdown")

    def extra_status(self) -> dict:
        return {
            "ros2": {
                "zid": getattr(self, "zid", None),
                "keys": dict(self.ros_keys),
                "tokens": list(self.tokens),
                "pairer": {
                    "unpaired": self.pairer.unpaired,
                    "rate_skipped": self.pairer.rate_skipped,
                },
                "cmd_zeros_sent": self.gate.zeros_sent,
                "stamps": {"exact": self.stamps.hits, "nearest_ns": self.stamps.misses},
                "robot_clock_ahead_s": self._robot_clock_ahead(),
                "force_throttled": self.force_throttle.skipped,
            }
        }

    # ------------------------------------------------------------------ ROS plumbing

    def _token(self, key: str) -> None:
        self._entities.append(self.session.liveliness().declare_token(key))
        self.tokens.append(key)

    def _entity_token(self, kind: str, topic: wire.Topic, qos: str = QOS) -> str | None:
        cfg = self.cfg
        if cfg.mapping != "rmw_zenoh":
            return None
        key = wire.entity_token(
            kind,
            cfg.domain_id,
            self.zid,
            0,
            next(self._entity_ids),
            cfg.node_name,
            topic,
            cfg.distro,
            qos,
            cfg.node_namespace,
        )
        self._token(key)
        return key

    def _key(self, topic: wire.Topic, wildcard: bool) -> str:
        cfg = self.cfg
        return wire.data_key(
            topic,
            cfg.mapping,
            cfg.domain_id,
            cfg.distro,
            cfg.ros2dds_namespace,
            wildcard_hash=wildcard,
        )

    def _ros_pub(self, topic: wire.Topic, frame: bool = False, latched: int = 0) -> _RosPub:
        """A ROS 2 publisher; ``latched`` > 0: transient local, the last ``latched`` samples
        kept for subscriptions that join later (as an rmw_zenoh transient-local publisher)."""
        key = self._key(topic, wildcard=False)
        opts = {"congestion_control": zenoh.CongestionControl.BLOCK} if frame else {}
        if latched:
            pub = zenoh.ext.declare_advanced_publisher(
                self.session,
                key,
                cache=zenoh.ext.CacheConfig(latched),
                publisher_detection=True,
                sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=HEARTBEAT_S),
                **opts,
            )
        else:
            pub = self.session.declare_publisher(key, **opts)
        self._entities.append(pub)
        qos = wire.qos_string(depth=latched, transient_local=True) if latched else QOS
        token = self._entity_token("MP", topic, qos)
        self.ros_keys[topic.name] = key
        return _RosPub(topic, pub, wire.gid_for(token) if token else None)

    def _ros_put(self, rp: _RosPub, msg) -> None:
        payload = self.codec.encode(rp.topic.ros_type, msg)
        with rp.lock:
            rp.seq += 1
            if rp.gid is None:
                rp.pub.put(payload)
            else:
                att = wire.Attachment(rp.seq, time.time_ns(), rp.gid).encode()
                rp.pub.put(payload, attachment=att)
        self.counters.tx(rp.topic.name)

    def _ros_sub(self, topic: wire.Topic, handler, latest: bool = False, latched: int = 0) -> None:
        """``handler(msg)`` for every sample of ``topic`` that decodes as its type.

        ``latched`` > 0: a transient-local subscription that also gets the last ``latched``
        samples each publisher cached before it joined (or before the publisher was seen).
        """
        name = topic.name

        def handle(sample: zenoh.Sample) -> None:
            att = sample.attachment
            if att is not None:
                try:
                    wire.Attachment.decode(att.to_bytes())
                except wire.WireError as exc:  # the payload may still be good: go on
                    self.count(f"bad_attachment:{name}")
                    self.rlog.warning(f"att:{name}", f"odd attachment on {name}: {exc}")
            try:
                msg = self.codec.decode(topic.ros_type, sample.payload.to_bytes())
            except CdrError as exc:
                self.counters.rx(name, "decode_errors")
                self.rlog.warning(f"cdr:{name}", f"dropped undecodable {name}: {exc}")
                return
            try:
                handler(msg)
            except InputError as exc:
                self.reject(str(exc), name)
            except Exception as exc:  # a bad message never kills the bridge
                self.counters.rx(name, "handler_errors")
                self.rlog.warning(
                    f"handler:{name}", f"error handling {name}: {exc.__class__.__name__}: {exc}"
                )

        if latest:
            slot = LatestSlot()

            def on_sample(sample):
                self.counters.rx(name)
                before = slot.replaced
                slot.put(sample)
                if slot.replaced != before:
                    self.counters.rx(name, "dropped_stale")

            def worker():
                while not self.stop_event.is_set():
                    sample = slot.take(0.1)
                    if sample is not None:
                        handle(sample)

            self.thread(worker, f"ros2:{name}")
        else:

            def on_sample(sample):
                try:
                    handle(sample)
                finally:  # counted once handled: "received" means its effect is in place
                    self.counters.rx(name)

        key = self._key(topic, wildcard=True)
        if latched:
            sub = zenoh.ext.declare_advanced_subscriber(
                self.session,
                key,
                on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=latched),
                recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
                subscriber_detection=True,
            )
            qos = wire.qos_string(depth=latched, transient_local=True)
        else:
            sub, qos = self.session.declare_subscriber(key, on_sample), QOS
        self._entities.append(sub)
        self._entity_token("MS", topic, qos)
        self.ros_keys[name] = key

    # ------------------------------------------------------------------ into AME

    def on_odom(self, msg) -> None:
        if self.cfg.pose_source == "tf":
            self._publish_tf_pose(msg)
            return
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        st = odometry_to_ame(
            (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z)
        )
        stamp = self._odom_stamp(msg.header.stamp)
        self._robot_xy = st.position[:2]
        self.pub_odom.publish(
            stamp=stamp,
            position=st.position,
            orientation=st.orientation,
            linear_velocity=st.linear_velocity,
            angular_velocity=st.angular_velocity,
        )

    def on_camera_info(self, msg) -> None:
        info = intrinsics(msg.height, msg.width, msg.k)
        with self.lock:
            self._info = info

    def on_color(self, msg) -> None:
        rgb = color_to_rgb(
            msg.height, msg.width, msg.encoding, msg.is_bigendian, msg.step, msg.data
        )
        self._add_image("color", msg, rgb)

    def on_depth(self, msg) -> None:
        cfg = self.cfg
        depth = depth_to_metres(
            msg.height,
            msg.width,
            msg.encoding,
            msg.is_bigendian,
            msg.step,
            msg.data,
            cfg.depth_min_m,
            cfg.depth_max_m,
        )
        self._add_image("depth", msg, depth)

    def _stamp_in(self, stamp) -> float:
        """A ROS header stamp as AME's float seconds, kept exactly for the way back."""
        return self.stamps.add(stamp.sec, stamp.nanosec)

    def _odom_stamp(self, stamp) -> float:
        """An /odom stamp: kept exactly, and a sample of the robot's clock."""
        received = time.time()
        stamp_s = self._stamp_in(stamp)
        with self.lock:
            self.robot_clock.add(stamp_s, received)
        return stamp_s

    def _robot_clock_ahead(self) -> float | None:
        with self.lock:
            return self.robot_clock.offset(time.time())

    def _add_image(self, side: str, msg, pixels: np.ndarray) -> None:
        stamp = self._stamp_in(msg.header.stamp)
        with self.lock:
            pair = self.pairer.add(side, stamp, pixels)
            info = self._info
        if pair is not None:
            self._publish_rgbd(*pair, info)

    def _publish_rgbd(self, stamp: float, rgb: np.ndarray, depth: np.ndarray, info) -> None:
        where = self.keys.camera_rgbd
        if rgb.shape[:2] != depth.shape:
            self.reject(
                f"colour {rgb.shape[1]}x{rgb.shape[0]} and depth "
                f"{depth.shape[1]}x{depth.shape[0]} differ (is depth aligned "
                f"to colour?)",
                where,
            )
            return
        if info is None:
            self.count("dropped_no_camera_info")
            self.rlog.warning(
                "noinfo", f"no CameraInfo on {self.cfg.camera_info_topic} yet; frame dropped"
            )
            return
        K, w, h = info
        if (w, h) != (depth.shape[1], depth.shape[0]):
            self.reject(
                f"CameraInfo is {w}x{h} but the images are {depth.shape[1]}x{depth.shape[0]}", where
            )
            return
        self.pub_rgbd.publish(stamp=stamp, width=w, height=h, K=K, rgb=rgb, depth=depth)

    # ------------------------------------------------------------------ out of AME

    def on_cmd_vel(self, msg: VelocityCommand, _sample) -> None:
        with self.lock:
            v, w = self.gate.command(msg.linear, msg.angular, time.monotonic())
        self._send_cmd(v, w)

    def check_stale(self) -> None:
        with self.lock:
            zero = self.gate.tick(time.monotonic())
        if zero is not None:
            self._send_cmd(*zero)
            self.count("cmd_zero_stale")
            self.log.info(
                "no AME cmd_vel for %.2f s: sent one zero %s",
                self.cfg.cmd_stale_s,
                self.cfg.cmd_vel_type,
            )

    def _send_cmd(self, v: float, w: float) -> None:
        if self.cfg.cmd_vel_type == "TwistStamped":
            sec, ns = self._cmd_stamp()
            msg = self.codec.twist_stamped(v, w, sec, ns, self.cfg.base_frame_id)
        else:
            msg = self.codec.twist(v, w)
        self._ros_put(self.ros_cmd, msg)

    def _cmd_stamp(self) -> tuple[int, int]:
        """TwistStamped's stamp as ``cmd_vel_stamp`` says (docs/ros2.md, "Clocks")."""
        mode = self.cfg.cmd_vel_stamp
        if mode == "zero":  # ros2_controllers stamp it on arrival with their own clock
            return 0, 0
        now = time.time()
        if mode == "odom":
            with self.lock:
                ahead = self.robot_clock.offset(now)
            if ahead is None:
                self.count("cmd_stamp_no_odom")
                self.rlog.warning(
                    "cmdstamp",
                    f"no {self.cfg.odom_topic} in the last {self.robot_clock.window_s:.0f} s: "
                    f"TwistStamped stamped with the AME host's clock",
                )
            else:
                now += ahead
        return split_stamp(now)

    def _keep_map(self, topic: str, msg) -> None:
        if topic == self.cfg.occupancy_topic and self._ext_sent == (msg.seq, msg.stamp):
            return  # the SLAM's own map, forwarded by us: ROS has it already
        with self.lock:
            self._maps[topic] = msg

    def publish_maps(self) -> None:
        cfg = self.cfg
        for topic, rp in self.ros_grids.items():
            with self.lock:
                msg = self._maps.get(topic)
            if msg is None or self._maps_sent.get(topic) is msg:
                continue
            self._maps_sent[topic] = msg
            convert = (
                attentiveness_to_ros if isinstance(msg, AttentivenessMap) else occupancy_to_ros
            )
            grid = convert(msg.data, msg.resolution_m, msg.origin)
            sec, ns = self.stamps.to_ros(msg.stamp)  # a frame's stamp: the camera's own
            self._ros_put(rp, self.codec.occupancy_grid(grid, sec, ns, cfg.ame_world_frame()))

    def on_force(self, msg: HapticForce, _sample) -> None:
        if not self.force_throttle.ready(time.monotonic()):
            return
        sec, ns = self.stamps.to_ros(msg.stamp)
        self._ros_put(
            self.ros_force,
            self.codec.wrench_stamped(msg.force[0], msg.force[1], sec, ns, self.cfg.base_frame_id),
        )

    # ------------------------------------------------------------------ SLAM map and pose

    def _setup_slam(self) -> None:
        cfg = self.cfg
        if cfg.map_topic:
            self.pub_ext_occ = self.publisher(self.keys.map_occupancy)
            self._ros_sub(
                wire.Topic(cfg.map_topic, GRID), self.on_ros_map, latest=True, latched=MAP_DEPTH
            )
        if cfg.pose_source == "tf":
            self._ros_sub(wire.Topic(cfg.tf_topic, TF), lambda m: self.on_tf(m, False))
            self._ros_sub(
                wire.Topic(cfg.tf_static_topic, TF),
                lambda m: self.on_tf(m, True),
                latched=TF_STATIC_DEPTH,
            )
            self.log.info(
                "pose: %s -> %s from %s and %s",
                cfg.map_frame_id,
                cfg.base_frame_id,
                cfg.tf_topic,
                cfg.tf_static_topic,
            )

    def on_ros_map(self, msg) -> None:
        cfg = self.cfg
        frame = msg.header.frame_id.lstrip("/")
        if frame != self.world_frame:
            hint = (
                "set ros2.pose_source: tf to use a SLAM map"
                if cfg.pose_source == "odom"
                else "is the SLAM's fixed frame map_frame_id?"
            )
            raise InputError(
                f"map in frame {frame!r}, but AME's world frame is {self.world_frame!r} ({hint})"
            )
        info = msg.info
        p, q = info.origin.position, info.origin.orientation
        window, xy, half = None, self._robot_xy, cfg.map_window_m / 2
        if half > 0 and xy is not None:
            window = (xy[0] - half, xy[1] - half, xy[0] + half, xy[1] + half)
        g = grid_from_ros(
            info.resolution,
            info.width,
            info.height,
            (p.x, p.y, p.z),
            (q.x, q.y, q.z, q.w),
            msg.data,
            cfg.map_resolution_m,
            cfg.max_map_cells,
            window,
        )
        stamp = self._stamp_in(msg.header.stamp)
        grid = self.pub_ext_occ.make(
            stamp=stamp, resolution_m=g.resolution_m, origin=g.origin_xy, data=g.data
        )
        # marked before the put: our own subscriber may see the map before put returns
        self._ext_sent = (grid.seq, grid.stamp)
        self.pub_ext_occ.send(grid)
        if g.resampled:
            self.count("map_resampled")

    def on_tf(self, msg, static: bool) -> None:
        bad = 0
        for ts in msg.transforms:
            tr, rot = ts.transform.translation, ts.transform.rotation
            try:
                t = transform_from_ros(
                    (tr.x, tr.y, tr.z),
                    (rot.x, rot.y, rot.z, rot.w),
                    join_stamp(ts.header.stamp.sec, ts.header.stamp.nanosec),
                    static,
                    f"tf {ts.header.frame_id} -> {ts.child_frame_id}",
                )
                with self.lock:
                    self.tf.set(ts.header.frame_id, ts.child_frame_id, t)
            except InputError as exc:  # one bad transform does not drop the others
                bad += 1
                last = str(exc)
        if bad:
            raise InputError(f"{bad} of {len(msg.transforms)} transform(s) refused: {last}")

    def _publish_tf_pose(self, msg) -> None:
        cfg = self.cfg
        stamp = self._odom_stamp(msg.header.stamp)
        with self.lock:
            pose, why = self.tf.lookup(cfg.map_frame_id, cfg.base_frame_id)
        if pose is not None and pose.stamp_s and stamp - pose.stamp_s > cfg.tf_max_age_s:
            pose, why = (
                None,
                (
                    f"no transform {cfg.map_frame_id} -> {cfg.base_frame_id}: the "
                    f"newest tf is {stamp - pose.stamp_s:.2f} s older than /odom "
                    f"(tf_max_age_s {cfg.tf_max_age_s})"
                ),
            )
        if pose is None:
            self.count("no_tf_pose")
            self.rlog.warning("tfpose", f"no pose published: {why}")
            return
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        vals = (*pose.position, *pose.orientation, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
        if not all(np.isfinite(vals)):
            raise InputError("odometry: twist contains NaN or inf")
        q = pose.orientation
        self._robot_xy = pose.position[:2]
        self.pub_odom.publish(
            stamp=stamp,
            position=pose.position,
            orientation=q,
            linear_velocity=tuple(float(v) for v in quat_rotate(q, (lin.x, lin.y, lin.z))),
            angular_velocity=tuple(float(v) for v in quat_rotate(q, (ang.x, ang.y, ang.z))),
        )
