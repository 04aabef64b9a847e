"""Memory service: the TBRS attentiveness map over Zenoh.

Keys (robot namespace ``ame/{robot}/``)
    reads   ``map/visible``          VisibleCells: one update of the map per message
    reads   ``odom``                 Odometry: robot position for the published window
                                     (used when ``position_source`` is "odom", or
                                     "auto" and the VisibleCells carry no camera_xy)
    writes  ``map/attentiveness``    AttentivenessMap window of ``window_m`` around the
                                     robot, every ``publish_period_s`` (10 Hz)
    answers ``map/attentiveness``    get: no parameters -> the whole explored map;
                                     ``x0;y0;x1;y1`` -> a window; ``x;y`` -> one cell;
                                     ``format=json`` -> JSON instead of msgpack.
                                     Malformed parameters get an error reply.
    plus the runtime's ``alive/memory`` token and ``config/memory`` queryable.

Persistence: with ``snapshot_path`` set the map is restored at start (a corrupt
or incompatible file is reported and ignored) and written atomically every
``snapshot_period_s`` and at shutdown.
"""

from __future__ import annotations

import os
import threading
import time

from common.mapquery import MapQuery
from common.runtime import Service
from common.schema import Odometry, VisibleCells
from common.tilegrid import window_to_cells
from services.memory.config import MemoryConfig
from services.memory.core import MemoryStep, SnapshotError, write_snapshot


class MemoryNode(Service):
    """Attentiveness memory (paper Sec. III-C) as a Zenoh service."""

    name = "memory"

    def __init__(self, cfg: MemoryConfig, runtime=None):
        super().__init__(cfg, runtime)
        self.step = MemoryStep(cfg)  # the config section is the core's MemoryParams
        self.mem = self.step.mem
        self.lock = threading.Lock()
        self._snap_lock = threading.Lock()
        self._dirty = False

    # ------------------------------------------------------------------ lifecycle

    def setup(self) -> None:
        self._restore()
        self.pub = self.publisher(self.keys.map_attentiveness)
        self.subscribe(self.keys.map_visible, self.on_visible)
        self.subscribe(self.keys.odom, self.on_odom)
        self.map_queryable(
            self.keys.map_attentiveness,
            self.cfg.resolution_m,
            self.cfg.max_query_cells,
            self.lock,
            self._query_bounds,
            self._render,
        )
        self.every(self.cfg.publish_period_s, self.publish_window, name="memory:publish")
        if self.cfg.snapshot_path:
            self.every(self.cfg.snapshot_period_s, self.snapshot, name="memory:snapshot")

    def teardown(self) -> None:
        if self.cfg.snapshot_path:
            self.snapshot(force=True)

    def extra_status(self) -> dict:
        with self.lock:
            return {
                "map": {
                    "t_map": self.mem.t_map,
                    "tiles": self.mem.n_tiles,
                    "updates": self.mem.n_updates,
                    "robot_xy": self.step.robot_xy,
                }
            }

    # ------------------------------------------------------------------ inputs

    def on_visible(self, msg: VisibleCells, _sample) -> None:
        with self.lock:
            out = self.step.visible(
                msg.stamp, msg.cells, msg.saliency, msg.resolution_m, msg.camera_xy
            )
            if out.result == "updated":
                self._dirty = True
        if out.clock_reset is not None:
            self.log.warning(
                "source clock jumped back %.3f s (stamp %.3f, map time %.3f): rebasing map time",
                out.clock_reset - msg.stamp,
                msg.stamp,
                out.clock_reset,
            )
            self.count("clock_resets")
        if out.result == "stale":
            self.count("stale_updates")
            self.rlog.warning("stale", f"dropped out-of-order VisibleCells: {out.error}")
        elif out.result == "rejected":
            self.reject(out.error, self.keys.map_visible)
        else:
            self.count("updates")

    def on_odom(self, msg: Odometry, _sample) -> None:
        with self.lock:
            self.step.odometry(msg.position)

    # ------------------------------------------------------------------ outputs

    def publish_window(self) -> None:
        with self.lock:
            win = self.step.window()
        if win is None:
            return
        stamp, w = win
        self.pub.publish(stamp=stamp, resolution_m=w.resolution_m, origin=w.origin_xy, data=w.data)

    def _query_bounds(self, q: MapQuery) -> tuple[int, int, int, int]:
        if q.kind == "whole":
            b = self.mem.bounds_cells()
            return b if b is not None else (0, 0, 1, 1)
        if q.kind == "window":
            return window_to_cells(*q.window, self.cfg.resolution_m)
        i0, j0 = self.mem.cell_of(*q.point)
        return i0, j0, i0 + 1, j0 + 1

    def _render(self, i0: int, j0: int, i1: int, j1: int):
        return self.mem.window_cells(i0, j0, i1, j1), self.mem.t_map  # None: nothing seen

    # ------------------------------------------------------------------ snapshots

    def _restore(self) -> None:
        path = self.cfg.snapshot_path
        if not path:
            return
        if not os.path.exists(path):
            self.log.info("no snapshot at %s: starting with an empty map", path)
            return
        try:
            self.mem.load_snapshot(path)
        except (SnapshotError, OSError) as exc:
            self.count("snapshot_rejected")
            self.log.error("ignoring snapshot: %s", exc)
            return
        self.count("snapshot_restored_tiles", self.mem.n_tiles)
        self.log.info(
            "restored %d tiles from %s (map time %s)", self.mem.n_tiles, path, self.mem.t_map
        )

    def snapshot(self, force: bool = False) -> None:
        with self._snap_lock:  # one writer at a time; the map lock only for the copy
            with self.lock:
                if not (self._dirty or force) or self.mem.t_map is None:
                    return
                state = self.mem.export_state()
                self._dirty = False
            t0 = time.monotonic()
            write_snapshot(self.cfg.snapshot_path, state)
            self.count("snapshots")
            self.log.debug("snapshot written in %.1f ms", 1e3 * (time.monotonic() - t0))
