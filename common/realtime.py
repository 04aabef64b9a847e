"""Fixed-rate loops, SCHED_FIFO and loop statistics, once for every service.

Three loops in AME run at a fixed rate: the runtime's periodic timers (``Service.every``),
the haptics loop (1 kHz) and the device I/O loop (1 kHz). All three sleep to absolute
deadlines (no drift), survive a tick that raises, and catch up after a stall by
resynchronising rather than bursting; :func:`run_fixed_rate` is that loop. No Zenoh here.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

import numpy as np


def set_realtime(priority: int, log: logging.Logger, what: str = "loop") -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux).

    ``priority <= 0`` leaves the thread alone. Refused (no permission, no such policy) is a
    warning, not an error: the loop then runs at normal priority. True if it took effect.
    """
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("realtime_priority %d refused (%s): %s at normal priority", priority, exc, what)
        return False
    log.info("%s thread at SCHED_FIFO priority %d", what, priority)
    return True


def run_fixed_rate(
    period_s: float,
    tick: Callable[[float], None],
    stop: threading.Event,
    *,
    on_error: Callable[[Exception], None],
    max_lag_periods: float = 20.0,
    on_resync: Callable[[], None] | None = None,
    wait: Callable[[float], object] | None = None,
) -> None:
    """Call ``tick(start_monotonic)`` every ``period_s`` until ``stop`` is set.

    Deadlines are absolute (``deadline += period_s``), so a slow tick shortens the next
    sleep instead of shifting every later tick. A tick that raises goes to ``on_error`` and
    the loop goes on. Behind by more than ``max_lag_periods`` periods (a stall, a
    suspended VM) the loop starts afresh from now (``on_resync``) instead of running the
    missed ticks back to back. ``wait(delay_s)`` sleeps; the default ``time.sleep`` is
    the most precise, ``stop.wait`` stops sooner on long periods.
    """
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0 (got {period_s})")
    sleep = time.sleep if wait is None else wait
    deadline = time.monotonic()
    while not stop.is_set():
        start = time.monotonic()
        try:
            tick(start)
        except Exception as exc:  # noqa: BLE001 - one bad tick must not end the loop
            on_error(exc)
        deadline += period_s
        delay = deadline - time.monotonic()
        if delay > 0:
            sleep(delay)
        elif delay < -max_lag_periods * period_s:
            deadline = time.monotonic()
            if on_resync is not None:
                on_resync()


class RingStats:
    """The last ``size`` values of a measurement (a loop period, a compute time).

    ``add`` writes one float into a preallocated ring: no allocation and no lock on the
    measuring thread (one writer). ``window`` copies the values held, for statistics on
    another thread; ``total`` counts every value ever added.
    """

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"size must be >= 1 (got {size})")
        self._buf = np.zeros(int(size))
        self._n = 0
        self._lock = threading.Lock()

    @property
    def total(self) -> int:
        return self._n

    def add(self, value: float) -> None:
        self._buf[self._n % self._buf.size] = value
        self._n += 1

    def reset(self) -> None:
        with self._lock:
            self._n = 0

    def window(self) -> np.ndarray:
        """A copy of the values held (at most ``size``, oldest order not kept)."""
        with self._lock:
            return self._buf[: min(self._n, self._buf.size)].copy()

    def summary_ms(self, count_name: str, percentiles: dict[str, float], decimals: int = 4) -> dict:
        """``{count_name: total}`` plus ``{name: percentile in ms}`` of the window.

        Only the count when nothing was added yet. Values are taken to be seconds.
        """
        vals = self.window()
        if not vals.size:
            return {count_name: 0}
        ms = vals * 1e3
        out: dict = {count_name: int(self._n)}
        for name, pct in percentiles.items():
            out[name] = round(float(np.percentile(ms, pct)), decimals)
        return out
