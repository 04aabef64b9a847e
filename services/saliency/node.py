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
check_depth) is logged at a limited rate, counted under
``rejected:ame/{robot}/camera/rgbd`` and skipped. Depth with NaN or inf is used (those
pixels get S_d = 0) and counted under ``depth_nonfinite_frames``.
The model keeps no state between frames.
"""

from __future__ import annotations

import time

from common.perception import to_8bit
from common.realtime import RingStats
from common.runtime import Service
from common.schema import RgbdFrame
from common.tuning import keep_freed_memory
from services.saliency.config import SaliencyConfig
from services.saliency.core import SaliencyStep


class SaliencyNode(Service):
    """Saliency map S = k_m S_m + k_d S_d for every newest RGB-D frame."""

    name = "saliency"
    source = SaliencyStep.source

    def __init__(self, cfg: SaliencyConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.step = SaliencyStep(cfg)  # the config section is the core's SaliencyParams
        self.pipeline = self.step.pipeline
        self.times = RingStats(512)  # per-frame compute times (s)
        self.publish_times = RingStats(512)

    def setup(self) -> None:
        if not keep_freed_memory():
            self.log.info("glibc mallopt unavailable; per-frame allocations stay uncached")
        self.pub = self.publisher(self.keys.saliency)
        self.subscribe(self.keys.camera_rgbd, self.on_frame)

    def on_frame(self, frame: RgbdFrame, _sample) -> None:
        t0 = time.perf_counter()
        out = self.step.frame(frame.rgb, frame.depth)
        if out.depth_nonfinite:
            self.count("depth_nonfinite_frames")
            self.rlog.warning(
                "depth_nonfinite",
                f"frame {frame.seq}: depth has NaN/inf pixels; they get depth saliency 0",
            )
        saliency = out.saliency
        if saliency is None:
            self.reject(f"frame {frame.seq}: {out.error}", self.keys.camera_rgbd)
            return
        t1 = time.perf_counter()
        self.times.add(t1 - t0)
        if self.step.quantise:
            saliency = to_8bit(saliency)
        self.pub.publish(stamp=frame.stamp, seq=frame.seq, source=self.source, saliency=saliency)
        self.publish_times.add(time.perf_counter() - t1)

    def extra_status(self) -> dict:
        return {"compute": frame_summary(self.times), "publish": frame_summary(self.publish_times)}


def frame_summary(times: RingStats) -> dict:
    """Median and p95 of the last frames' times, in ms, for the config reply."""
    return times.summary_ms("frames", {"median_ms": 50, "p95_ms": 95}, decimals=3)
