"""Eye-tracker service: measured gaze as the saliency map, a drop-in for services.saliency.

Reads
  ame/{robot}/camera/rgbd          RgbdFrame    newest frame only: size, intrinsics, seq,
                                                stamp and (with fuse_depth) depth
  gaze                             from the configured source (sim | csv | pupil | operator)
  ame/{robot}/operator/gaze        GazePoint    source "operator" only: the simulated
                                                operator's gaze (ame.operator_device)
Writes
  ame/{robot}/saliency             SaliencyMap  source "gaze", the frame's seq and stamp,
                                                float32 HxW in [0, 1]; CongestionControl.BLOCK
  ame/{robot}/alive/eyetracker     liveliness token
  ame/{robot}/config/eyetracker    (get) effective config, counters (gaze_lost:<reason>)

For each frame the newest gaze sample is turned into a foveal Gaussian whose width
is fovea_sigma_deg of visual angle (converted to pixels with the frame's K), and
optionally fused with depth saliency: S = k_m * fovea + k_d * S_d. When gaze is
lost (no sample, older than gaze_timeout_s, confidence below confidence_min --
blinks included -- or off the screen) the frame is logged (rate-limited), counted
under gaze_lost:<reason>, and nothing is published: the memory then decays, the
conservative outcome. Run it instead of the saliency service, not beside it.
"""

from __future__ import annotations

import time

from common.runtime import Service
from common.schema import RgbdFrame
from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.core import EyetrackerStep
from services.eyetracker.sources import StreamedGaze, make_source


class EyetrackerNode(Service):
    """Foveal-Gaussian saliency around the operator's gaze, on the saliency key."""

    name = "eyetracker"
    source_name = EyetrackerStep.source

    def __init__(self, cfg: EyetrackerConfig, runtime=None, source=None, clock=time.monotonic):
        super().__init__(cfg, runtime)
        self.clock = clock
        self.gaze = source if source is not None else make_source(cfg, clock)
        self.step = EyetrackerStep(cfg)  # the config section is the core's GazeParams

    def setup(self) -> None:
        self.gaze.start()
        self.pub = self.publisher(self.keys.saliency)
        if isinstance(self.gaze, StreamedGaze):
            gaze = self.gaze
            self.subscribe(
                self.keys.operator_gaze,
                lambda m, _s: gaze.put(m.x, m.y, m.confidence, m.on_surface),
            )
        self.subscribe(self.keys.camera_rgbd, self.on_frame)

    def on_frame(self, frame: RgbdFrame, _sample) -> None:
        out = self.step.frame(
            self.gaze.latest(), self.clock(), frame.width, frame.height, frame.K, frame.depth
        )
        if out.saliency is None:
            self.count(f"gaze_lost:{out.lost}")
            self.rlog.warning(
                "gaze_lost", f"gaze lost ({out.lost}): frame {frame.seq} gets no saliency map"
            )
            return
        self.count("gaze_used")
        self.pub.publish(
            stamp=frame.stamp,
            seq=frame.seq,
            source=self.source_name,
            saliency=out.saliency,  # contiguous: EyetrackerStep makes it so
        )

    def teardown(self) -> None:
        self.gaze.close()

    def extra_status(self) -> dict:
        s = self.gaze.latest()
        return {
            "gaze": None
            if s is None
            else {
                "x": s.x,
                "y": s.y,
                "confidence": s.confidence,
                "on_surface": s.on_surface,
                "age_s": round(self.clock() - s.t_s, 4),
            }
        }
