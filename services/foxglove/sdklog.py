"""The Foxglove SDK's own log lines, thinned so that one client cannot flood the log.

The SDK's WebSocket server (Rust) logs through Python's ``logging`` under
``foxglove.websocket.*``, one line per event: a subscribe naming 10 000 unknown channel
ids gives 10 000 ERROR lines. :class:`RepeatFilter` lets the first line of a kind through
and counts the rest for ``period_s``; the count comes out as one line, either with the
next line of that kind after the period or when :meth:`RepeatFilter.flush` is called
(the bridge calls it with every health report), so a burst costs two lines and nothing
is hidden without saying so.

A line's kind is its logger, level and text with the numbers taken out: the unknown ids,
the client's port and the address all differ, the complaint is the same.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from dataclasses import dataclass

SDK_LOGGERS = ("foxglove.websocket.connected_client", "foxglove.websocket.server")
_NUMBERS = re.compile(r"\d+")


@dataclass
class _Kind:
    logger: logging.Logger
    level: int
    example: str  # the first line of the kind, as logged
    opened: float  # when the current period began
    suppressed: int = 0


def kind_of(record: logging.LogRecord) -> tuple[str, int, str]:
    return record.name, record.levelno, _NUMBERS.sub("#", record.getMessage())


class RepeatFilter(logging.Filter):
    """At most one line per kind per ``period_s``, plus one line counting the rest."""

    def __init__(self, period_s: float = 1.0, clock=time.monotonic):
        super().__init__()
        self.period_s = float(period_s)
        self._clock = clock
        self._kinds: dict[tuple[str, int, str], _Kind] = {}
        self._lock = threading.Lock()
        self._emitting = threading.local()

    def filter(self, record: logging.LogRecord) -> bool:
        if getattr(self._emitting, "on", False):  # our own summary line
            return True
        key, now = kind_of(record), self._clock()
        logger = logging.getLogger(record.name)
        with self._lock:
            kind = self._kinds.get(key)
            if kind is not None and now - kind.opened < self.period_s:
                kind.suppressed += 1
                return False
            earlier = kind.suppressed if kind is not None else 0
            example = kind.example if kind is not None else record.getMessage()
            self._kinds[key] = _Kind(logger, record.levelno, record.getMessage(), now)
        if earlier:
            self._summary(logger, record.levelno, earlier, example)
        return True

    def flush(self, force: bool = False) -> int:
        """Log the count of each kind whose period is over (every kind with ``force``).

        A kind that was counted starts a new period, so a flood that goes on gives one
        line per kind per ``period_s``. Returns how many lines it wrote.
        """
        now = self._clock()
        with self._lock:
            due = [
                k
                for k in self._kinds.values()
                if k.suppressed and (force or now - k.opened >= self.period_s)
            ]
            out = [(k.logger, k.level, k.suppressed, k.example) for k in due]
            for k in due:
                k.suppressed, k.opened = 0, now
        for logger, level, n, example in out:
            self._summary(logger, level, n, example)
        return len(out)

    def _summary(self, logger: logging.Logger, level: int, n: int, example: str) -> None:
        self._emitting.on = True
        try:
            logger.log(level, "%d more like this were not logged (the first: %s)", n, example)
        finally:
            self._emitting.on = False


_shared: RepeatFilter | None = None
_users = 0
_shared_lock = threading.Lock()


def install() -> RepeatFilter:
    """The process's filter on the SDK's loggers (shared by every bridge in the process)."""
    global _shared, _users
    with _shared_lock:
        if _shared is None:
            _shared = RepeatFilter()
            for name in SDK_LOGGERS:
                logging.getLogger(name).addFilter(_shared)
        _users += 1
        return _shared


def uninstall() -> None:
    """Release :func:`install`; the last user flushes and removes the filter."""
    global _shared, _users
    with _shared_lock:
        _users = max(0, _users - 1)
        if _users or _shared is None:
            return
        flt, _shared = _shared, None
    flt.flush(force=True)
    for name in SDK_LOGGERS:
        logging.getLogger(name).removeFilter(flt)
