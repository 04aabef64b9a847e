"""ROS 2 bridge core: conversions and decisions on tiny hand-made inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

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

YAW90 = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # x, y, z, w


def test_odometry_twist_is_rotated_from_the_base_to_the_world():
    st = odometry_to_ame((1.0, 2.0, 0.0), YAW90, (1.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    assert st.orientation == pytest.approx((math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)))
    assert st.linear_velocity == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)  # forward = +y
    assert st.angular_velocity == pytest.approx((0.0, 0.0, 0.5))
    assert st.position == (1.0, 2.0, 0.0)


@pytest.mark.parametrize("q", [(0, 0, 0, 0), (0, 0, 0, 2.0)])
def test_odometry_with_a_bad_quaternion_is_refused(q):
    with pytest.raises(InputError, match="quaternion"):
        odometry_to_ame((0, 0, 0), q, (0, 0, 0), (0, 0, 0))


def test_odometry_with_nan_is_refused():
    with pytest.raises(InputError, match="NaN"):
        odometry_to_ame((math.nan, 0, 0), YAW90, (0, 0, 0), (0, 0, 0))


def test_colour_encodings_and_row_padding():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    bgr = rgb[:, :, ::-1]
    padded = np.zeros((2, 12), np.uint8)  # step 12 > 9 bytes per row
    padded[:, :9] = bgr.reshape(2, 9)
    out = color_to_rgb(2, 3, "bgr8", 0, 12, padded.reshape(-1))
    assert np.array_equal(out, rgb) and out.flags.c_contiguous
    rgba = np.concatenate([rgb, np.full((2, 3, 1), 255, np.uint8)], axis=2)
    assert np.array_equal(color_to_rgb(2, 3, "rgba8", 0, 12, rgba.reshape(-1)), rgb)
    mono = color_to_rgb(1, 2, "mono8", 0, 2, np.array([5, 9], np.uint8))
    assert mono.tolist() == [[[5, 5, 5], [9, 9, 9]]]


def test_depth_in_millimetres_and_metres():
    mm = np.array([[0, 1000], [2500, 65535]], dtype="<u2")
    d = depth_to_metres(2, 2, "16UC1", 0, 4, mm.view(np.uint8).reshape(-1), max_m=20.0)
    assert d.dtype == np.float32 and np.allclose(d, [[0, 1.0], [2.5, 0.0]])
    be = mm.astype(">u2")
    assert np.array_equal(
        depth_to_metres(2, 2, "16UC1", 1, 4, be.view(np.uint8).reshape(-1), max_m=20.0), d
    )
    m = np.array([[np.nan, 1.5], [np.inf, 0.1]], dtype="<f4")
    d = depth_to_metres(2, 2, "32FC1", 0, 8, m.view(np.uint8).reshape(-1), min_m=0.2)
    assert np.allclose(d, [[0, 1.5], [0, 0]])


@pytest.mark.parametrize(
    "h,w,enc,step,n,match",
    [
        (0, 0, "rgb8", 0, 0, "0x0"),
        (2, 2, "rgb8", 6, 11, "needs 12"),
        (2, 2, "rgb8", 5, 10, "step"),
        (2, 2, "yuv422", 4, 8, "encoding"),
    ],
)
def test_bad_images_are_refused(h, w, enc, step, n, match):
    with pytest.raises(InputError, match=match):
        color_to_rgb(h, w, enc, 0, step, np.zeros(n, np.uint8))


def test_intrinsics_from_camera_info():
    K, w, h = intrinsics(480, 640, [600, 0, 320, 0, 610, 240, 0, 0, 1])
    assert K == (600, 610, 320, 240) and (w, h) == (640, 480)
    with pytest.raises(InputError):
        intrinsics(480, 640, [0] * 9)
    with pytest.raises(InputError):
        intrinsics(480, 640, [math.nan] * 9)


def test_pairer_pairs_by_stamp_within_tolerance_and_limits_the_rate():
    p = RgbdPairer(tolerance_s=0.01, min_period_s=0.1)
    assert p.add("color", 1.000, "c0") is None
    assert p.add("depth", 1.030, "d1") is None  # 30 ms off: no pair
    assert p.add("color", 1.032, "c1") == (1.032, "c1", "d1")
    assert p.unpaired == 1  # c0 aged out
    assert p.add("depth", 1.066, "d2") is None
    assert p.add("color", 1.065, "c2") is None  # a pair, but only 33 ms after the last
    assert p.rate_skipped == 1
    p.add("color", 1.133, "c3")
    assert p.add("depth", 1.134, "d3") == (1.134, "c3", "d3")


def test_grids_keep_the_row_major_layout_from_the_origin():
    occ = np.array([[-1, 0, 100], [50, 0, -1]], np.int8)  # rows along y
    g = occupancy_to_ros(occ, 0.05, (1.0, -2.0))
    assert (g.width, g.height) == (3, 2) and g.origin_xy == (1.0, -2.0)
    assert g.data.tolist() == [-1, 0, 100, 50, 0, -1]  # data[y * width + x]
    a = attentiveness_to_ros(np.array([[0.0, 0.004, 0.5, 1.0]], np.float32), 0.02, (0, 0))
    assert a.data.tolist() == [0, 0, 50, 100] and a.data.dtype == np.int8
    with pytest.raises(InputError):
        attentiveness_to_ros(np.array([[np.nan]]), 0.02, (0, 0))


def test_command_gate_sends_one_zero_when_stale_then_nothing():
    g = CommandGate(0.2)
    assert g.tick(0.0) is None  # never commanded: nothing to stop
    assert g.command(0.3, 0.1, 1.0) == (0.3, 0.1)
    assert g.tick(1.1) is None
    assert g.tick(1.25) == (0.0, 0.0)
    assert g.tick(1.3) is None and g.tick(9.0) is None
    assert g.command(0.1, 0.0, 10.0) == (0.1, 0.0)
    assert g.tick(10.3) == (0.0, 0.0)
    assert g.shutdown() == (0.0, 0.0) and g.zeros_sent == 3
    with pytest.raises(InputError):
        g.command(math.nan, 0.0, 11.0)


def test_throttle_and_stamps():
    t = Throttle(0.1)
    assert [t.ready(x) for x in (0.0, 0.05, 0.1, 0.15)] == [True, False, True, False]
    assert split_stamp(1.5) == (1, 500_000_000)
    assert split_stamp(1700000000.000000001)[0] == 1700000000


def test_split_stamp_keeps_the_floats_own_nanoseconds():
    # 1700000001.75 is exact in float64; multiplying it by 1e9 first gave 750000128
    assert split_stamp(1700000001.75) == (1700000001, 750_000_000)
    assert split_stamp(-0.25) == (-1, 750_000_000)
    assert split_stamp(2.9999999999) == (3, 0)  # rounds up into the next second
    assert join_stamp(1700000001, 750_000_000) == 1700000001.75


def _round_trip_share(stamps, through) -> float:
    """The share of ``(sec, nanosec)`` that come back equal through ``through``."""
    from common.schema import Odometry

    ok = 0
    for sec, ns in stamps:
        f = through.add(sec, ns) if through else join_stamp(sec, ns)
        # as AME carries it: a msgpack float64 in a message
        f = Odometry.decode(
            Odometry(
                stamp=f,
                seq=1,
                position=(0, 0, 0),
                orientation=(1, 0, 0, 0),
                linear_velocity=(0, 0, 0),
                angular_velocity=(0, 0, 0),
            ).encode()
        ).stamp
        ok += (through.to_ros(f) if through else split_stamp(f)) == (sec, ns)
    return ok / len(stamps)


@pytest.mark.parametrize("step_ns", [1000, 1])  # microsecond-aligned, any nanosecond
def test_ros_stamps_come_back_exactly_through_ame(step_ns):
    rng = np.random.default_rng(7)
    secs = rng.integers(1_600_000_000, 1_800_000_000, 2000)
    nss = rng.integers(0, 1_000_000_000 // step_ns, 2000) * step_ns
    stamps = [(int(a), int(b)) for a, b in zip(secs, nss, strict=True)]
    book = RosStamps()
    assert _round_trip_share(stamps, book) == 1.0
    assert book.hits == len(stamps) and book.misses == 0
    # through the float alone a stamp near 1.7e9 s is only good to 238 ns
    assert _round_trip_share(stamps, None) < 0.05


def test_ros_stamps_keep_the_newest_and_fall_back_to_the_nearest_nanosecond():
    book = RosStamps(keep=2)
    f1, f2, f3 = book.add(10, 1), book.add(20, 2), book.add(30, 3)
    assert book.to_ros(f3) == (30, 3) and book.to_ros(f2) == (20, 2)
    assert book.to_ros(f1) == split_stamp(f1) and book.misses == 1  # aged out
    assert book.to_ros(1700000001.75) == (1700000001, 750_000_000)  # AME's own stamp
    with pytest.raises(InputError):
        book.add(1, 1_000_000_000)


def test_clock_offset_is_the_remote_clock_less_the_smallest_delay():
    rng = np.random.default_rng(3)
    c = ClockOffset(window_s=2.0)
    assert c.offset(0.0) is None
    ahead = -1000.0  # the robot's clock is 1000 s behind ours
    for k in range(200):  # 100 Hz, delays of 1..20 ms
        rx = 10.0 + k * 0.01
        c.add(rx + ahead - rng.uniform(0.001, 0.020), rx)
    off = c.offset(12.0)
    assert ahead - 0.0015 < off < ahead
    # the robot's clock drifts by +0.5 s: after one window the estimate follows
    for k in range(300):
        rx = 12.0 + k * 0.01
        c.add(rx + ahead + 0.5 - 0.002, rx)
    assert c.offset(15.0) == pytest.approx(ahead + 0.498)
    assert c.offset(17.5) is None  # nothing for longer than the window
