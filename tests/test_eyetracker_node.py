"""Eye-tracker node over real Zenoh: gaze maps on the saliency key, gaze loss, drop-in pipeline."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from common.config import load_service_config
from common.keys import Keys
from common.perception import depth_saliency, fuse
from common.schema import AttentivenessMap, RgbdFrame, SaliencyMap, VisibleCells
from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.core import GazeSample, foveal_map, gaze_pixel
from services.eyetracker.node import EyetrackerNode
from services.mapper.config import MapperConfig
from services.memory.config import MemoryConfig
from tests.kit import Collector, interrupt, service_process, start_service_thread

K = Keys()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
W, H = 96, 72
INTRINSICS = (80.0, 80.0, 47.5, 35.5)
# camera 0.9 m up, looking along world +x (columns: camera x, y, z in world)
T_WORLD_CAMERA = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0.9], [0, 0, 0, 1]], np.float64)


class FakeGaze:
    """A gaze source the test steers; sample times on time.monotonic."""

    def __init__(self):
        self.x, self.y, self.confidence, self.age_s = 0.5, 0.5, 0.95, 0.0
        self.started = self.closed = False

    def start(self):
        self.started = True

    def latest(self):
        return GazeSample(
            t_s=time.monotonic() - self.age_s, x=self.x, y=self.y, confidence=self.confidence
        )

    def close(self):
        self.closed = True


def frame(seq: int) -> RgbdFrame:
    rgb = np.full((H, W, 3), 90, np.uint8)
    depth = np.full((H, W), 2.0, np.float32)
    depth[:, : W // 3] = 1.2
    return RgbdFrame(
        stamp=500.0 + seq * 0.1,
        seq=seq,
        width=W,
        height=H,
        K=INTRINSICS,
        rgb=rgb,
        depth=depth,
        T_world_camera=T_WORLD_CAMERA,
    )


def counters(session, name="eyetracker"):
    replies = list(session.get(K.config(name) + "?format=json", timeout=2.0))
    if not replies or not replies[0].ok:
        return {}
    return json.loads(replies[0].ok.payload.to_bytes())["counters"]["custom"]


def publish_until(session, predicate, first_seq, what, timeout_s=10.0, period_s=0.05):
    """Publish frames first_seq, first_seq+1, ... until predicate() holds; returns next seq."""
    seq, deadline = first_seq, time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        session.put(K.camera_rgbd, frame(seq).encode())
        seq += 1
        time.sleep(period_s)
    return seq


@pytest.fixture
def gaze():
    return FakeGaze()


def start_node(endpoint, gaze, **cfg):
    return start_service_thread(EyetrackerNode, EyetrackerConfig(**cfg), endpoint, source=gaze)


def test_publishes_a_foveal_map_with_source_gaze(zenoh_router, zsession, gaze):
    gaze.x, gaze.y = 0.25, 0.75
    node = start_node(zenoh_router, gaze, fovea_sigma_deg=3.0)
    try:
        s = zsession()
        got = Collector(s, K.saliency, SaliencyMap)
        publish_until(s, lambda: got.by_seq(), 1, "a gaze map")
        seq, msg = next(iter(got.by_seq().items()))
        assert msg.source == "gaze" and msg.stamp == pytest.approx(500.0 + seq * 0.1)
        expected = foveal_map(W, H, INTRINSICS, gaze_pixel(0.25, 0.75, W, H), 3.0)
        np.testing.assert_allclose(msg.saliency, expected, atol=1e-6)
        row, col = np.unravel_index(np.argmax(msg.saliency), msg.saliency.shape)
        assert abs(row - (0.25 * H - 0.5)) <= 0.5 and abs(col - (0.25 * W - 0.5)) <= 0.5
        assert gaze.started
    finally:
        node.stop()
    assert gaze.closed


def test_depth_fusion_uses_the_saliency_rule(zenoh_router, zsession, gaze):
    node = start_node(zenoh_router, gaze, fuse_depth=True, k_m=0.6, k_d=0.4)
    try:
        s = zsession()
        got = Collector(s, K.saliency, SaliencyMap)
        publish_until(s, lambda: got.by_seq(), 1, "a fused map")
        seq, msg = next(iter(got.by_seq().items()))
        f = frame(seq)
        fovea = foveal_map(W, H, INTRINSICS, gaze_pixel(0.5, 0.5, W, H), 2.0)
        np.testing.assert_allclose(
            msg.saliency, fuse(fovea, depth_saliency(f.depth), 0.6, 0.4), atol=1e-6
        )
    finally:
        node.stop()


@pytest.mark.parametrize(
    "change,reason",
    [
        ({"confidence": 0.1}, "low_confidence"),
        ({"age_s": 5.0}, "timeout"),
        ({"x": 1.5}, "off_screen"),
    ],
)
def test_lost_gaze_publishes_nothing_and_is_counted(zenoh_router, zsession, gaze, change, reason):
    node = start_node(zenoh_router, gaze)
    try:
        s = zsession()
        got = Collector(s, K.saliency, SaliencyMap)
        seq = publish_until(s, lambda: got.by_seq(), 1, "a map while gaze is good")
        for name, value in change.items():
            setattr(gaze, name, value)
        lost_from = seq
        publish_until(
            s, lambda: counters(s).get(f"gaze_lost:{reason}", 0) >= 3, seq, f"gaze_lost:{reason}"
        )
        assert not [q for q in got.by_seq() if q >= lost_from]
    finally:
        node.stop()


def test_mapper_and_memory_run_unchanged_on_gaze(zenoh_router, zsession, gaze):
    """The drop-in claim: the same mapper and memory, fed by the eye tracker."""
    from services.mapper.node import MapperNode
    from services.memory.node import MemoryNode

    nodes = [
        start_service_thread(MapperNode, MapperConfig(), zenoh_router),
        start_service_thread(MemoryNode, MemoryConfig(), zenoh_router),
        start_node(zenoh_router, gaze),
    ]
    try:
        s = zsession()
        visible = Collector(s, K.map_visible, VisibleCells)
        attn = Collector(s, K.map_attentiveness, AttentivenessMap)

        def attentive():
            with attn._lock:
                return attn.msgs and float(attn.msgs[-1].data.max()) > 0.05

        seq = publish_until(s, attentive, 1, "attentiveness from gaze", timeout_s=20.0)
        assert visible.by_seq()
        gaze.confidence = 0.0  # eyes closed
        lost_from = seq
        publish_until(
            s, lambda: counters(s).get("gaze_lost:low_confidence", 0) >= 8, seq, "lost gaze"
        )
        assert not [q for q in visible.by_seq() if q >= lost_from]
    finally:
        for n in reversed(nodes):
            n.stop()


def test_process_with_simulated_gaze_publishes_and_exits_on_sigint(zenoh_router, zsession):
    s = zsession()
    got = Collector(s, K.saliency, SaliencyMap)
    with service_process(
        "services.eyetracker",
        "--connect",
        zenoh_router,
        "--config",
        os.path.join(ROOT, "deploy/config/eyetracker.json5"),
    ) as proc:
        publish_until(s, lambda: got.by_seq(), 1, "a map from the process", timeout_s=20.0)
        assert all(m.source == "gaze" for m in got.by_seq().values())
        assert interrupt(proc) == 0


def test_pupil_source_without_pyzmq_exits_with_the_install_hint(tmp_path):
    # Hide pyzmq from the service whether or not it is installed: a module named zmq that
    # fails to import, first on the path, is what a machine without the package looks like.
    (tmp_path / "zmq.py").write_text("raise ImportError(\"No module named 'zmq'\")\n")
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            p for p in (str(tmp_path), ROOT, os.environ.get("PYTHONPATH", "")) if p
        ),
    )
    proc = subprocess.run(
        [sys.executable, "-m", "services.eyetracker", "--set", "source=pupil"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        env=env,
    )
    assert proc.returncode == 2, proc.stderr
    assert "bash deploy/install.sh --extras pupil" in proc.stderr
    assert "pip install 'ame[pupil]'" in proc.stderr


def test_config_file_matches_the_defaults():
    cfg, _ = load_service_config(
        EyetrackerConfig, os.path.join(ROOT, "deploy/config/eyetracker.json5")
    )
    assert cfg == EyetrackerConfig()
    with pytest.raises(ValueError, match="eyetracker.csv_path"):
        load_service_config(EyetrackerConfig, None, {"source": "csv"})
    with pytest.raises(ValueError, match="eyetracker.k_m"):
        load_service_config(EyetrackerConfig, None, {"k_m": 0.2})
