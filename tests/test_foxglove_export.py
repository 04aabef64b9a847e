"""``ame export`` and ``ame record --foxglove``: MCAP files in Foxglove's schemas, read back
with the ``mcap`` reader and decoded with foxglove-schemas-protobuf (not the SDK)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import pytest

pytest.importorskip(
    "foxglove", reason="ame export needs foxglove-sdk (pip install 'ame[foxglove]')"
)
pytest.importorskip(
    "foxglove_schemas_protobuf", reason="the independent decoder is foxglove-schemas-protobuf"
)

from mcap.reader import make_reader  # noqa: E402

from common.keys import Keys  # noqa: E402
from common.recording import McapRecorder, read_messages  # noqa: E402
from common.schema import HapticForce, SaliencyMap, SimEvent, VelocityCommand  # noqa: E402
from tests.foxglove_client import protobuf_class  # noqa: E402
from tests.foxglove_samples import attentiveness, frame, occupancy, odom  # noqa: E402
from tests.kit import Putter, interrupt, service_process, wait_for  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
K = Keys()


def read_foxglove(path: Path):
    """{topic: [decoded message]} and {topic: schema name}, via the mcap reader only."""
    msgs, schemas = {}, {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                decoded = protobuf_class(schema.name)()
                decoded.ParseFromString(message.data)
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return msgs, schemas


def write_msgpack_recording(path: Path, n_frames=3, n_odom=5, n_occ=2, n_att=2, n_force=4):
    """A short recording as ``ame record`` writes it, with a bad payload and a key that
    has no Foxglove view (cmd_vel)."""
    rec = McapRecorder(path, "satyrr")
    for i in range(n_odom):
        rec.offer(K.odom, odom(i + 1, x=1.0 + 0.1 * i).encode())
    for i in range(n_frames):
        rec.offer(K.camera_rgbd, frame(i + 1).encode())
    for i in range(n_occ):
        rec.offer(K.map_occupancy, occupancy(i + 1, value=50 + i).encode())
    for i in range(n_att):
        rec.offer(K.map_attentiveness, attentiveness(i + 1).encode())
    for i in range(n_force):
        rec.offer(
            K.haptics_force,
            HapticForce(1.0 + i, i, "amgpf", (1.0, float(i)), force_gpf=(2.0, float(i))).encode(),
        )
    rec.offer(K.sim_events, SimEvent(2.0, 1, "goal", {"completion_time_s": 12.5}).encode())
    rec.offer(K.cmd_vel, VelocityCommand(2.0, 1, 0.1, 0.0).encode())
    rec.offer(K.map_occupancy, b"\x93broken")
    rec.close()
    return {"frames": n_frames, "odom": n_odom, "occ": n_occ, "att": n_att, "force": n_force}


def test_export_converts_a_msgpack_recording(tmp_path):
    src, dst = tmp_path / "run.mcap", tmp_path / "run-foxglove.mcap"
    n = write_msgpack_recording(src)
    r = subprocess.run(
        [sys.executable, "-m", "ame.cli", "export", str(src), str(dst)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "1 bad payloads skipped" in r.stderr and "map/occupancy: 1" in r.stderr

    msgs, schemas = read_foxglove(dst)
    counts = {t: len(v) for t, v in msgs.items()}
    assert counts == {
        "/camera/image": n["frames"],
        "/camera/depth": n["frames"],
        "/camera/calibration": n["frames"],
        "/tf": n["odom"] + n["frames"],  # world->base_link, base_link->camera
        "/map/occupancy": n["occ"],
        "/map/attentiveness": n["att"],
        "/haptics/force": n["force"],
        "/haptics/stats": n["force"],
        "/sim/events": 1,
    }
    assert schemas["/camera/image"] == "foxglove.CompressedImage"
    assert schemas["/map/occupancy"] == "foxglove.Grid"
    assert schemas["/haptics/stats"] == "ame.HapticStats"

    # values against the AME messages, and log times kept from the recording
    src_times = {
        k: [t for key, t, _ in read_messages(src) if key == k]
        for k in (K.map_occupancy, K.camera_rgbd)
    }
    (t0, g0), (t1, g1) = msgs["/map/occupancy"]
    assert [t0, t1] == src_times[K.map_occupancy][:2]
    occ = occupancy(2, value=51)
    assert g1.column_count == 5 and len(g1.data) == occ.data.size
    assert (g1.pose.position.x, g1.pose.position.y) == pytest.approx(occ.origin)
    assert np.frombuffer(g1.data, np.int8).reshape(4, 5)[2, 3] == 51
    import cv2

    img = msgs["/camera/image"][0][1]
    rgb = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert rgb.shape == (6, 8, 3) and img.format == "jpeg"
    assert [t for t, _ in msgs["/camera/image"]] == src_times[K.camera_rgbd]
    stats = [m for _, m in msgs["/haptics/stats"]]
    assert [s["force_y_n"] for s in stats] == [0.0, 1.0, 2.0, 3.0]

    # the msgpack input is untouched and still replayable
    assert sum(1 for _ in read_messages(src)) == 19


def write_saliency_stream(path: Path, n: int, early_every: int):
    """``n`` frames, each with its saliency map; every ``early_every``-th map was recorded
    before its frame (the saliency service can beat the frame to the recorder by ms)."""
    rec = McapRecorder(path, "satyrr")
    for i in range(1, n + 1):
        f = frame(i, h=12, w=16)
        s = SaliencyMap(f.stamp, f.seq, "itti", np.full((3, 4), 0.5, np.float32))
        pair = [(K.camera_rgbd, f), (K.saliency, s)]
        for key, msg in pair[::-1] if i % early_every == 0 else pair:
            rec.offer(key, msg.encode())
    rec.close()


def test_export_draws_heat_and_overlay_for_saliency_recorded_before_its_frame(tmp_path):
    """issue 27.5: 5 of 150 maps had no /saliency/heat in an export (look-back only)."""
    from services.foxglove.recording import export

    src, dst = tmp_path / "run.mcap", tmp_path / "run-foxglove.mcap"
    write_saliency_stream(src, n=60, early_every=6)  # 10 maps before their frame
    counts = export(src, dst)
    msgs, _ = read_foxglove(dst)
    assert len(msgs["/saliency"]) == 60
    assert len(msgs["/saliency/heat"]) == 60 and len(msgs["/saliency/overlay"]) == 60
    # each heat image carries its saliency map's log time
    assert [t for t, _ in msgs["/saliency/heat"]] == [t for t, _ in msgs["/saliency"]]
    assert counts.converted[K.saliency] == 60


MOUNT = [0.0, 0.0, 1.0, 0.2, -1.0, 0.0, 0.0, 0.05, 0.0, -1.0, 0.0, 0.7, 0.0, 0.0, 0.0, 1.0]


def camera_transforms(msgs) -> list:
    return [
        t
        for _ns, m in msgs.get("/tf", [])
        for t in m.transforms
        if (t.parent_frame_id, t.child_frame_id) == ("base_link", "camera")
    ]


def test_a_recording_of_a_real_camera_exports_the_camera_at_the_mappers_mount(
    zenoh_router, zsession, tmp_path
):
    """issue 27.4: ame record keeps the mapper's base_T_camera, ame export places the camera."""
    from common.config import build_section
    from services.foxglove.recording import export
    from services.mapper.config import MapperConfig
    from services.mapper.node import MapperNode
    from tests.kit import start_service_thread

    src, dst = tmp_path / "real.mcap", tmp_path / "real-foxglove.mcap"
    mapper = start_service_thread(
        MapperNode, build_section(MapperConfig, {"base_T_camera": MOUNT}), zenoh_router
    )
    try:
        with service_process("ame.cli", "record", str(src), "--connect", zenoh_router) as rec:
            s = zsession()
            put = Putter(s)

            def status():
                replies = [r for r in s.get(K.config("recorder"), timeout=1.0) if r.ok]
                return replies and msgpack.unpackb(replies[0].ok.payload.to_bytes())

            wait_for(status, 30.0, what="the recorder")
            for i in range(3):
                put.put(
                    K.camera_rgbd, dataclasses.replace(frame(i + 1), T_world_camera=None).encode()
                )
            wait_for(lambda: status()["written"] >= 3, 15.0, what="the frames recorded")
            wait_for(lambda: status()["camera_mount"] == MOUNT, 15.0, what="the mapper's mount")
            assert interrupt(rec, 15.0) == 0
    finally:
        mapper.stop()
    with open(src, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert json.loads(meta["mapper"]["base_T_camera"]) == MOUNT
    counts = export(src, dst)
    assert counts.mount
    msgs, _ = read_foxglove(dst)
    placed = camera_transforms(msgs)
    assert len(placed) == 3  # one with every frame
    t = placed[0]
    assert (t.translation.x, t.translation.y, t.translation.z) == pytest.approx((0.2, 0.05, 0.7))


def test_record_foxglove_places_frames_after_the_mapper_answered(tmp_path):
    """ame record --foxglove: the mapper's mount, as metadata, places the later frames."""
    from services.foxglove.recording import FoxgloveMcapWriter

    out = FoxgloveMcapWriter(tmp_path / "live.mcap", "satyrr")
    real = [dataclasses.replace(frame(i), T_world_camera=None).encode() for i in (1, 2)]
    out.write(K.camera_rgbd, real[0], 1_000)
    out.write_metadata("mapper", {"base_T_camera": json.dumps(MOUNT)})
    out.write(K.camera_rgbd, real[1], 2_000)
    out.close()
    msgs, _ = read_foxglove(tmp_path / "live.mcap")
    (t,) = camera_transforms(msgs)  # the second frame only: the first came before the mount
    assert t.timestamp.nanos == 2_000 and t.translation.z == pytest.approx(0.7)
    assert out.counts.mount


def test_export_refuses_what_it_cannot_convert(tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "ame.cli", "export", *map(str, args)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )

    r = run(tmp_path / "missing.mcap", tmp_path / "out.mcap")
    assert r.returncode == 2 and "does not exist" in r.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    r = run(junk, tmp_path / "out.mcap")
    assert r.returncode == 2 and "not an MCAP file" in r.stderr
    src = tmp_path / "run.mcap"
    write_msgpack_recording(src)
    r = run(src, src)
    assert r.returncode == 2 and "different file" in r.stderr
    once = tmp_path / "once.mcap"
    assert run(src, once).returncode == 0
    r = run(once, tmp_path / "twice.mcap")  # already Foxglove: nothing to convert
    assert r.returncode == 2 and "no msgpack channels" in r.stderr


def test_record_foxglove_writes_foxglove_schemas(zenoh_router, zsession, tmp_path):
    out = tmp_path / "live.mcap"
    with service_process(
        "ame.cli", "record", "--foxglove", str(out), "--connect", zenoh_router
    ) as rec:
        s = zsession()
        put = Putter(s)
        put.put(K.odom, odom(1).encode())
        for i in range(3):
            put.put(K.map_occupancy, occupancy(i + 1, value=10 + i).encode())
        put.put(K.camera_rgbd, frame(1).encode())
        put.put(K.map_occupancy, b"junk")

        def written():
            replies = [r for r in s.get(K.config("recorder"), timeout=1.0) if r.ok]
            st = replies and msgpack.unpackb(replies[0].ok.payload.to_bytes())
            return st and st["format"] == "foxglove" and st["written"] >= 1 + 3 + 4

        wait_for(written, 15.0, what="the recorder to convert what it got")
        assert interrupt(rec, 15.0) == 0
        assert b"Foxglove messages on" in rec.stderr.read()
    msgs, schemas = read_foxglove(out)
    assert Counter({t: len(v) for t, v in msgs.items()}) == Counter(
        {
            "/tf": 2,
            "/map/occupancy": 3,
            "/camera/image": 1,
            "/camera/depth": 1,
            "/camera/calibration": 1,
        }
    )
    grids = [g for _, g in msgs["/map/occupancy"]]
    assert [np.frombuffer(g.data, np.int8).reshape(4, 5)[2, 3] for g in grids] == [10, 11, 12]
    assert schemas["/tf"] == "foxglove.FrameTransforms"


def test_the_layout_file_is_the_builders_and_reads_only_served_topics():
    from services.foxglove import layout
    from services.foxglove.channels import topic_types

    path = ROOT / "deploy" / "foxglove" / "ame-layout.json"
    committed = json.loads(path.read_text())
    assert committed == layout.build(), (
        "deploy/foxglove/ame-layout.json is stale: python -m services.foxglove.layout > it"
    )
    used = layout.topics_used(committed)
    assert used <= set(topic_types("jpeg")), used - set(topic_types("jpeg"))
    assert {
        "/camera/image",
        "/saliency/heat",
        "/map/occupancy",
        "/map/attentiveness",
        "/haptics/force",
        "/haptics/stats",
    } <= used

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(committed["layout"])) == sorted(committed["configById"])
