"""With the sim and the pipeline running, a non-SDK Foxglove client decodes what they make.

Sim, saliency, mapper and memory run as services on a real Zenoh router, with the bridge
beside them. The test listens on the AME keys itself, and each Grid and image the
WebSocket client decodes (foxglove-schemas-protobuf) must be one of the AME messages the
services published: same size, resolution, origin and cells, same pixels.
"""

from __future__ import annotations

import os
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
os.environ.setdefault("MUJOCO_GL", "egl")

from common.keys import Keys  # noqa: E402
from common.schema import AttentivenessMap, OccupancyGrid, RgbdFrame  # noqa: E402
from services.foxglove.config import FoxgloveConfig  # noqa: E402
from services.foxglove.node import FoxgloveNode  # noqa: E402
from services.mapper.config import MapperConfig  # noqa: E402
from services.mapper.node import MapperNode  # noqa: E402
from services.memory.config import MemoryConfig  # noqa: E402
from services.memory.node import MemoryNode  # noqa: E402
from services.saliency.config import SaliencyConfig  # noqa: E402
from services.saliency.node import SaliencyNode  # noqa: E402
from services.sim.config import SimConfig  # noqa: E402
from services.sim.node import SimNode  # noqa: E402
from tests.foxglove_client import FoxgloveClient  # noqa: E402
from tests.kit import start_service_thread, wait_for  # noqa: E402

K = Keys()


class Seen:
    """Every AME message on one key, decoded, as the services published them."""

    def __init__(self, session, key, cls, keep: int = 200):
        self.items, self._lock, self._cls, self._keep = [], threading.Lock(), cls, keep
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        msg = self._cls.decode(sample.payload.to_bytes())
        with self._lock:
            self.items = (self.items + [msg])[-self._keep :]

    def snapshot(self):
        with self._lock:
            return list(self.items)


def _grid_source(g, seen: Seen, dtype):
    """The AME grid this Foxglove Grid was made from, or None."""
    rows = len(g.data) // g.row_stride if g.row_stride else 0
    data = np.frombuffer(g.data, dtype).reshape(rows, g.column_count)
    for m in reversed(seen.snapshot()):
        if (
            m.data.shape == data.shape
            and np.array_equal(m.data, data)
            and m.origin == pytest.approx((g.pose.position.x, g.pose.position.y))
            and m.resolution_m == pytest.approx(g.cell_size.x)
        ):
            return m
    return None


def _frame_source(img, seen: Seen):
    for f in reversed(seen.snapshot()):
        if (f.width, f.height) == (img.width, img.height) and f.rgb.tobytes() == img.data:
            return f
    return None


def test_live_pipeline_in_foxglove(zenoh_router, zsession):
    s = zsession()
    occ_seen = Seen(s, K.map_occupancy, OccupancyGrid)
    att_seen = Seen(s, K.map_attentiveness, AttentivenessMap)
    frames_seen = Seen(s, K.camera_rgbd, RgbdFrame, keep=100)
    nodes = []
    try:
        bridge = start_service_thread(
            FoxgloveNode, FoxgloveConfig(port=0, camera_format="raw"), zenoh_router
        )
        nodes.append(bridge)
        client = FoxgloveClient(f"ws://127.0.0.1:{bridge.node.port}")
        topics = ("/map/occupancy", "/map/attentiveness", "/camera/image", "/tf")
        wait_for(lambda: all(client.channel(t) for t in topics), 10.0, what="advertisements")
        assert client.channel("/map/occupancy")["schemaName"] == "foxglove.Grid"
        assert client.channel("/camera/image")["schemaName"] == "foxglove.RawImage"
        client.subscribe(*topics)
        wait_for(
            lambda: all(bridge.node.chans.has_sinks(t) for t in topics),
            10.0,
            what="subscriptions at the server",
        )
        for cls, cfg in (
            (MemoryNode, MemoryConfig()),
            (MapperNode, MapperConfig()),
            (SaliencyNode, SaliencyConfig()),
            (SimNode, SimConfig(width_px=160, height_px=120)),
        ):
            nodes.append(start_service_thread(cls, cfg, zenoh_router))

        def decoded_with_source(topic, find):
            for m in reversed(client.messages(topic)):
                src = find(m)
                if src is not None:
                    return m, src
            return None

        occ, occ_src = wait_for(
            lambda: decoded_with_source(
                "/map/occupancy", lambda g: _grid_source(g, occ_seen, np.int8)
            ),
            60.0,
            0.2,
            "a Foxglove Grid made from the mapper's occupancy",
        )
        img, frame_src = wait_for(
            lambda: decoded_with_source("/camera/image", lambda i: _frame_source(i, frames_seen)),
            60.0,
            0.2,
            "a Foxglove image made from a sim frame",
        )
        att, att_src = wait_for(
            lambda: decoded_with_source(
                "/map/attentiveness", lambda g: _grid_source(g, att_seen, "<f4")
            ),
            60.0,
            0.2,
            "a Foxglove Grid made from the memory's attentiveness map",
        )
        tf = wait_for(lambda: client.messages("/tf"), 30.0, 0.2, "transforms")
    finally:
        for n in reversed(nodes):
            n.stop()

    h, w = occ_src.data.shape
    assert (len(occ.data) // occ.row_stride, occ.column_count) == (h, w)
    assert occ.cell_size.x == pytest.approx(occ_src.resolution_m)
    assert (occ.pose.position.x, occ.pose.position.y) == pytest.approx(occ_src.origin)
    r, c = np.argwhere(occ_src.data == occ_src.data.max())[0]  # a cell that says most
    assert np.frombuffer(occ.data, np.int8)[r * occ.row_stride + c] == occ_src.data[r, c]
    assert (img.width, img.height, img.encoding) == (160, 120, "rgb8")
    assert img.data == frame_src.rgb.tobytes()
    assert att.column_count == att_src.data.shape[1]
    assert {t.child_frame_id for m in tf for t in m.transforms} >= {"base_link"}
