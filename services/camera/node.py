"""Camera service: an Intel RealSense RGB-D camera (or a recording of one) -> ``camera/rgbd``.

Writes
    ``ame/{robot}/camera/rgbd``   RgbdFrame at ``publish_rate_hz`` (QoS from common.keys):
                                  colour RGB, depth aligned to colour in metres (float32,
                                  0 = no return), ``K`` from the colour stream's intrinsics,
                                  the stamp = device timestamp on the host clock (Unix s);
                                  no ``T_world_camera``: the mapper takes the pose from
                                  ``odom`` and its ``base_T_camera``
    plus the runtime's ``alive/camera`` token and ``config/camera`` queryable.

Odometry is not the camera's job (the T265 is no longer supported by librealsense): it comes
from the robot through the ROS 2 bridge, or from any service that publishes ``odom``.

A device that stops delivering frames for ``frame_timeout_s`` (unplugged) is logged, closed
and reopened every ``retry_period_s``; no frame is invented meanwhile. A playback that
reaches its end stops the service (exit code 0).
"""

from __future__ import annotations

from common.runtime import Service
from services.camera.config import CameraConfig
from services.camera.core import (
    DeviceClock,
    EndOfRecording,
    NoDevice,
    RateLimiter,
    depth_to_metres,
    intrinsics_K,
)


class CameraNode(Service):
    """RealSense colour + aligned depth as AME RgbdFrames."""

    name = "camera"

    def __init__(self, cfg: CameraConfig, runtime=None, source=None):
        super().__init__(cfg, runtime)
        if source is None:
            from services.camera.realsense import RealSenseSource

            source = RealSenseSource(cfg)
        self.source = source
        self.clock = DeviceClock()
        self.limiter = RateLimiter(cfg.publish_rate_hz)
        self._open = False
        self._last_ts_ms = None
        self.device_name = None

    def setup(self) -> None:
        self.pub_rgbd = self.publisher(self.keys.camera_rgbd)
        self.thread(self._loop, "camera:frames")

    def teardown(self) -> None:
        self._close()

    def extra_status(self) -> dict:
        return {
            "camera": {
                "device": self.device_name,
                "open": self._open,
                "clock_resets": self.clock.resets,
                "rate_skipped": self.limiter.skipped,
            }
        }

    # ------------------------------------------------------------------ loop

    def _loop(self) -> None:
        while not self.stop_event.is_set():
            if not self._open:
                try:
                    self.source.open()
                except NoDevice as exc:
                    self.count("open_failures")
                    self.rlog.warning(
                        "open",
                        f"camera not available ({exc}); retrying every {self.cfg.retry_period_s} s",
                    )
                    self.stop_event.wait(self.cfg.retry_period_s)
                    continue
                self._open, self.device_name = True, self.source.name
                self.log.info("streaming from %s", self.device_name)
            try:
                cap = self.source.read(self.cfg.frame_timeout_s)
            except EndOfRecording:
                self.log.info("playback of %s finished", self.cfg.playback_path)
                self.stop_event.set()
                return
            except RuntimeError as exc:  # librealsense: device gone mid-read
                self._lost(f"{exc.__class__.__name__}: {exc}")
                continue
            if cap is None:
                self._lost(f"no frames for {self.cfg.frame_timeout_s} s")
                continue
            try:
                self._publish(cap)
            except ValueError as exc:
                self.reject(str(exc), "frames")

    def _lost(self, why: str) -> None:
        self.count("device_lost")
        self.log.warning("camera %s lost (%s); reopening", self.device_name, why)
        self._close()
        self.stop_event.wait(self.cfg.retry_period_s)

    def _close(self) -> None:
        if self._open:
            self.source.close()
            self._open = False

    def _publish(self, cap) -> None:
        if cap.timestamp_ms == self._last_ts_ms:  # the syncer may hand a frameset out twice
            self.count("repeated_framesets")
            return
        self._last_ts_ms = cap.timestamp_ms
        stamp = self.clock.host_time(cap.timestamp_ms, cap.domain, cap.host_s)
        if not self.limiter.ready(stamp):
            return
        cfg = self.cfg
        depth = depth_to_metres(cap.depth_raw, cap.depth_scale_m, cfg.depth_min_m, cfg.depth_max_m)
        h, w = depth.shape
        if cap.color.shape != (h, w, 3):
            raise ValueError(f"colour {cap.color.shape} does not match depth {depth.shape}")
        msg = self.pub_rgbd.publish(
            stamp=stamp,
            width=w,
            height=h,
            K=intrinsics_K(*cap.intrinsics),
            rgb=cap.color,
            depth=depth,
        )
        self.count("frames_published")
        if msg.seq == 1:
            self.log.info("first frame %dx%d at %.3f (%s clock)", w, h, stamp, cap.domain)
