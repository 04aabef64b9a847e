"""The saliency map's 8-bit wire form: exact schema round trip, what it may not carry,
the node publishing it, and the mapper's visible-cell saliency within 0.02 of float32."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from common.keys import Keys
from common.perception import to_8bit
from common.schema import (
    RgbdFrame,
    SaliencyMap,
    SchemaError,
    VisibleCells,
    array_to_wire,
)
from services.mapper.core import MapperParams, Reprojector
from services.mapper.scene import Box, intrinsics, look_at, render, room
from services.saliency.config import SaliencyConfig
from services.saliency.core import SaliencyStep
from services.saliency.node import SaliencyNode
from tests.kit import start_service_thread, wait_for

K = Keys()
HALF_STEP = 0.5 / 255.0


def scene_frame(seed: int, w: int = 640, h: int = 480):
    """A rendered room with boxes (depth) and a colourful RGB image of the same size."""
    rng = np.random.default_rng(seed)
    boxes = room() + [
        Box((float(x), float(y), 0.0), (float(x) + 0.6, float(y) + 0.5, 0.9), 0.5)
        for x, y in rng.uniform(1.5, 6.0, (6, 2))
    ]
    T = look_at((0.5, 4.0, 0.8), float(rng.uniform(-0.4, 0.4)), 0.15)
    Kc = intrinsics(w, h)
    depth, _ = render(boxes, T, Kc, w, h)
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = rng.integers(60, 200, 3)
    for _ in range(25):
        x, y = int(rng.integers(0, w - 40)), int(rng.integers(0, h - 40))
        bw, bh = (int(v) for v in rng.integers(8, 60, 2))
        rgb[y : y + bh, x : x + bw] = rng.integers(0, 256, 3)
    return rgb, depth, Kc, T


def test_quantised_map_round_trips_to_float32_within_half_a_step():
    x = np.random.default_rng(0).random((48, 64)).astype(np.float32)
    x[0, :3] = (0.0, 1.0, 0.5)
    msg = SaliencyMap(stamp=1.0, seq=3, source="itti", saliency=to_8bit(x))
    wire = msgpack.unpackb(msg.encode(), raw=False)
    assert wire["saliency"]["dtype"] == "|u1" and len(wire["saliency"]["data"]) == 48 * 64
    back = SaliencyMap.decode(msg.encode())
    assert back.saliency.dtype == np.float32 and back.saliency.shape == (48, 64)
    assert back.saliency[0, 0] == 0.0 and back.saliency[0, 1] == 1.0
    assert np.abs(back.saliency - x).max() <= HALF_STEP + 1e-7
    f32 = SaliencyMap.decode(SaliencyMap(stamp=1.0, seq=3, source="gaze", saliency=x).encode())
    np.testing.assert_array_equal(f32.saliency, x)  # float32 still travels as is


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 3), np.uint8), np.zeros(5, np.uint8)])
def test_quantised_map_of_the_wrong_shape_is_rejected(bad):
    payload = SaliencyMap(stamp=1.0, seq=1, source="itti", saliency=np.zeros((2, 2), np.uint8))
    d = msgpack.unpackb(payload.encode(), raw=False)
    d["saliency"] = array_to_wire(bad)
    with pytest.raises(SchemaError):
        SaliencyMap.decode(msgpack.packb(d, use_bin_type=True))


def test_only_the_saliency_map_accepts_8_bit_values():
    cells = VisibleCells(
        stamp=1.0,
        seq=1,
        resolution_m=0.02,
        cells=np.zeros((2, 2), np.int32),
        saliency=np.zeros(2, np.float32),
    )
    d = msgpack.unpackb(cells.encode(), raw=False)
    d["saliency"] = array_to_wire(np.zeros(2, np.uint8))
    with pytest.raises(SchemaError):
        VisibleCells.decode(msgpack.packb(d, use_bin_type=True))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_mapper_visible_cell_saliency_stays_within_0_02_of_float32(seed):
    rgb, depth, Kc, T = scene_frame(seed)
    s = SaliencyStep(SaliencyConfig()).pipeline(rgb, depth)
    wire = SaliencyMap(stamp=1.0, seq=seed, source="itti", saliency=to_8bit(s)).encode()
    received = SaliencyMap.decode(wire).saliency
    mapper = Reprojector(MapperParams())
    a = mapper.project(depth, Kc, T, s)
    b = mapper.project(depth, Kc, T, received)
    assert len(a.cells) > 300  # the boxes are seen
    np.testing.assert_array_equal(a.cells, b.cells)
    diff = np.abs(a.saliency - b.saliency)
    assert diff.max() <= 0.02  # the bound
    assert diff.max() <= HALF_STEP + 1e-6  # what rounding gives


def test_node_publishes_the_8_bit_form(zenoh_router, zsession):
    handle = start_service_thread(SaliencyNode, SaliencyConfig(), zenoh_router)
    try:
        s = zsession()
        got = []
        sub = s.declare_subscriber(K.saliency, lambda sample: got.append(sample.payload.to_bytes()))
        rgb, depth, Kc, _ = scene_frame(4, 160, 120)
        frame = RgbdFrame(stamp=5.0, seq=9, width=160, height=120, K=Kc, rgb=rgb, depth=depth)

        def arrived():
            s.put(K.camera_rgbd, frame.encode())
            return bool(got)

        wait_for(arrived, timeout_s=15.0, period_s=0.2, what="a saliency map")
        wire = msgpack.unpackb(got[0], raw=False)
        assert wire["saliency"]["dtype"] == "|u1"
        msg = SaliencyMap.decode(got[0])
        expected = SaliencyStep(SaliencyConfig()).pipeline(rgb, depth)
        assert np.abs(msg.saliency - expected).max() <= HALF_STEP + 1e-6
        sub.undeclare()
    finally:
        handle.stop()
