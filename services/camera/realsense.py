"""librealsense through pyrealsense2: a pipeline of colour + depth aligned to colour.

The only module of the camera service that imports pyrealsense2 (the extra
``ame[realsense]``). A device, a recording (``playback_path``) or a device that is also
recorded (``record_path``) all go through the same ``rs.pipeline`` and ``rs.align``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pyrealsense2 as rs
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        "the camera service needs pyrealsense2: pip install 'ame[realsense]' "
        "(Linux also needs libusb-1.0)"
    ) from exc

from services.camera.config import CameraConfig
from services.camera.core import EndOfRecording, NoDevice


@dataclass
class Capture:
    color: np.ndarray  # H x W x 3 uint8, RGB
    depth_raw: np.ndarray  # H x W uint16, depth units, aligned to colour
    depth_scale_m: float
    intrinsics: tuple  # fx, fy, ppx, ppy of the colour stream
    timestamp_ms: float
    domain: str  # hardware_clock | system_time | global_time
    host_s: float  # host clock when the frameset was taken


def devices() -> list[str]:
    """Serial numbers of the connected devices."""
    return [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]


class RealSenseSource:
    def __init__(self, cfg: CameraConfig):
        self.cfg = cfg
        self.pipe: Any = None  # rs.pipeline once open() started it
        self.align = rs.align(rs.stream.color)
        self.playback: Any = None  # rs.playback when reading a recording
        self.name = "?"

    def open(self) -> None:
        cfg = self.cfg
        conf = rs.config()
        if cfg.playback_path:
            if not Path(cfg.playback_path).is_file():
                raise NoDevice(f"recording {cfg.playback_path} not found")
            conf.enable_device_from_file(cfg.playback_path, repeat_playback=False)
        elif cfg.serial:
            conf.enable_device(cfg.serial)
        w, h, fps = cfg.width_px, cfg.height_px, cfg.stream_rate_hz
        conf.enable_stream(rs.stream.color, w, h, rs.format.rgb8, fps)
        conf.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
        if cfg.record_path:
            conf.enable_record_to_file(cfg.record_path)
        pipe = rs.pipeline()
        try:
            profile = pipe.start(conf)
        except RuntimeError as exc:
            raise NoDevice(str(exc)) from None
        dev = profile.get_device()
        self.name = f"{dev.get_info(rs.camera_info.name)}"
        if dev.is_playback():
            self.playback = dev.as_playback()
            self.playback.set_real_time(cfg.playback_realtime)
        self.depth_scale = float(dev.first_depth_sensor().get_depth_scale())
        self.pipe = pipe

    def read(self, timeout_s: float) -> Capture | None:
        """The next aligned frameset, or None after ``timeout_s`` without one."""
        ok, frames = self.pipe.try_wait_for_frames(int(timeout_s * 1000))
        host = time.time()
        if not ok:
            if (
                self.playback is not None
                and self.playback.current_status() == rs.playback_status.stopped
            ):
                raise EndOfRecording(self.cfg.playback_path)
            return None
        frames = self.align.process(frames)
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            return None
        i = color.profile.as_video_stream_profile().get_intrinsics()
        domain = str(color.get_frame_timestamp_domain()).rsplit(".", 1)[-1]
        return Capture(
            color=np.asanyarray(color.get_data()).copy(),
            depth_raw=np.asanyarray(depth.get_data()).copy(),
            depth_scale_m=float(depth.get_units()) or self.depth_scale,
            intrinsics=(i.fx, i.fy, i.ppx, i.ppy),
            timestamp_ms=float(color.get_timestamp()),
            domain=domain,
            host_s=host,
        )

    def close(self) -> None:
        if self.pipe is not None:
            try:
                self.pipe.stop()
            except RuntimeError:
                pass
            self.pipe = None
