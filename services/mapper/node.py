"""Mapper service: visible cells with saliency, and the occupancy map, over Zenoh.

Keys (robot namespace ``ame/{robot}/``)
    reads   ``camera/rgbd``     RgbdFrame (newest only; older ones are dropped and counted)
    reads   ``saliency``        SaliencyMap, matched to its frame by ``seq``
                                (only ``saliency_source`` if that is set)
    reads   ``odom``            Odometry: the camera pose of frames without
                                ``T_world_camera`` (interpolated at the frame stamp,
                                composed with ``base_T_camera``)
    writes  ``map/visible``     VisibleCells for every mapped frame (same stamp and seq)
    writes  ``map/occupancy``   OccupancyGrid of ``occupancy_window_m`` around the camera
                                (0: the whole map) every ``occupancy_period_s`` (~2 Hz)
    answers ``map/occupancy``   get: no parameters -> the whole map; ``x0;y0;x1;y1`` ->
                                a window; ``x;y`` -> one cell; ``format=json`` -> JSON.
                                Malformed parameters get an error reply.
    With ``occupancy_source: external`` (a SLAM system's map comes through the ROS 2
    bridge) the mapper neither builds, publishes nor answers occupancy: it only maps
    visible cells and their saliency.
    plus the runtime's ``alive/mapper`` token and ``config/mapper`` queryable.

A frame whose saliency does not arrive within ``join_timeout_s`` is dropped
(never mapped with made-up saliency); so is a frame whose pose is unknown.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from common.mapquery import MapQuery
from common.runtime import Service
from common.schema import Odometry, RgbdFrame, SaliencyMap
from services.mapper.config import MapperConfig
from services.mapper.core import MapperStep, SeqJoiner


class MapperNode(Service):
    """Mapping module (paper Sec. III-B) as a Zenoh service."""

    name = "mapper"

    def __init__(self, cfg: MapperConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.step = MapperStep(cfg)  # the config section is the core's MapperParams
        self.occ = self.step.occ
        self.joiner = SeqJoiner(cfg.join_buffer, cfg.join_timeout_s)
        self.lock = threading.Lock()  # joiner, step (odometry buffer, maps)

    def setup(self) -> None:
        self.pub_visible = self.publisher(self.keys.map_visible)
        self.external_occupancy = not self.step.builds_occupancy
        self.subscribe(self.keys.odom, self.on_odom)
        # every saliency map: each one pairs with a frame by seq (SeqJoiner)
        self.subscribe(self.keys.saliency, self.on_saliency, newest_only=False)
        self.subscribe(self.keys.camera_rgbd, self.on_frame)
        self.every(min(0.1, self.cfg.join_timeout_s / 2), self.expire, name="mapper:expire")
        if self.external_occupancy:
            self.log.info(
                "occupancy_source external: visible cells only; map/occupancy "
                "comes from the SLAM system"
            )
            return
        self.pub_occ = self.publisher(self.keys.map_occupancy)
        self.map_queryable(
            self.keys.map_occupancy,
            self.cfg.resolution_m,
            self.cfg.max_query_cells,
            self.lock,
            self._query_bounds,
            self._render,
        )
        self.every(self.cfg.occupancy_period_s, self.publish_occupancy, name="mapper:occupancy")

    def extra_status(self) -> dict:
        with self.lock:
            return {
                "map": {
                    "tiles": self.occ.grid.n_tiles,
                    "camera_xy": self.step.camera_xy,
                    "join_pending": self.joiner.pending(),
                }
            }

    # ------------------------------------------------------------------ inputs

    def on_odom(self, msg: Odometry, _sample) -> None:
        with self.lock:
            self.step.odometry(
                msg.stamp, msg.position, msg.orientation, msg.linear_velocity, msg.angular_velocity
            )

    def on_frame(self, msg: RgbdFrame, _sample) -> None:
        item = (msg.stamp, msg.depth, msg.K, msg.T_world_camera)  # the RGB is not needed
        with self.lock:
            pair = self.joiner.add_frame(msg.seq, item, time.monotonic())
        if pair is not None:
            self.process(msg.seq, *pair)

    def on_saliency(self, msg: SaliencyMap, _sample) -> None:
        if self.cfg.saliency_source and msg.source != self.cfg.saliency_source:
            self.count("saliency_other_source")
            return
        with self.lock:
            pair = self.joiner.add_saliency(msg.seq, msg.saliency, time.monotonic())
        if pair is not None:
            self.process(msg.seq, *pair)

    def expire(self) -> None:
        with self.lock:
            frames, sals = self.joiner.expire(time.monotonic())
            evicted, self.joiner.evicted = self.joiner.evicted, 0
        if frames:
            self.count("dropped_no_saliency", len(frames))
            self.rlog.warning(
                "join",
                f"dropped {len(frames)} frame(s) whose saliency did not "
                f"arrive within {self.cfg.join_timeout_s} s "
                f"(last seq {frames[-1]})",
            )
        if sals:
            self.count("dropped_saliency_without_frame", len(sals))
        if evicted:
            self.count("join_evicted", evicted)

    # ------------------------------------------------------------------ mapping

    def process(self, seq: int, frame, saliency: np.ndarray) -> None:
        stamp, depth, K, T = frame
        with self.lock:
            out = self.step.frame(stamp, depth, K, T, saliency)
            if out.clock_reset_s is not None:
                self.count("clock_resets")  # e.g. a restarted simulator
                self.log.warning(
                    "source clock jumped back %.3f s (frame %d)", out.clock_reset_s, seq
                )
            proj = out.projection
            if proj is not None:
                # published under the lock so that VisibleCells leave in stamp order
                self.pub_visible.publish(
                    stamp=stamp,
                    seq=seq,
                    resolution_m=self.cfg.resolution_m,
                    cells=proj.cells,
                    saliency=proj.saliency,
                    camera_xy=proj.camera_xy,
                )
        if out.result == "out_of_order":
            self.count("dropped_out_of_order")  # memory would reject it as stale
        elif out.result == "no_pose":
            self.count("dropped_no_pose")
            self.rlog.warning("pose", f"dropped frame {seq}: {out.error}")
        elif out.result == "rejected":
            self.reject(f"frame {seq}: {out.error}", self.keys.camera_rgbd)
        else:
            self.count("frames_mapped")

    # ------------------------------------------------------------------ outputs

    def _bounds_for(self, kind: str, window=None, point=None):
        return self.step.bounds_for(kind, window, point)

    def publish_occupancy(self) -> None:
        with self.lock:
            win = self.step.occupancy_window()
        if win is None:
            return
        if win.too_big:
            self.rlog.warning(
                "occ_size", "occupancy map exceeds max_query_cells; set occupancy_window_m"
            )
            return
        b = win.bounds
        res = self.cfg.resolution_m
        self.pub_occ.publish(
            stamp=win.stamp, resolution_m=res, origin=(b[0] * res, b[1] * res), data=win.data
        )

    def _query_bounds(self, q: MapQuery) -> tuple[int, int, int, int]:
        return self._bounds_for(q.kind, q.window, q.point)

    def _render(self, i0: int, j0: int, i1: int, j1: int):
        return self.occ.render(i0, j0, i1, j1), self.step.last_stamp
