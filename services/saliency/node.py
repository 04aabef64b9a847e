"""Saliency service: Itti-Koch-Niebur image saliency fused with depth saliency, per frame.

Reads
  ame/{robot}/camera/rgbd        RgbdFrame    newest frame only (older ones dropped, counted)
Writes
  ame/{robot}/saliency           SaliencyMap  source "itti", the frame's seq and stamp,
                                              HxW in [0, 1], 8-bit on the wire (see
                                              docs/contract.md); CongestionControl.BLOCK
  ame/{robot}/alive/saliency     liveliness token
  ame/{robot}/config/saliency    (get) effective config, counters, per-frame timing

A frame that cannot be used (too small, depth of another size: see core.check_rgb and
check_depth) is logged at a limited rate, counted under ``rejected:camera_rgbd`` and
skipped. Depth with NaN or inf is used (those pixels get S_d = 0) and counted under
``depth_nonfinite_frames``. The model keeps no state between frames.
"""

from __future__ import annotations

import ctypes
import math
import threading
import time

import cv2
import numpy as np

from common.config import SaliencyConfig
from common.runtime import Service
from common.schema import RgbdFrame, SaliencyMap
from services.saliency.core import FusionParams, IttiParams, SaliencyPipeline


def pipeline_from_config(cfg: SaliencyConfig) -> SaliencyPipeline:
    itti = IttiParams(start_level=cfg.start_level, min_map_side_px=cfg.min_map_side_px,
                      peak_floor=cfg.peak_floor, orientation_gain=cfg.orientation_gain)
    fusion = FusionParams(k_m=cfg.k_m, k_d=cfg.k_d, depth_min_m=cfg.depth_min_m,
                          depth_max_m=cfg.depth_max_m, depth_min_span_m=cfg.depth_min_span_m)
    return SaliencyPipeline(itti, fusion)


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed buffers instead of returning them to the OS.

    The model allocates a few dozen frame-sized temporaries per frame; with the
    default allocator each one is fresh memory from the kernel, and the page
    faults cost more than the arithmetic on a VM (see docs/saliency.md).
    Returns False where there is no glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(libc.mallopt(m_trim_threshold, 256 << 20)
                and libc.mallopt(m_mmap_threshold, 32 << 20))


def as_received(saliency: np.ndarray) -> np.ndarray:
    """The map as subscribers decode it when the node publishes it quantised
    (``SaliencyNode.quantise``): round(255 S) / 255, float32. For in-process chains
    that must match the services (services/study/pipeline.py)."""
    q = cv2.convertScaleAbs(saliency, alpha=255.0)
    return np.divide(q, np.float32(255.0), dtype=np.float32)      # as schema.UnitArr decodes


class FrameTimes:
    """The last few hundred per-frame compute times, for the config reply."""

    def __init__(self, size: int = 512):
        self._buf = np.zeros(size)
        self._n = 0
        self._lock = threading.Lock()

    def add(self, seconds: float) -> None:
        with self._lock:
            self._buf[self._n % len(self._buf)] = seconds
            self._n += 1

    def summary(self) -> dict:
        with self._lock:
            vals = self._buf[: min(self._n, len(self._buf))].copy()
        if not vals.size:
            return {"frames": 0}
        return {"frames": self._n, "median_ms": round(float(np.median(vals)) * 1e3, 3),
                "p95_ms": round(float(np.percentile(vals, 95)) * 1e3, 3)}


class SaliencyNode(Service):
    """Saliency map S = k_m S_m + k_d S_d for every newest RGB-D frame."""

    name = "saliency"
    source = "itti"
    quantise = True
    """Publish the map as round(255 S) in uint8 (common.schema.UnitArr): a quarter of
    the bytes of float32, at most 1/510 off (docs/contract.md, docs/saliency.md)."""

    def __init__(self, cfg: SaliencyConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.pipeline = pipeline_from_config(cfg)
        self.times = FrameTimes()
        self.publish_times = FrameTimes()

    def setup(self) -> None:
        if not keep_freed_memory():
            self.log.info("glibc mallopt unavailable; per-frame allocations stay uncached")
        self.pub = self.publisher(self.keys.saliency, kind="frame", schema="ame.SaliencyMap/v1")
        self.subscribe_latest(self.keys.camera_rgbd, RgbdFrame, self.on_frame)

    def on_frame(self, frame: RgbdFrame, _sample) -> None:
        t0 = time.perf_counter()
        if not math.isfinite(cv2.sumElems(frame.depth)[0]):     # a NaN or inf anywhere
            self.count("depth_nonfinite_frames")
            self.rlog.warning("depth_nonfinite", f"frame {frame.seq}: depth has NaN/inf "
                                                 "pixels; they get depth saliency 0")
        try:
            saliency = self.pipeline(frame.rgb, frame.depth)
        except ValueError as exc:
            self.reject(f"frame {frame.seq}: {exc}", "camera_rgbd")
            return
        t1 = time.perf_counter()
        self.times.add(t1 - t0)
        if self.quantise:
            saliency = cv2.convertScaleAbs(saliency, alpha=255.0)    # = schema.quantise_unit
        self.put(self.pub, SaliencyMap(stamp=frame.stamp, seq=frame.seq, source=self.source,
                                       saliency=saliency))
        self.publish_times.add(time.perf_counter() - t1)

    def extra_status(self) -> dict:
        return {"compute": self.times.summary(), "publish": self.publish_times.summary()}
