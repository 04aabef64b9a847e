"""SourceLag: a sample's age from its source stamp, whatever the clock offset."""

import pytest

from services.haptics.core import SourceLag


def feed(lag: SourceLag, pairs):
    return [lag.age(stamp, rx) for stamp, rx in pairs]


def test_fresh_stream_with_any_offset_is_age_zero():
    lag = SourceLag(tolerance_s=0.1)
    ages = feed(
        lag, [(1000.0 + 0.01 * k, 5.0 + 0.01 * k + (0.002 if k % 3 else 0.0)) for k in range(300)]
    )
    assert max(ages) <= 0.0021


def test_backlog_is_old_then_fresh_again():
    lag = SourceLag(tolerance_s=0.1)
    feed(lag, [(0.01 * k, 100.0 + 0.01 * k) for k in range(100)])  # up to t = 101
    # cut for 3 s, then 3 s of queued samples arrive within 50 ms
    backlog = [(1.0 + 0.01 * k, 104.0 + 0.00017 * k) for k in range(300)]
    ages = feed(lag, backlog)
    # 3 s late, less the floor's allowed creep over the 3 s gap (0.05 s/s) ...
    assert ages[0] == pytest.approx(3.0 - 0.15, abs=0.01)
    # ... and every queued sample that is really older than 0.3 s is judged older than
    # the 0.1 s stale threshold (the last ones of the queue are nearly fresh, rightly)
    true_age = [rx - st - 100.0 for st, rx in backlog]
    assert all(a > 0.1 for a, t in zip(ages, true_age, strict=True) if t > 0.3)
    # the live stream resumes: its lag is the old floor again
    assert lag.age(4.06, 104.06) == pytest.approx(0.0, abs=1e-9)


def test_source_clock_reset_and_offset_change_are_rebased():
    lag = SourceLag(tolerance_s=0.1, rebase_after_s=0.2)
    feed(lag, [(50.0 + 0.01 * k, 10.0 + 0.01 * k) for k in range(100)])
    # a simulator reset: the stamps start again at 0
    assert lag.age(0.0, 11.01) == 0.0
    feed(lag, [(0.01 * k, 11.01 + 0.01 * k) for k in range(1, 50)])
    # a steady offset change without going back: the stamps pause for 2 s of our
    # time, then run on at the normal pace (a source that stalled and resynchronised)
    ages = feed(lag, [(0.5 + 0.01 * k, 13.5 + 0.01 * k) for k in range(100)])
    assert ages[0] > 1.0 and ages[-1] == pytest.approx(0.0, abs=1e-9)  # rebased after 0.2 s


def test_slightly_slow_source_clock_is_not_late():
    lag = SourceLag(tolerance_s=0.1, rise_per_s=0.05)
    ages = feed(lag, [(0.97 * 0.01 * k, 0.01 * k) for k in range(3000)])  # RTF 0.97, 30 s
    assert max(ages) < 0.1
