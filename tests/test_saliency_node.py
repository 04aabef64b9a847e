"""Saliency node through real Zenoh sessions: output contract, bad input, process lifecycle."""

from __future__ import annotations

import dataclasses
import json
import os
import time

import msgpack
import numpy as np
import pytest

from common.config import load_service_config
from common.keys import Keys
from common.perception import FusionParams
from common.schema import RgbdFrame, SaliencyMap, array_to_wire
from services.saliency.config import SaliencyConfig
from services.saliency.core import IttiParams, SaliencyStep
from services.saliency.node import SaliencyNode
from tests.kit import (
    Collector,
    interrupt,
    service_process,
    start_service_thread,
    wait_for,
)

K = Keys()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def frame(seq: int, w: int = 96, h: int = 72, depth_value: float | None = None) -> RgbdFrame:
    rgb = np.full((h, w, 3), 40, np.uint8)
    rgb[h // 3 : h // 2, w // 2 : w // 2 + w // 8] = (255, 0, 0)
    depth = (
        np.full((h, w), 3.0, np.float32)
        if depth_value is None
        else np.full((h, w), depth_value, np.float32)
    )
    depth[:, : w // 4] = 1.0
    return RgbdFrame(
        stamp=1000.0 + seq,
        seq=seq,
        width=w,
        height=h,
        K=(80.0, 80.0, w / 2, h / 2),
        rgb=rgb,
        depth=depth,
    )


def status(session, name="saliency"):
    replies = list(session.get(K.config(name) + "?format=json", timeout=2.0))
    if not replies or not replies[0].ok:
        return None
    return json.loads(replies[0].ok.payload.to_bytes())


@pytest.fixture
def node(zenoh_router):
    handle = start_service_thread(SaliencyNode, SaliencyConfig(), zenoh_router)
    yield handle
    handle.stop()


def put_until(session, predicate, make, what, timeout_s=10.0):
    """Publish make() repeatedly until predicate() holds (discovery takes a moment)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        session.put(K.camera_rgbd, make())
        time.sleep(0.05)


def test_publishes_saliency_with_the_frames_seq_and_stamp(node, zsession):
    s = zsession()
    got = Collector(s, K.saliency, SaliencyMap)
    put_until(s, lambda: 7 in got.seqs(), lambda: frame(7).encode(), "saliency for seq 7")
    msg = next(m for m in got.msgs if m.seq == 7)
    assert msg.source == "itti" and msg.stamp == 1007.0
    assert msg.saliency.shape == (72, 96) and msg.saliency.dtype == np.float32
    assert 0.0 <= msg.saliency.min() and msg.saliency.max() <= 1.0
    expected = SaliencyStep(SaliencyConfig()).frame(frame(7).rgb, frame(7).depth).saliency
    np.testing.assert_allclose(msg.saliency, expected, atol=0.5 / 255 + 1e-6)  # 8-bit wire


def test_bad_input_is_counted_and_the_service_keeps_running(node, zsession):
    s = zsession()
    got = Collector(s, K.saliency, SaliencyMap)
    put_until(s, lambda: 1 in got.seqs(), lambda: frame(1).encode(), "first map")

    def garbage_counted():
        s.put(K.camera_rgbd, b"not msgpack at all")  # the node keeps only the newest
        b = status(s)
        return b and b["counters"]["inputs"][K.camera_rgbd]["decode_errors"] >= 1

    wait_for(garbage_counted, timeout_s=10.0, period_s=0.1, what="a decode error")
    nan = frame(3)
    nan.depth[5, 5] = np.nan
    put_until(s, lambda: 3 in got.seqs(), lambda: nan.encode(), "map of the NaN-depth frame")
    body = wait_for(
        lambda: (
            (b := status(s)) and b["counters"]["custom"].get("depth_nonfinite_frames", 0) >= 1 and b
        ),
        what="NaN counter",
    )
    assert np.isfinite(next(m for m in got.msgs if m.seq == 3).saliency).all()
    put_until(s, lambda: 4 in got.seqs(), lambda: frame(4).encode(), "map after bad input")
    assert body["compute"]["frames"] >= 2


def bad_payloads() -> list[bytes]:
    """Frames a broken producer could send: sizes disagree, wrong dtypes, zero size."""
    good = frame(20).to_dict()
    out = []
    mismatch = dict(good, depth=array_to_wire(np.ones((10, 10), np.float32)))
    out.append(mismatch)
    out.append(dict(good, rgb=array_to_wire(np.zeros((72, 96, 3), np.float32))))
    out.append(dict(good, depth=array_to_wire(np.zeros((72, 96), np.uint16))))
    out.append(
        dict(
            good,
            width=0,
            height=0,
            rgb=array_to_wire(np.zeros((0, 0, 3), np.uint8)),
            depth=array_to_wire(np.zeros((0, 0), np.float32)),
        )
    )
    return [msgpack.packb(d, use_bin_type=True) for d in out]


def test_malformed_frames_are_counted_and_dropped(node, zsession):
    s = zsession()
    got = Collector(s, K.saliency, SaliencyMap)
    put_until(s, lambda: 1 in got.seqs(), lambda: frame(1).encode(), "first map")
    payloads = bad_payloads()

    def all_counted():
        for p in payloads:  # one at a time: the node keeps only the newest
            s.put(K.camera_rgbd, p)
        b = status(s)
        return b and b["counters"]["inputs"][K.camera_rgbd]["decode_errors"] >= 2 * len(payloads)

    wait_for(all_counted, timeout_s=10.0, period_s=0.1, what="decode errors")
    assert 20 not in got.seqs()
    put_until(s, lambda: 21 in got.seqs(), lambda: frame(21).encode(), "map after bad frames")


def test_small_frame_is_rejected_with_a_counter(node, zsession):
    s = zsession()
    put_until(
        s,
        lambda: (
            (b := status(s)) and b["counters"]["custom"].get(f"rejected:{K.camera_rgbd}", 0) >= 1
        ),
        lambda: frame(9, w=12, h=12).encode(),
        "rejection counter",
    )


def test_process_publishes_and_exits_cleanly_on_sigint(zenoh_router, zsession):
    s = zsession()
    got = Collector(s, K.saliency, SaliencyMap)
    with service_process(
        "services.saliency",
        "--connect",
        zenoh_router,
        "--config",
        os.path.join(ROOT, "deploy/config/saliency.json5"),
    ) as proc:
        put_until(
            s, lambda: got.seqs(), lambda: frame(5).encode(), "map from the process", timeout_s=20.0
        )
        assert interrupt(proc) == 0


def test_config_file_matches_the_defaults_and_the_core():
    cfg, _ = load_service_config(SaliencyConfig, os.path.join(ROOT, "deploy/config/saliency.json5"))
    assert cfg == SaliencyConfig()
    # the config section is the core's parameters: the same fields, the same defaults
    for core in (IttiParams, FusionParams):
        for f in dataclasses.fields(core):
            assert getattr(cfg, f.name) == getattr(core(), f.name), f.name
    with pytest.raises(ValueError, match="saliency.k_m"):
        load_service_config(SaliencyConfig, None, {"k_m": 0.9})
    with pytest.raises(ValueError, match="saliency.start_level"):
        load_service_config(SaliencyConfig, None, {"start_level": 5})
