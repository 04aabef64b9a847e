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

from common.config import MapperConfig
from common.runtime import Service
from common.mapquery import MapQuery
from common.schema import Odometry, RgbdFrame, SaliencyMap
from services.mapper.core import (MapperParams, OccupancyMap, OdometryBuffer, Reprojector,
                                  SeqJoiner)
from services.mapper.tilegrid import window_to_cells


def params_from_config(cfg: MapperConfig) -> MapperParams:
    return MapperParams(
        resolution_m=cfg.resolution_m, min_height_m=cfg.min_height_m,
        floor_tolerance_m=cfg.floor_tolerance_m, max_height_m=cfg.max_height_m,
        min_range_m=cfg.min_range_m, max_range_m=cfg.max_ray_m, max_rays=cfg.max_rays,
        log_odds_hit=cfg.log_odds_hit, log_odds_miss=cfg.log_odds_miss,
        log_odds_min=cfg.log_odds_min, log_odds_max=cfg.log_odds_max,
        occupied_threshold=cfg.occupied_threshold, free_threshold=cfg.free_threshold)


class MapperNode(Service):
    """Mapping module (paper Sec. III-B) as a Zenoh service."""

    name = "mapper"

    def __init__(self, cfg: MapperConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.params = params_from_config(cfg)
        self.reproj = Reprojector(self.params)
        self.occ = OccupancyMap(self.params, max_extent_m=cfg.max_extent_m)
        base_T_camera = np.asarray(cfg.base_T_camera, dtype=np.float64).reshape(4, 4)
        self.odom = OdometryBuffer(base_T_camera, cfg.odom_gap_max_s)
        self.joiner = SeqJoiner(cfg.join_buffer, cfg.join_timeout_s)
        self.lock = threading.Lock()        # joiner, odometry buffer, maps
        self._camera_xy: tuple[float, float] | None = None
        self._last_stamp = 0.0
        self._mapped_any = False

    def setup(self) -> None:
        self.pub_visible = self.publisher(self.keys.map_visible)
        self.external_occupancy = self.cfg.occupancy_source == "external"
        self.subscribe(self.keys.odom, self.on_odom)
        # every saliency map: each one pairs with a frame by seq (SeqJoiner)
        self.subscribe(self.keys.saliency, self.on_saliency, newest_only=False)
        self.subscribe(self.keys.camera_rgbd, self.on_frame)
        self.every(min(0.1, self.cfg.join_timeout_s / 2), self.expire, name="mapper:expire")
        if self.external_occupancy:
            self.log.info("occupancy_source external: visible cells only; map/occupancy "
                          "comes from the SLAM system")
            return
        self.pub_occ = self.publisher(self.keys.map_occupancy)
        self.map_queryable(self.keys.map_occupancy, self.cfg.resolution_m,
                           self.cfg.max_query_cells, self.lock, self._query_bounds,
                           self._render)
        self.every(self.cfg.occupancy_period_s, self.publish_occupancy, name="mapper:occupancy")

    def extra_status(self) -> dict:
        with self.lock:
            return {"map": {"tiles": self.occ.grid.n_tiles, "camera_xy": self._camera_xy,
                            "join_pending": self.joiner.pending()}}

    # ------------------------------------------------------------------ inputs

    def on_odom(self, msg: Odometry, _sample) -> None:
        with self.lock:
            self.odom.add(msg.stamp, msg.position, msg.orientation, msg.linear_velocity,
                          msg.angular_velocity)

    def on_frame(self, msg: RgbdFrame, _sample) -> None:
        item = (msg.stamp, msg.depth, msg.K, msg.T_world_camera)   # the RGB is not needed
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
            self.rlog.warning("join", f"dropped {len(frames)} frame(s) whose saliency did not "
                                      f"arrive within {self.cfg.join_timeout_s} s "
                                      f"(last seq {frames[-1]})")
        if sals:
            self.count("dropped_saliency_without_frame", len(sals))
        if evicted:
            self.count("join_evicted", evicted)

    # ------------------------------------------------------------------ mapping

    def process(self, seq: int, frame, saliency: np.ndarray) -> None:
        stamp, depth, K, T = frame
        with self.lock:
            if self._mapped_any and stamp < self._last_stamp:
                if stamp >= self._last_stamp - self.cfg.clock_jump_back_s:
                    self.count("dropped_out_of_order")  # memory would reject it as stale
                    return
                self.count("clock_resets")              # e.g. a restarted simulator
                self.log.warning("source clock jumped back %.3f s (frame %d)",
                                 self._last_stamp - stamp, seq)
            if T is None:
                T = self.odom.camera_pose_at(stamp)
                if T is None:
                    self.count("dropped_no_pose")
                    self.rlog.warning("pose", f"dropped frame {seq}: no odometry within "
                                              f"{self.cfg.odom_gap_max_s} s of stamp {stamp:.3f}")
                    return
            try:
                proj = self.reproj.project(depth, K, T, saliency)
            except ValueError as exc:
                self.reject(f"frame {seq}: {exc}", self.keys.camera_rgbd)
                return
            if not self.external_occupancy:
                self.occ.integrate(proj.touched, proj.occupied)
            self._camera_xy = proj.camera_xy
            self._last_stamp = stamp
            self._mapped_any = True
            # published under the lock so that VisibleCells leave in stamp order
            self.pub_visible.publish(stamp=stamp, seq=seq, resolution_m=self.cfg.resolution_m,
                                     cells=proj.cells, saliency=proj.saliency,
                                     camera_xy=proj.camera_xy)
        self.count("frames_mapped")

    # ------------------------------------------------------------------ outputs

    def _bounds_for(self, kind: str, window=None, point=None):
        res = self.cfg.resolution_m
        if kind == "whole":
            b = self.occ.bounds_cells()
            return b if b is not None else (0, 0, 1, 1)
        if kind == "window":
            return window_to_cells(*window, res)
        i0, j0, _, _ = window_to_cells(point[0], point[1], point[0], point[1], res)
        return i0, j0, i0 + 1, j0 + 1

    def publish_occupancy(self) -> None:
        with self.lock:
            if self._camera_xy is None:
                return
            side = self.cfg.occupancy_window_m
            if side > 0:
                x, y = self._camera_xy
                b = self._bounds_for("window", (x - side / 2, y - side / 2,
                                                x + side / 2, y + side / 2))
            else:
                b = self._bounds_for("whole")
            if (b[2] - b[0]) * (b[3] - b[1]) > self.cfg.max_query_cells:
                self.rlog.warning("occ_size", "occupancy map exceeds max_query_cells; "
                                              "set occupancy_window_m")
                return
            data = self.occ.render(*b)
            stamp = self._last_stamp
        res = self.cfg.resolution_m
        self.pub_occ.publish(stamp=stamp, resolution_m=res, origin=(b[0] * res, b[1] * res),
                             data=data)

    def _query_bounds(self, q: MapQuery) -> tuple[int, int, int, int]:
        return self._bounds_for(q.kind, q.window, q.point)

    def _render(self, i0: int, j0: int, i1: int, j1: int):
        return self.occ.render(i0, j0, i1, j1), self._last_stamp
