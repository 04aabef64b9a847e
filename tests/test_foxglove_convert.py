"""The converter on its own (convert.py): what it builds from which AME messages, in which
order they come. Needs the SDK's message classes (foxglove-sdk) and, to read them back,
foxglove-schemas-protobuf; no server, no Zenoh."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip(
    "foxglove", reason="the converter builds foxglove-sdk messages (pip install 'ame[foxglove]')"
)

pytest.importorskip(
    "foxglove_schemas_protobuf", reason="the independent decoder is foxglove-schemas-protobuf"
)

from foxglove_schemas_protobuf.RawImage_pb2 import RawImage  # noqa: E402

from common.geometry import quat_to_matrix  # noqa: E402
from common.schema import SaliencyMap  # noqa: E402
from services.foxglove import convert as cv  # noqa: E402
from services.foxglove import core  # noqa: E402
from tests.foxglove_samples import frame, odom  # noqa: E402


def saliency_of(f, value: float = 0.5) -> SaliencyMap:
    """The saliency service's map for frame ``f``: the frame's seq and stamp."""
    return SaliencyMap(f.stamp, f.seq, "itti", np.full((3, 4), value, np.float32))


def topics(outs) -> list[str]:
    return [o[0] for o in outs]


def test_a_saliency_map_before_its_frame_gets_heat_and_overlay_when_the_frame_comes():
    """issue 27.5: the map can come a few ms before its frame; it was drawn without them."""
    conv = cv.Converter()
    f = frame(5, h=6, w=8)
    s = saliency_of(f)
    assert topics(conv.convert(s, 1_000)) == [cv.T_SALIENCY]  # no frame yet
    assert conv.take_joined() == []
    conv.observe(frame(4))  # an older frame is not its frame
    assert not conv.has_joined()
    conv.observe(f)
    assert conv.has_joined()
    joined = conv.take_joined()
    assert [(t, ns) for t, _m, ns in joined] == [(cv.T_HEAT, 1_000), (cv.T_OVERLAY, 1_000)]
    heat = RawImage()
    heat.ParseFromString(joined[0][1].encode())
    assert (heat.width, heat.height, heat.encoding) == (8, 6, "rgba8")
    assert heat.timestamp.nanos == 1_000  # the saliency map's own log time
    assert conv.take_joined() == [] and conv.unpaired == 0


def test_a_frame_before_its_saliency_map_still_joins_at_once():
    conv = cv.Converter()
    f = frame(3)
    conv.observe(f)
    assert topics(conv.convert(saliency_of(f), 1)) == [cv.T_SALIENCY, cv.T_HEAT, cv.T_OVERLAY]
    assert conv.take_joined() == []


def test_held_saliency_maps_are_bounded_and_given_up_when_a_newer_frame_passes():
    conv = cv.Converter(saliency_hold=2)
    maps = [saliency_of(frame(i)) for i in (1, 2, 3)]
    for i, s in enumerate(maps):
        conv.convert(s, i)
    assert conv.unpaired == 1  # three held, room for two: the oldest is dropped
    conv.observe(frame(3))  # frame 3 came; frame 2's will not come after a newer one
    assert [ns for _t, _m, ns in conv.take_joined()] == [2, 2]
    assert conv.unpaired == 2
    conv.observe(frame(2))  # too late: nothing is held for it any more
    assert conv.take_joined() == []


def test_a_frame_with_the_same_seq_from_another_run_is_not_its_frame():
    conv = cv.Converter()
    conv.observe(frame(7))
    other_run = SaliencyMap(frame(7).stamp + 50.0, 7, "itti", np.zeros((3, 4), np.float32))
    assert topics(conv.convert(other_run, 1)) == [cv.T_SALIENCY]


def test_nothing_is_held_when_nobody_wants_heat_or_overlay():
    conv = cv.Converter()
    conv.convert(saliency_of(frame(9)), 1, wanted=lambda t: t == cv.T_SALIENCY)
    conv.observe(frame(9))
    assert not conv.has_joined()


MOUNT = [0.0, 0.0, 1.0, 0.08, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0]


def camera_transform(outs):
    """The base_link -> camera transform in the converter's /tf output, decoded; or None."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    for topic, m in outs:
        if topic == cv.T_TF:
            tf = FrameTransforms()
            tf.ParseFromString(m.encode())
            (t,) = tf.transforms
            return t
    return None


def test_a_frame_without_a_pose_hangs_the_camera_at_the_mappers_mount():
    """issue 27.4: a real robot's frames carry no pose, so /tf had no base_link -> camera."""
    real = dataclasses.replace(frame(1), T_world_camera=None)
    conv = cv.Converter()
    conv.observe(odom(1))
    assert camera_transform(conv.convert(real, 5)) is None  # no mount known: nothing made up
    conv.set_camera_mount(MOUNT)
    t = camera_transform(conv.convert(real, 5))
    assert (t.parent_frame_id, t.child_frame_id) == ("base_link", "camera")
    assert (t.translation.x, t.translation.y, t.translation.z) == pytest.approx((0.08, 0.0, 0.9))
    q = (t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z)
    np.testing.assert_allclose(quat_to_matrix(q), np.reshape(MOUNT, (4, 4))[:3, :3], atol=1e-9)
    assert t.timestamp.nanos == 5  # the frame's own log time, as its image
    with pytest.raises(ValueError, match="not a rotation"):
        conv.set_camera_mount([1.0] * 16)


def test_a_frame_with_a_pose_still_hangs_the_camera_by_that_pose():
    conv = cv.Converter()
    conv.set_camera_mount(MOUNT)
    f, o = frame(1), odom(1)
    conv.observe(o)
    t = camera_transform(conv.convert(f, 5))
    base = core.pose_matrix(o.position, o.orientation)
    expected = core.relative_transform(base, f.T_world_camera)
    assert t.translation.x == pytest.approx(expected[0, 3])
    assert t.translation.y == pytest.approx(expected[1, 3])
