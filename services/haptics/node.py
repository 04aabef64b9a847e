"""Haptics service: AMGPF / GPF / LH repulsive force at 1 kHz (run it in its own process).

Reads
  ame/{robot}/odom                 Odometry          robot pose and world-frame velocity
  ame/{robot}/map/occupancy        OccupancyGrid     obstacles = occupied cells near the robot
  ame/{robot}/map/attentiveness    AttentivenessMap  m per cell (memory service)
  ame/{robot}/haptics/mode         HapticModeCommand or plain UTF-8 "amgpf" | "gpf" | "lh"
Writes
  ame/{robot}/haptics/force        HapticForce at rate_hz, Priority.REAL_TIME, express
  ame/{robot}/alive/haptics        liveliness token
  ame/{robot}/config/haptics       (get) effective config, counters, loop period statistics

Obstacle extraction and the attentiveness look-up run on the subscriber threads when a map
arrives (see services/haptics/core.py). The loop only computes eqs. 6-11 from the cached
inputs and publishes. Fail-safe: no/stale attentiveness -> m = 0 (plain GPF); stale occupancy
kept with status "stale_map"; stale odometry -> zero force, status "stale_odom"; inputs with
NaN/inf are rejected (counted and logged) and the previous value is kept.
"""

from __future__ import annotations

import time
from collections import deque

from common.config import HapticsConfig
from common.realtime import RingStats, run_fixed_rate, set_realtime
from common.runtime import Service
from common.schema import AttentivenessMap, HapticModeCommand, OccupancyGrid, Odometry
from services.haptics.core import (GpfParams, HapticsEngine, SourceLag, StaleLimits,
                                   yaw_from_quaternion)


def params_from_config(cfg: HapticsConfig) -> tuple[GpfParams, StaleLimits]:
    params = GpfParams(t_safe_s=cfg.t_safe_s, d_safe_m=cfg.d_safe_m, alpha=cfg.alpha,
                       gain=cfg.gain, n=cfg.n, gamma=cfg.gamma, force_scale_n=cfg.force_scale_n,
                       footprint_radius_m=cfg.footprint_radius_m,
                       min_distance_m=cfg.min_distance_m, obstacle_radius_m=cfg.obstacle_radius_m,
                       occupied_threshold=cfg.occupied_threshold,
                       cap_amgpf_to_gpf=cfg.cap_amgpf_to_gpf)
    limits = StaleLimits(odom_stale_after_s=cfg.odom_stale_s,
                         map_stale_after_s=cfg.occupancy_stale_s,
                         attn_stale_after_s=cfg.attentiveness_stale_s,
                         extraction_margin_m=cfg.extraction_margin_m)
    return params, limits


CHANGES_KEPT = 32    # status changes kept for the config reply, with their wall time


class HapticsNode(Service):
    name = "haptics"

    def setup(self) -> None:
        params, limits = params_from_config(self.cfg)
        self.engine = HapticsEngine(params=params, limits=limits, mode=self.cfg.mode)
        self.periods = RingStats(1 << 17)      # loop periods, no allocation per tick
        self.odom_lag = SourceLag(tolerance_s=self.cfg.odom_stale_s)
        self._last_status = None
        self._last_attn_ok = None
        self.status_changes: deque = deque(maxlen=CHANGES_KEPT)   # (wall s, new status)
        self.pub = self.publisher(self.keys.haptics_force)
        self.subscribe(self.keys.odom, self.on_odom)
        self.subscribe(self.keys.map_occupancy, self.on_occupancy)
        self.subscribe(self.keys.map_attentiveness, self.on_attentiveness)
        self.subscribe(self.keys.haptics_mode, self.on_mode)
        self.thread(self._loop, "haptics:loop")

    # -- inputs
    def _engine_call(self, key: str, fn, *args) -> None:
        try:
            fn(*args, time.monotonic())
        except ValueError as exc:
            self.reject(str(exc), key)

    def on_odom(self, msg: Odometry, _sample) -> None:
        # Judge freshness by the source stamp too: a backlog delivered after a network
        # cut arrives now but is old (SourceLag); its effective receive time is then old.
        now = time.monotonic()
        age = self.odom_lag.age(msg.stamp, now)
        if age > self.cfg.odom_stale_s:
            self.count("odom_late")
        yaw = yaw_from_quaternion(msg.orientation)
        try:
            self.engine.update_odometry(msg.position[:2], yaw, msg.linear_velocity[:2],
                                        now - age)
        except ValueError as exc:
            self.reject(str(exc), self.keys.odom)

    def on_occupancy(self, msg: OccupancyGrid, _sample) -> None:
        self._engine_call(self.keys.map_occupancy, self.engine.update_occupancy, msg.data,
                          msg.origin, msg.resolution_m)

    def on_attentiveness(self, msg: AttentivenessMap, _sample) -> None:
        self._engine_call(self.keys.map_attentiveness, self.engine.update_attentiveness,
                          msg.data, msg.origin, msg.resolution_m)

    def on_mode(self, msg: HapticModeCommand, _sample) -> None:
        mode = msg.mode    # a bad one (neither the message nor the text) was counted already
        if mode != self.engine.mode:
            self.log.info("mode %s -> %s", self.engine.mode, mode)
        self.engine.set_mode(mode)

    # -- the 1 kHz loop
    def _loop(self) -> None:
        set_realtime(self.cfg.realtime_priority, self.log)
        last = None

        def tick(start: float) -> None:
            nonlocal last
            if last is not None:
                self.periods.add(start - last)
            last = start
            self._tick(start)

        def failed(exc: Exception) -> None:
            self.count("tick_errors")
            self.rlog.warning("tick", f"tick failed: {exc.__class__.__name__}: {exc}")

        # fell far behind (suspended?): resynchronise
        run_fixed_rate(1.0 / self.cfg.rate_hz, tick, self.stop_event, on_error=failed,
                       on_resync=lambda: self.count("loop_resync"))

    def _tick(self, now: float) -> None:
        out = self.engine.compute(now)
        if out.status != self._last_status:
            log = self.log.info if out.status == "ok" else self.log.warning
            log("status %s -> %s", self._last_status, out.status)
            self._last_status = out.status
            self.status_changes.append((round(time.time(), 4), out.status))
        if out.attentiveness_ok != self._last_attn_ok:
            (self.log.info if out.attentiveness_ok else self.log.warning)(
                "attentiveness %s", "in use" if out.attentiveness_ok
                else "missing or stale: m = 0 (plain GPF)")
            self._last_attn_ok = out.attentiveness_ok
        self.pub.publish(mode=out.mode, force=out.force, status=out.status,
                         attentiveness_ok=out.attentiveness_ok, n_obstacles=out.n_obstacles,
                         force_gpf=out.force_gpf)

    def extra_status(self) -> dict:
        return {"mode": self.engine.mode, "status": self._last_status,
                "attentiveness_ok": self._last_attn_ok, "loop": loop_summary(self.periods),
                "status_changes": [list(c) for c in self.status_changes]}


def loop_summary(periods: RingStats) -> dict:
    """Loop period statistics for the config reply (ms)."""
    out = periods.summary_ms("ticks", {"median_ms": 50, "p99_ms": 99, "max_ms": 100})
    if out["ticks"]:
        window = periods.window()
        out["window"] = int(window.size)
        out["over_1p5ms"] = int((window > 1.5e-3).sum())
    return out
