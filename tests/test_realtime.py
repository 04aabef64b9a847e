"""common.realtime: the fixed-rate loop and the ring statistics, without Zenoh."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from common.realtime import RingStats, run_fixed_rate


class FakeClock:
    """Monotonic time that moves only when the loop sleeps (or a tick says so)."""

    def __init__(self):
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr("common.realtime.time.monotonic", c.now)
    return c


def test_ticks_at_absolute_deadlines_and_survives_a_raising_tick(clock):
    stop, starts, errors = threading.Event(), [], []

    def tick(now):
        starts.append(now)
        clock.t += 0.003  # each tick costs 3 ms of a 10 ms period
        if len(starts) == 3:
            raise RuntimeError("one bad tick")
        if len(starts) == 6:
            stop.set()

    run_fixed_rate(0.01, tick, stop, on_error=errors.append, wait=clock.sleep)
    np.testing.assert_allclose(np.diff(starts), 0.01)  # no drift from the tick cost
    assert len(starts) == 6 and [str(e) for e in errors] == ["one bad tick"]


def test_a_stall_resynchronises_instead_of_bursting(clock):
    stop, starts, resyncs = threading.Event(), [], []

    def tick(now):
        starts.append(now)
        if len(starts) == 2:
            clock.t += 1.0  # a 1 s stall: 100 periods behind
        if len(starts) == 5:
            stop.set()

    run_fixed_rate(
        0.01,
        tick,
        stop,
        on_error=pytest.fail,
        wait=clock.sleep,
        on_resync=lambda: resyncs.append(clock.t),
    )
    assert len(resyncs) == 1
    np.testing.assert_allclose(np.diff(starts[2:]), 0.01)  # back to the rate, no burst


def test_small_lag_is_caught_up_not_resynchronised(clock):
    stop, starts, resyncs = threading.Event(), [], []

    def tick(now):
        starts.append(now)
        if len(starts) == 2:
            clock.t += 0.035  # 3.5 periods late: within max_lag_periods 20
        if len(starts) == 8:
            stop.set()

    run_fixed_rate(
        0.01,
        tick,
        stop,
        on_error=pytest.fail,
        wait=clock.sleep,
        on_resync=lambda: resyncs.append(1),
    )
    assert not resyncs
    assert starts[-1] == pytest.approx(starts[0] + 0.07)  # the deadlines held


def test_refuses_a_bad_period():
    with pytest.raises(ValueError, match="period_s"):
        run_fixed_rate(0.0, lambda _t: None, threading.Event(), on_error=print)


def test_ring_stats_keeps_the_last_values_and_counts_all():
    r = RingStats(4)
    assert r.summary_ms("n", {"median_ms": 50}) == {"n": 0}
    for v in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        r.add(v * 1e-3)
    assert r.total == 6
    assert sorted(r.window() * 1e3) == pytest.approx([3.0, 4.0, 5.0, 6.0])
    s = r.summary_ms("n", {"median_ms": 50, "max_ms": 100})
    assert s == {"n": 6, "median_ms": 4.5, "max_ms": 6.0}
    r.reset()
    assert r.total == 0 and r.window().size == 0
    with pytest.raises(ValueError):
        RingStats(0)
