"""``ame``: one command for every AME tool. ``ame <command> --help`` tells more.

Also the pieces every command's argument parsing shares: :func:`number_arg` (a flag
checked by the same limits as a config field, so ``--for nan`` is refused like
``period_s: NaN``) and :class:`~common.params.ConfigError`, which :func:`main` turns
into one line and exit code 2 for any command.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable

from common.params import NON_NEGATIVE, POSITIVE, ConfigError, Int, Num

# command -> (module:function, one-line help). Modules load only when used.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("services.study.demo:main", "run one simulated trial through every service; report"),
    "study": ("services.study.study:main", "the paper's study with simulated operators"),
    "sweep": ("services.study.sweep:main", "the study over a grid or list of parameter values"),
    "calibrate": (
        "services.study.calibrate:main",
        "force scale from the system's own maps (GPF ~10 N at the working areas)",
    ),
    "up": ("common.launcher:main", "start the services of a profile (default: local)"),
    "router": ("common.router:main", "run a Zenoh router (for hosts without zenohd)"),
    "status": ("common.tools:cmd_status", "list live services and their counters"),
    "get": ("common.tools:cmd_get", "print attentiveness/occupancy map state or a config"),
    "certs": ("common.certs:main", "make a CA, host certificates, users and Zenoh TLS configs"),
    "record": ("common.recorder:cmd_record", "record Zenoh traffic to an MCAP file"),
    "replay": ("common.recorder:cmd_replay", "publish an MCAP recording again"),
    "console": (
        "services.console.main:main",
        "operator console in the browser: live view, maps, driving (:8080)",
    ),
    "foxglove": (
        "services.foxglove.main:main",
        "serve the live system to Foxglove (ws://127.0.0.1:8765; ame[foxglove])",
    ),
    "export": (
        "services.foxglove.main:cmd_export",
        "convert an ame record MCAP file into Foxglove's schemas",
    ),
}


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


def usage() -> str:
    lines = ["usage: ame <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"ame: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module, func = COMMANDS[name][0].split(":")
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except ConfigError as exc:  # a bad value the user gave: one line, no traceback
        print(f"ame {name}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
