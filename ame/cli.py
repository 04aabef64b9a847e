"""``ame``: one command for every AME tool. ``ame <command> --help`` tells more.

:func:`main` turns a :class:`~common.params.ConfigError` from any command into one line
and exit code 2; the argument types the commands share (a flag checked by the same limits
as a config field, so ``--for nan`` is refused like ``period_s: NaN``) are in
:mod:`common.args`.
"""

from __future__ import annotations

import importlib
import sys

from common.params import ConfigError

# command -> (module:function, one-line help). Modules load only when used.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("ame.demo:main", "run one simulated trial through every service; report"),
    "study": ("services.study.study:main", "the paper's study with simulated operators"),
    "people": ("ame.people:main", "the study with people: live trials, the TLX in the console"),
    "sweep": ("services.study.sweep:main", "the study over a grid or list of parameter values"),
    "calibrate": (
        "services.study.calibrate:main",
        "force scale from the system's own maps (GPF ~10 N at the working areas)",
    ),
    "up": ("ame.launcher:main", "start the services of a profile (default: local)"),
    "router": ("ame.router:main", "run a Zenoh router (for hosts without zenohd)"),
    "status": ("ame.tools:cmd_status", "list live services and their counters"),
    "get": ("ame.tools:cmd_get", "print attentiveness/occupancy map state or a config"),
    "config": ("ame.sections:main", "list the config sections, show one, check files or a profile"),
    "certs": ("ame.certs:main", "make a CA, host certificates, users and Zenoh TLS configs"),
    "record": ("ame.record:cmd_record", "record Zenoh traffic to an MCAP file"),
    "replay": ("services.recorder.main:cmd_replay", "publish an MCAP recording again"),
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
