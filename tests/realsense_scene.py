"""A RealSense recording of a synthetic scene, made with librealsense's software device.

The software device has a depth sensor (z16, 1 mm units) and a colour sensor (rgb8) with the
same intrinsics and an identity extrinsic; librealsense's recorder writes what they stream,
so the camera service replays it through the same ``rs.pipeline`` + ``rs.align`` path as a
real device. The scene is drawn by services/mapper/scene.py: the floor plane, a box and a
wall at known distances, seen from the mapper's default ``base_T_camera`` with the robot at
the world origin.
"""

import time

import numpy as np

from services.mapper.config import MapperConfig
from services.mapper.scene import Box, intrinsics, render

rs = __import__("pytest").importorskip(
    "pyrealsense2",
    reason="pyrealsense2 (extra ame[realsense]) has no wheel for this Python "
    "or platform, or libusb-1.0 is missing",
    exc_type=ImportError,
)

W, H, FPS = 160, 120, 30
K = intrinsics(W, H, 70.0)
BOX = Box((2.0, -0.25, 0.0), (2.4, 0.25, 1.0), 0.9)  # front face 2.0 m ahead of the base
WALL = Box((4.0, -3.0, 0.0), (4.2, 3.0, 1.4), 0.2)
BASE_T_CAMERA = np.array(MapperConfig().base_T_camera, float).reshape(4, 4)


def scene():
    """(rgb uint8 H x W x 3, depth in mm uint16 H x W, depth in m float32) of the scene."""
    depth_m, _ = render([BOX, WALL], BASE_T_CAMERA, K, W, H)
    mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * 1000.0).astype(np.uint16)
    rgb = np.full((H, W, 3), 90, np.uint8)
    rgb[:, :, 0] = np.clip(mm // 20, 0, 255).astype(np.uint8)  # some structure per pixel
    return rgb, mm, depth_m


def _stream(kind, uid, fmt, bpp):
    intr = rs.intrinsics()
    intr.width, intr.height = W, H
    intr.fx, intr.fy, intr.ppx, intr.ppy = K
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    s = rs.video_stream()
    s.type, s.index, s.uid = kind, 0, uid
    s.width, s.height, s.fps, s.bpp, s.fmt = W, H, FPS, bpp, fmt
    s.intrinsics = intr
    return s


def record(path: str, frames: int = 20, start_ms: float = 5_000.0) -> int:
    """Write ``frames`` framesets of the scene to ``path`` (hardware-clock stamps at 30 Hz)."""
    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "AME synthetic scene")
    dev.register_info(rs.camera_info.serial_number, "000000000001")
    depth_sensor, color_sensor = dev.add_sensor("Depth"), dev.add_sensor("Color")
    depth_profile = depth_sensor.add_video_stream(_stream(rs.stream.depth, 0, rs.format.z16, 2))
    depth_sensor.add_read_only_option(rs.option.depth_units, 0.001)
    color_profile = color_sensor.add_video_stream(_stream(rs.stream.color, 1, rs.format.rgb8, 3))
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    depth_profile.register_extrinsics_to(color_profile, ext)
    rec = rs.recorder(path, dev)
    sensors = {s.get_info(rs.camera_info.name): s for s in rec.query_sensors()}
    for name, prof in (("Depth", depth_profile), ("Color", color_profile)):
        sensors[name].open(prof)
        sensors[name].start(lambda f: None)
    rgb, mm, _ = scene()
    t0 = time.monotonic()
    for i in range(frames):
        # paced like a camera: the recorder stamps what it writes with the host clock and a
        # real-time playback follows those stamps
        delay = t0 + i / FPS - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t = start_ms + i * 1000.0 / FPS
        for sensor, prof, pixels, bpp in (
            (depth_sensor, depth_profile, mm, 2),
            (color_sensor, color_profile, rgb, 3),
        ):
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride = pixels, bpp, bpp * W
            f.timestamp, f.domain, f.frame_number = t, rs.timestamp_domain.hardware_clock, i
            f.profile = prof.as_video_stream_profile()
            if sensor is depth_sensor:
                f.depth_units = 0.001
            sensor.on_video_frame(f)
    for s in sensors.values():
        s.stop()
        s.close()
    del rec, sensors  # the recorder writes the file when it goes
    return frames


def recording_suffix() -> str:
    """The extension this librealsense records to: .db3 (rosbag2) in 2.59, .bag before."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        try:
            rs.recorder(str(Path(d) / "probe.bag"), rs.software_device())
            return ".bag"
        except RuntimeError as exc:
            return ".db3" if ".db3" in str(exc) else ".bag"
