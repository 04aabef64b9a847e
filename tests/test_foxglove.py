"""The Foxglove bridge live, through real Zenoh sessions and a WebSocket client that is not
the SDK (tests/foxglove_client.py), decoding with foxglove-schemas-protobuf.

Messages are put directly on the AME keys here, so every value the client decodes can be
checked against the exact AME message it came from; tests/test_foxglove_pipeline.py does
the same with the sim and the pipeline producing them.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

pytest.importorskip(
    "foxglove", reason="the Foxglove bridge needs foxglove-sdk (pip install 'ame[foxglove]')"
)
pytest.importorskip(
    "foxglove_schemas_protobuf", reason="the independent decoder is foxglove-schemas-protobuf"
)
pytest.importorskip("websockets", reason="the test client needs websockets")

import cv2  # noqa: E402
import msgpack  # noqa: E402

from common.config import build_section  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.schema import HapticForce, SaliencyMap, SimEvent  # noqa: E402
from services.foxglove import core  # noqa: E402
from services.foxglove.config import FoxgloveConfig  # noqa: E402
from services.foxglove.node import FoxgloveNode  # noqa: E402
from tests import malformed  # noqa: E402
from tests.foxglove_client import FoxgloveClient  # noqa: E402
from tests.foxglove_samples import attentiveness, frame, occupancy, odom  # noqa: E402
from tests.kit import (  # noqa: E402
    Putter,
    free_port,
    interrupt,
    service_process,
    start_service_thread,
    wait_for,
)

K = Keys()
EXPECTED_SCHEMAS = {
    "/camera/image": "foxglove.RawImage",
    "/camera/depth": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/saliency": "foxglove.RawImage",
    "/saliency/heat": "foxglove.RawImage",
    "/saliency/overlay": "foxglove.CompressedImage",
    "/map/occupancy": "foxglove.Grid",
    "/map/attentiveness": "foxglove.Grid",
    "/tf": "foxglove.FrameTransforms",
    "/haptics/force": "foxglove.SceneUpdate",
    "/haptics/stats": "ame.HapticStats",
    "/sim/events": "foxglove.Log",
    "/ame/health": "ame.BridgeHealth",
    "/camera/annotations": "foxglove.ImageAnnotations",
}


# --------------------------------------------------------------------------- fixtures


@pytest.fixture
def bridge(zenoh_router):
    started, clients = [], []

    def make(**fields):
        cfg = build_section(FoxgloveConfig, {"port": 0, "camera_format": "raw", **fields})
        t = start_service_thread(FoxgloveNode, cfg, zenoh_router)
        started.append(t)
        return t.node

    def client(node, *topics):
        c = FoxgloveClient(f"ws://127.0.0.1:{node.port}")
        clients.append(c)
        wait_for(lambda: set(EXPECTED_SCHEMAS) <= set(c.topics()), 10.0, what="advertisements")
        if topics:
            c.subscribe(*topics)
            wait_for(
                lambda: all(node.chans.has_sinks(t) for t in topics),
                10.0,
                what="the server to register the subscriptions",
            )
        return c

    yield make, client
    for c in clients:
        try:
            c.close()
        except Exception:
            pass
    for t in started:
        t.stop()


def cell(grid_pb, row: int, col: int, fmt: str):
    size = struct.calcsize(fmt)
    return struct.unpack_from(fmt, grid_pb.data, row * grid_pb.row_stride + col * size)[0]


# --------------------------------------------------------------------------- tests


def test_client_sees_schemas_and_decodes_grids_and_images(bridge, zsession):
    make, client = bridge
    node = make()
    c = client(
        node,
        "/map/occupancy",
        "/map/attentiveness",
        "/camera/image",
        "/camera/depth",
        "/camera/calibration",
        "/saliency",
        "/saliency/heat",
        "/saliency/overlay",
    )
    assert c.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert {t: c.topics()[t] for t in EXPECTED_SCHEMAS} == EXPECTED_SCHEMAS

    put = Putter(zsession())
    occ, att, f = occupancy(), attentiveness(), frame(7)
    sal = SaliencyMap(f.stamp, f.seq, "itti", np.full((3, 4), 0.25, np.float32))
    put.put(K.map_occupancy, occ.encode())
    put.put(K.map_attentiveness, att.encode())
    put.put(K.camera_rgbd, f.encode())
    wait_for(
        lambda: node.counters.snapshot()["inputs"].get(K.camera_rgbd, {}).get("received"),
        what="the frame at the bridge",
    )
    put.put(K.saliency, sal.encode())
    for topic in (
        "/map/occupancy",
        "/map/attentiveness",
        "/camera/image",
        "/camera/depth",
        "/camera/calibration",
        "/saliency",
        "/saliency/heat",
        "/saliency/overlay",
    ):
        wait_for(lambda t=topic: c.count(t), 10.0, what=f"a message on {topic}")

    g = c.messages("/map/occupancy")[-1]
    rows = len(g.data) // g.row_stride
    assert (rows, g.column_count) == occ.data.shape == (4, 5)
    assert g.frame_id == "world" and g.cell_size.x == g.cell_size.y == pytest.approx(0.05)
    assert (g.pose.position.x, g.pose.position.y) == pytest.approx(occ.origin)
    assert g.fields[0].name == "occupancy" and g.cell_stride == 1
    assert cell(g, 2, 3, "<b") == 100 and cell(g, 0, 0, "<b") == -1 and cell(g, 1, 1, "<b") == 0

    a = c.messages("/map/attentiveness")[-1]
    assert (len(a.data) // a.row_stride, a.column_count) == (30, 40)
    assert a.cell_size.x == pytest.approx(0.1) and a.fields[0].name == "m"
    assert (a.pose.position.x, a.pose.position.y) == pytest.approx(att.origin)
    assert cell(a, 17, 23, "<f") == float(att.data[17, 23])

    img = c.messages("/camera/image")[-1]
    assert (img.width, img.height, img.encoding, img.step) == (8, 6, "rgb8", 24)
    assert img.frame_id == "camera" and img.data == f.rgb.tobytes()
    depth = c.messages("/camera/depth")[-1]
    assert depth.encoding == "32FC1"
    np.testing.assert_array_equal(np.frombuffer(depth.data, "<f4").reshape(6, 8), f.depth)
    cal = c.messages("/camera/calibration")[-1]
    assert list(cal.K) == [8.0, 0.0, 4.0, 0.0, 8.0, 3.0, 0.0, 0.0, 1.0]
    s = c.messages("/saliency")[-1]
    assert (s.width, s.height, s.encoding) == (4, 3, "32FC1")
    assert np.frombuffer(s.data, "<f4").tolist() == [0.25] * 12
    heat = c.messages("/saliency/heat")[-1]
    assert (heat.width, heat.height, heat.encoding, heat.step) == (8, 6, "rgba8", 32)
    alpha = np.frombuffer(heat.data, np.uint8).reshape(6, 8, 4)[:, :, 3]
    assert (alpha == round(0.25 * 255)).all()  # alpha = s, at the frame's size
    ov = c.messages("/saliency/overlay")[-1]
    assert ov.format == "jpeg"
    assert cv2.imdecode(np.frombuffer(ov.data, np.uint8), cv2.IMREAD_COLOR).shape == (6, 8, 3)


def test_a_saliency_map_that_comes_before_its_frame_is_drawn_when_the_frame_comes(bridge, zsession):
    """issue 27.5: live, the map can beat its frame by a few ms; it lost its heat image."""
    make, client = bridge
    node = make()
    c = client(node, "/saliency", "/saliency/heat", "/saliency/overlay")
    put = Putter(zsession())
    f = frame(11)
    sal = SaliencyMap(f.stamp, f.seq, "itti", np.full((3, 4), 0.75, np.float32))
    put.put(K.saliency, sal.encode())
    wait_for(lambda: c.count("/saliency"), 10.0, what="the saliency map drawn alone")
    assert c.count("/saliency/heat") == 0
    put.put(K.camera_rgbd, f.encode())
    wait_for(lambda: c.count("/saliency/overlay"), 10.0, what="the overlay once the frame came")
    heat = c.messages("/saliency/heat")[-1]
    assert (heat.width, heat.height) == (8, 6)
    assert c.raw("/saliency/heat")[-1][0] == c.raw("/saliency")[-1][0]  # its map's log time


def test_transforms_force_arrows_stats_and_log(bridge, zsession):
    make, client = bridge
    node = make(arrow_m_per_n=0.2)
    c = client(node, "/tf", "/haptics/force", "/haptics/stats", "/sim/events")
    put = Putter(zsession())
    o = odom(yaw=0.5)
    put.put(K.odom, o.encode())
    put.put(K.map_attentiveness, attentiveness().encode())
    wait_for(lambda: node.converter.m_under_robot() is not None, what="map and pose at bridge")
    f = frame(3)
    put.put(K.camera_rgbd, f.encode())
    put.put(
        K.haptics_force,
        HapticForce(
            11.0, 4, "amgpf", (3.0, 4.0), force_gpf=(6.0, 8.0), attentiveness_ok=True, n_obstacles=2
        ).encode(),
    )
    put.put(K.sim_events, SimEvent(11.0, 5, "collision", {"obstacle": "box_1"}).encode())

    def transforms():
        return {
            (t.parent_frame_id, t.child_frame_id): t
            for m in c.messages("/tf")
            for t in m.transforms
        }

    tfs = wait_for(lambda: len(transforms()) == 2 and transforms(), 10.0, what="both transforms")
    wb = tfs[("world", "base_link")]
    assert (wb.translation.x, wb.translation.y) == pytest.approx((1.0, 2.0))
    w, x, y, z = o.orientation
    assert (wb.rotation.x, wb.rotation.y, wb.rotation.z, wb.rotation.w) == pytest.approx(
        (x, y, z, w)
    )
    bc = tfs[("base_link", "camera")]
    want = core.relative_transform(core.pose_matrix(o.position, o.orientation), f.T_world_camera)
    assert (bc.translation.x, bc.translation.y, bc.translation.z) == pytest.approx(
        tuple(want[:3, 3])
    )

    wait_for(
        lambda: c.count("/haptics/force") and c.count("/haptics/stats") and c.count("/sim/events"),
        10.0,
        what="force, stats and the event",
    )
    ents = {e.id: e for e in c.messages("/haptics/force")[-1].entities}
    arrow = ents["force"].arrows[0]
    assert ents["force"].frame_id == "base_link"
    assert arrow.shaft_length + arrow.head_length == pytest.approx(5.0 * 0.2)
    yaw = 2 * math.atan2(arrow.pose.orientation.z, arrow.pose.orientation.w)
    assert yaw == pytest.approx(math.atan2(4.0, 3.0))
    g = ents["force_gpf"].arrows[0]
    assert g.shaft_length + g.head_length == pytest.approx(10.0 * 0.2)
    stats = c.messages("/haptics/stats")[-1]
    assert stats["force_n"] == pytest.approx(5.0) and stats["force_gpf_n"] == pytest.approx(10.0)
    assert stats["force_ratio"] == pytest.approx(0.5) and stats["mode"] == "amgpf"
    att = attentiveness()
    assert stats["m"] == pytest.approx(core.cell_value(att.data, att.origin, 0.1, 1.0, 2.0))
    log = c.messages("/sim/events")[-1]
    assert log.level == 3 and log.message.startswith("collision") and "box_1" in log.message


def camera_transforms(c) -> list:
    return [
        t
        for m in c.messages("/tf")
        for t in m.transforms
        if (t.parent_frame_id, t.child_frame_id) == ("base_link", "camera")
    ]


def test_a_real_cameras_frames_hang_the_camera_at_the_mappers_mount(bridge, zsession, zenoh_router):
    """issue 27.4: frames with no pose (RealSense, ROS 2) left the camera out of the 3-D view."""
    from services.mapper.config import MapperConfig
    from services.mapper.node import MapperNode

    mount = [0.0, 0.0, 1.0, 0.2, -1.0, 0.0, 0.0, 0.05, 0.0, -1.0, 0.0, 0.7, 0.0, 0.0, 0.0, 1.0]
    make, client = bridge
    node = make()
    c = client(node, "/tf", "/camera/image")
    put = Putter(zsession())

    def real(seq):
        return dataclasses.replace(frame(seq), T_world_camera=None).encode()

    put.put(K.camera_rgbd, real(1))
    wait_for(lambda: c.count("/camera/image"), 10.0, what="the first frame drawn")
    assert camera_transforms(c) == []  # no mapper, no mount: no made-up camera pose
    mapper = start_service_thread(
        MapperNode, build_section(MapperConfig, {"base_T_camera": mount}), zenoh_router
    )
    try:
        wait_for(lambda: node.converter.camera_mount is not None, 15.0, what="the mount")
        put.put(K.camera_rgbd, real(2))
        (t,) = wait_for(lambda: camera_transforms(c), 10.0, what="base_link -> camera")
        assert (t.translation.x, t.translation.y, t.translation.z) == pytest.approx(
            (0.2, 0.05, 0.7)
        )
        assert node.extra_status()["camera_mount"] == mount
        late = client(node, "/tf")  # a viewer that joins later gets it with the next frame
        put.put(K.camera_rgbd, real(3))
        wait_for(lambda: camera_transforms(late), 10.0, what="the mount for a late viewer")
    finally:
        mapper.stop()


def test_bad_input_never_reaches_the_websocket(bridge, zsession):
    make, client = bridge
    node = make(map_max_hz=100.0, camera_max_hz=100.0)
    topics = (
        "/map/occupancy",
        "/map/attentiveness",
        "/camera/image",
        "/tf",
        "/haptics/stats",
        "/sim/events",
    )
    c = client(node, *topics)
    put = Putter(zsession())
    keys = {
        "map/occupancy": K.map_occupancy,
        "map/attentiveness": K.map_attentiveness,
        "camera/rgbd": K.camera_rgbd,
        "odom": K.odom,
        "haptics/force": K.haptics_force,
    }
    for suffix, key in keys.items():
        put.put(key, msgpack.packb(malformed.valid(suffix), use_bin_type=True))
    put.put(K.sim_events, SimEvent(1.0, 1, "reset", {}).encode())
    for t in topics:
        wait_for(lambda t=t: c.count(t), 10.0, what=f"the first valid message on {t}")
    for suffix, key in keys.items():
        for _kind, payload in malformed.payloads(suffix, 24, seed=3):
            put.put(key, payload)
    bad_events = [
        b"\xc1",
        b"not msgpack at all",
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"v": 1, "type": "SimEvent", "stamp": 1.0, "seq": 2, "kind": 7}),
        msgpack.packb(
            {"v": 1, "type": "SimEvent", "stamp": float("nan"), "seq": 3, "kind": "goal"}
        ),
        msgpack.packb({"v": 1, "type": "SimEvent", "stamp": 1.0, "seq": 4, "kind": "x" * 1000}),
    ]
    for payload in bad_events:
        put.put(K.sim_events, payload)
    good = occupancy(seq=9, value=42)
    put.put(K.map_occupancy, good.encode())
    wait_for(
        lambda: any(cell(g, 2, 3, "<b") == 42 for g in c.messages("/map/occupancy")),
        10.0,
        what="the valid grid after the bad ones",
    )

    def decode_errors():
        inputs = node.counters.snapshot()["inputs"]
        return {k: inputs[k]["decode_errors"] for k in (*keys.values(), K.sim_events)}

    want = {**{k: 24 for k in keys.values()}, K.sim_events: 6}
    wait_for(lambda: decode_errors() == want, 10.0, what="every bad payload counted")
    assert not c.bad_frames
    # every frame parses with its schema, and only the valid messages came through
    assert {t: len(c.messages(t)) for t in topics} == {
        "/map/occupancy": 2,
        "/map/attentiveness": 1,
        "/camera/image": 1,
        "/tf": 1,
        "/haptics/stats": 1,
        "/sim/events": 1,
    }
    grids = c.messages("/map/occupancy")
    assert [(len(g.data), g.column_count) for g in grids] == [(16, 4), (20, 5)]
    assert c.messages("/sim/events")[0].message.startswith("reset")


def test_a_client_that_drops_mid_stream_does_not_disturb_the_bridge(bridge, zsession):
    make, client = bridge
    node = make(camera_max_hz=10.0)
    a = client(node, "/camera/image", "/map/occupancy")
    b = client(node, "/camera/image", "/map/occupancy")
    put = Putter(zsession())
    stop = threading.Event()

    def stream():
        seq = 0
        while not stop.is_set():
            seq += 1
            put.put(K.camera_rgbd, frame(seq, h=48, w=64).encode())
            put.put(K.map_occupancy, occupancy(seq).encode())
            stop.wait(0.02)

    th = threading.Thread(target=stream, daemon=True)
    th.start()
    try:
        wait_for(
            lambda: a.count("/camera/image") >= 3 and b.count("/camera/image") >= 3,
            15.0,
            what="both clients streaming",
        )
        a.abort()
        n_b = b.count("/camera/image")
        wait_for(
            lambda: b.count("/camera/image") >= n_b + 5,
            15.0,
            what="the other client still streaming after the drop",
        )
        c = client(node, "/camera/image")
        wait_for(lambda: c.count("/camera/image") >= 3, 15.0, what="a new client streaming")
    finally:
        stop.set()
        th.join(timeout=5)
    # rate bound: frames were offered at ~50 Hz, the channel sends at most 10 Hz
    rates = node.extra_status()["rates"]["camera"]
    assert rates["replaced"] > rates["sent"]
    img = b.messages("/camera/image")[-1]
    assert (img.width, img.height) == (64, 48)


def test_a_quiet_stream_is_shown_as_quiet_and_its_arrow_removed(bridge, zsession):
    make, client = bridge
    node = make(force_stale_s=0.3, camera_stale_s=0.3, health_period_s=0.1)
    c = client(node, "/haptics/force", "/ame/health", "/camera/annotations")
    put = Putter(zsession())
    put.put(K.haptics_force, HapticForce(1.0, 1, "gpf", (1.0, 0.0)).encode())
    put.put(K.camera_rgbd, frame(1).encode())
    wait_for(lambda: c.count("/haptics/force"), 10.0, what="the arrow")
    notice = wait_for(
        lambda: c.messages("/camera/annotations"), 10.0, what="a notice on the camera picture"
    )[-1]
    assert notice.texts[0].text.startswith("camera quiet")

    def quiet_status():
        return [s for s in c.statuses if "force is quiet" in s["message"]]

    wait_for(quiet_status, 10.0, what="a 'force is quiet' status")
    assert quiet_status()[0]["level"] == 1  # warning
    wait_for(
        lambda: any(len(m.deletions) == 2 for m in c.messages("/haptics/force")),
        10.0,
        what="the arrows removed",
    )
    wait_for(
        lambda: c.messages("/ame/health")[-1]["streams"]["force"]["state"] == "quiet",
        10.0,
        what="health to say quiet",
    )
    assert c.messages("/ame/health")[-1]["streams"]["saliency"]["state"] == "waiting"
    put.put(K.haptics_force, HapticForce(2.0, 2, "gpf", (1.0, 0.0)).encode())
    put.put(K.camera_rgbd, frame(2).encode())
    wait_for(
        lambda: c.messages("/ame/health")[-1]["streams"]["force"]["state"] == "up",
        10.0,
        what="health to say up again",
    )
    wait_for(
        lambda: not c.messages("/camera/annotations")[-1].texts,
        10.0,
        what="the camera notice cleared",
    )


def test_process_serves_on_the_configured_port_and_exits_on_sigint(zenoh_router):
    port = free_port()
    with service_process(
        "services.foxglove", "--connect", zenoh_router, "--set", f"port={port}"
    ) as proc:
        c = wait_for(lambda: _try_client(port), 30.0, 0.2, "the bridge's WebSocket")
        wait_for(lambda: "/map/occupancy" in c.topics(), 10.0, what="advertisements")
        assert c.server_info["name"] == "ame satyrr"
        with service_process(
            "services.foxglove", "--connect", zenoh_router, "--set", f"port={port}"
        ) as second:
            assert second.wait(timeout=30) == 3
            assert b"--set port=N" in second.stderr.read()
        c.close()
        assert interrupt(proc, 10.0) == 0


def test_bad_port_is_a_config_error():
    r = subprocess.run(
        [sys.executable, "-m", "ame.cli", "foxglove", "--set", "port=70000"],
        capture_output=True,
        text=True,
        timeout=30,
    )  # as `ame foxglove`
    assert r.returncode == 2 and "foxglove.port" in r.stderr


def _try_client(port: int):
    try:
        return FoxgloveClient(f"ws://127.0.0.1:{port}", open_timeout_s=1.0)
    except OSError:
        return None


def test_a_subscribe_with_many_unknown_channel_ids_logs_two_lines_not_thousands(bridge, caplog):
    """issue 27.14: the SDK logged one ERROR line per unknown id (10 000 for one request)."""
    make, client = bridge
    node = make(health_period_s=0.1)
    c = client(node)
    n_ids = 3000
    caplog.set_level(logging.INFO, logger="foxglove")
    subs = [{"id": 100_000 + i, "channelId": 900_000 + i} for i in range(n_ids)]
    c.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def unknown_lines():
        return [r for r in caplog.records if "unknown channel" in r.getMessage()]

    def accounted():
        lines = unknown_lines()
        counted = [re.match(r"(\d+) more like this", r.getMessage()) for r in lines]
        return len(lines) + sum(int(m.group(1)) - 1 for m in counted if m) >= n_ids

    wait_for(accounted, 20.0, what="every unknown id logged or counted")
    lines = unknown_lines()
    assert len(lines) <= 3, [r.getMessage() for r in lines[:5]]
    assert all(r.levelno == logging.ERROR for r in lines)
    # the SDK answers each unknown id with a status message, which overruns this client's
    # backlog and disconnects it; the bridge goes on serving everyone else
    d = client(node, "/ame/health")
    wait_for(lambda: d.count("/ame/health") >= 2, 10.0, what="health after the bad subscribe")
