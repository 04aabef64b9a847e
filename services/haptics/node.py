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

import os
import threading
import time

import numpy as np

from common.config import HapticsConfig
from common.runtime import Service
from common.schema import (
    HAPTIC_MODES,
    AttentivenessMap,
    HapticForce,
    HapticModeCommand,
    OccupancyGrid,
    Odometry,
    SchemaError,
    now_s,
)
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


class PeriodStats:
    """Loop periods in a fixed ring buffer (no allocation on the tick)."""

    def __init__(self, size: int = 1 << 17):
        self._buf = np.zeros(size)
        self._n = 0
        self._lock = threading.Lock()

    def add(self, period_s: float) -> None:
        self._buf[self._n % self._buf.size] = period_s
        self._n += 1

    def reset(self) -> None:
        with self._lock:
            self._n = 0

    def summary(self) -> dict:
        n = min(self._n, self._buf.size)
        if n == 0:
            return {"ticks": 0}
        p = self._buf[:n].copy() * 1e3
        return {"ticks": int(self._n), "window": int(n),
                "median_ms": round(float(np.median(p)), 4),
                "p99_ms": round(float(np.percentile(p, 99)), 4),
                "max_ms": round(float(p.max()), 4),
                "over_1p5ms": int((p > 1.5).sum())}


class HapticsNode(Service):
    name = "haptics"

    def setup(self) -> None:
        params, limits = params_from_config(self.cfg)
        self.engine = HapticsEngine(params=params, limits=limits, mode=self.cfg.mode)
        self.periods = PeriodStats()
        self.odom_lag = SourceLag(tolerance_s=self.cfg.odom_stale_s)
        self._seq = 0
        self._last_status = None
        self._last_attn_ok = None
        self.pub = self.publisher(self.keys.haptics_force, kind="haptic")
        self.subscribe(self.keys.odom, Odometry, self.on_odom)
        self.subscribe_latest(self.keys.map_occupancy, OccupancyGrid, self.on_occupancy)
        self.subscribe_latest(self.keys.map_attentiveness, AttentivenessMap, self.on_attentiveness)
        self.subscribe(self.keys.haptics_mode, None, self.on_mode)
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
            self.reject(str(exc), "odom")

    def on_occupancy(self, msg: OccupancyGrid, _sample) -> None:
        self._engine_call("occupancy", self.engine.update_occupancy, msg.data, msg.origin,
                          msg.resolution_m)

    def on_attentiveness(self, msg: AttentivenessMap, _sample) -> None:
        self._engine_call("attentiveness", self.engine.update_attentiveness, msg.data,
                          msg.origin, msg.resolution_m)

    def on_mode(self, payload: bytes, _sample) -> None:
        mode = parse_mode(payload)
        if mode is None:
            self.reject(f"not a HapticModeCommand nor one of {HAPTIC_MODES}: {payload[:40]!r}",
                        "mode")
            return
        if mode != self.engine.mode:
            self.log.info("mode %s -> %s", self.engine.mode, mode)
        self.engine.set_mode(mode)

    # -- the 1 kHz loop
    def _loop(self) -> None:
        set_realtime(self.cfg.realtime_priority, self.log)
        period = 1.0 / self.cfg.rate_hz
        deadline = time.monotonic()
        last = None
        while not self.stop_event.is_set():
            start = time.monotonic()
            if last is not None:
                self.periods.add(start - last)
            last = start
            try:
                self._tick(start)
            except Exception as exc:  # noqa: BLE001 - never let one tick kill the loop
                self.count("tick_errors")
                self.rlog.warning("tick", f"tick failed: {exc.__class__.__name__}: {exc}")
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -20 * period:  # fell far behind (suspended?): resynchronise
                deadline = time.monotonic()
                self.count("loop_resync")

    def _tick(self, now: float) -> None:
        out = self.engine.compute(now)
        if out.status != self._last_status:
            log = self.log.info if out.status == "ok" else self.log.warning
            log("status %s -> %s", self._last_status, out.status)
            self._last_status = out.status
        if out.attentiveness_ok != self._last_attn_ok:
            (self.log.info if out.attentiveness_ok else self.log.warning)(
                "attentiveness %s", "in use" if out.attentiveness_ok
                else "missing or stale: m = 0 (plain GPF)")
            self._last_attn_ok = out.attentiveness_ok
        self._seq += 1
        self.put(self.pub, HapticForce(stamp=now_s(), seq=self._seq, mode=out.mode,
                                       force=out.force, status=out.status,
                                       attentiveness_ok=out.attentiveness_ok,
                                       n_obstacles=out.n_obstacles, force_gpf=out.force_gpf))

    def extra_status(self) -> dict:
        return {"mode": self.engine.mode, "status": self._last_status,
                "attentiveness_ok": self._last_attn_ok, "loop": self.periods.summary()}


def set_realtime(priority: int, log) -> bool:
    """SCHED_FIFO for the calling thread (Linux); a warning, not an error, when refused."""
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("realtime_priority %d refused (%s): loop at normal priority", priority, exc)
        return False
    log.info("loop thread at SCHED_FIFO priority %d", priority)
    return True


def parse_mode(payload: bytes) -> str | None:
    try:
        return HapticModeCommand.decode(payload).mode
    except SchemaError:
        pass
    try:
        text = bytes(payload).decode("utf-8").strip().strip('"').lower()
    except UnicodeDecodeError:
        return None
    return text if text in HAPTIC_MODES else None
