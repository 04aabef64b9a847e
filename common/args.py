"""Argument types for the command lines: the same limits that config fields use
(:mod:`common.params`), so ``--for nan`` or ``--port 70000`` exit 2 with the limit's
own words instead of a traceback. Base layer: argparse and ``common.params`` only."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable

from common.params import NON_NEGATIVE, POSITIVE, Int, Num


def number_arg(limit: Num) -> Callable[[str], float]:
    """An argparse ``type`` for a number within ``limit`` (a :class:`common.params.Num`):
    ``--for nan``, ``--port 70000`` exit 2 with ``argument --for: must be ... (got 'nan')``."""

    def parse(text: str) -> float:
        try:
            value: float = int(text) if limit.integer else float(text)
        except ValueError:
            value = math.nan  # "abc": refused with the limit's own words
        why = limit.why(value)
        if why is not None:
            raise argparse.ArgumentTypeError(f"{why} (got {text!r})")
        return value

    parse.__name__ = "integer" if limit.integer else "number"
    return parse


def checked_arg(check: Callable[[str], str], what: str) -> Callable[[str], str]:
    """An argparse ``type`` from a check that raises ``ValueError`` (``check_service_name``):
    its message, not a traceback, and exit 2."""

    def parse(text: str) -> str:
        try:
            return check(text)
        except ValueError as exc:  # "service: must be ..." -> "argument service: must be ..."
            head, sep, rest = str(exc).partition(": ")
            raise argparse.ArgumentTypeError(
                rest if sep and head.isidentifier() else str(exc)
            ) from None

    parse.__name__ = what
    return parse


SECONDS = number_arg(POSITIVE)  # --for, --timeout, --remind-every: finite, > 0
RATE = number_arg(NON_NEGATIVE)  # --rate: finite, >= 0 (0: as fast as possible)
FINITE = number_arg(Num())  # a coordinate
PORT = number_arg(Int(0, 65535))


def field_overrides(items: list[str]) -> dict:
    """``--set FIELD=VALUE`` items as config overrides: VALUE as JSON where it parses
    (``0.5``, ``true``, ``[1, 2]``), else as the text itself. ``ValueError`` for an item
    without ``=``."""
    out: dict = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set takes FIELD=VALUE (got {item!r})")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
    return out
