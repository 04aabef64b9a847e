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

from common.realtime import RingStats, run_fixed_rate, set_realtime
from common.runtime import Service
from common.schema import AttentivenessMap, HapticModeCommand, OccupancyGrid, Odometry
from services.haptics.core import HapticsStep, MapWindow

CHANGES_KEPT = 32  # status changes kept for the config reply, with their wall time


class HapticsNode(Service):
    name = "haptics"

    def setup(self) -> None:
        self.step = HapticsStep(self.cfg)  # the config section is the core's HapticsParams
        self.engine = self.step.engine
        self.periods = RingStats(1 << 17)  # loop periods, no allocation per tick
        self._last_status = None
        self._last_attn_ok = None
        self.status_changes: deque = deque(maxlen=CHANGES_KEPT)  # (wall s, new status)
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
        out = self.step.odometry(
            msg.stamp, msg.position, msg.orientation, msg.linear_velocity, time.monotonic()
        )
        if out.late:
            self.count("odom_late")
        if out.error:
            self.reject(out.error, self.keys.odom)

    def on_occupancy(self, msg: OccupancyGrid, _sample) -> None:
        window = MapWindow(msg.data, msg.origin, msg.resolution_m)
        self._engine_call(self.keys.map_occupancy, self.step.occupancy, window)

    def on_attentiveness(self, msg: AttentivenessMap, _sample) -> None:
        window = MapWindow(msg.data, msg.origin, msg.resolution_m)
        self._engine_call(self.keys.map_attentiveness, self.step.attentiveness, window)

    def on_mode(self, msg: HapticModeCommand, _sample) -> None:
        mode = msg.mode  # a bad one (neither the message nor the text) was counted already
        if mode != self.step.mode:
            self.log.info("mode %s -> %s", self.step.mode, mode)
        self.step.set_mode(mode)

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
        run_fixed_rate(
            1.0 / self.cfg.rate_hz,
            tick,
            self.stop_event,
            on_error=failed,
            on_resync=lambda: self.count("loop_resync"),
        )

    def _tick(self, now: float) -> None:
        out = self.step.tick(now)
        if out.status != self._last_status:
            log = self.log.info if out.status == "ok" else self.log.warning
            log("status %s -> %s", self._last_status, out.status)
            self._last_status = out.status
            self.status_changes.append((round(time.time(), 4), out.status))
        if out.attentiveness_ok != self._last_attn_ok:
            (self.log.info if out.attentiveness_ok else self.log.warning)(
                "attentiveness %s",
                "in use" if out.attentiveness_ok else "missing or stale: m = 0 (plain GPF)",
            )
            self._last_attn_ok = out.attentiveness_ok
        self.pub.publish(
            mode=out.mode,
            force=out.force,
            status=out.status,
            attentiveness_ok=out.attentiveness_ok,
            n_obstacles=out.n_obstacles,
            force_gpf=out.force_gpf,
        )

    def extra_status(self) -> dict:
        return {
            "mode": self.step.mode,
            "status": self._last_status,
            "attentiveness_ok": self._last_attn_ok,
            "loop": loop_summary(self.periods),
            "status_changes": [list(c) for c in self.status_changes],
        }


def loop_summary(periods: RingStats) -> dict:
    """Loop period statistics for the config reply (ms)."""
    out = periods.summary_ms("ticks", {"median_ms": 50, "p99_ms": 99, "max_ms": 100})
    if out["ticks"]:
        window = periods.window()
        out["window"] = int(window.size)
        out["over_1p5ms"] = int((window > 1.5e-3).sum())
    return out
