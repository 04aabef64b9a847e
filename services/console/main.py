"""``ame console`` / ``python -m services.console``: argument parsing only."""

from __future__ import annotations

import dataclasses
import sys

from common.config import ConfigError
from common.runtime import run_service
from services.console.config import ConsoleConfig


def _extra(parser) -> None:
    g = parser.add_argument_group("console")
    g.add_argument(
        "--drive",
        action="store_true",
        help="drive the robot from the page (browser device backend; publishes "
        "cmd_vel, so do not run the device service at the same time)",
    )
    g.add_argument(
        "--host",
        help="HTTP bind address (default 127.0.0.1); off loopback every "
        "request needs a token (console.token, or one printed at "
        "start)",
    )
    g.add_argument("--port", type=int, help="HTTP port (default 8080; 0 = any free port)")


def _make_node(cfg: ConsoleConfig, rt, args):
    from services.console.node import ConsoleNode

    over = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    if args.drive:
        over["drive"] = True
    try:
        cfg = dataclasses.replace(cfg, **over)
    except ValueError as exc:  # run_service: one line, exit 2
        raise ConfigError(str(exc)) from None
    return ConsoleNode(cfg, rt)


def main(argv=None) -> int:
    from services.console.node import ConsoleNode, ConsoleUnavailable

    try:
        return run_service(
            ConsoleNode,
            ConsoleConfig,
            argv,
            description="AME operator console: live view, maps and browser "
            "driving on a local web page (default "
            "http://127.0.0.1:8080)",
            extra_args=_extra,
            make_node=_make_node,
        )
    except ConsoleUnavailable as exc:
        sys.stderr.write(f"console: {exc}\n")
        return 3
