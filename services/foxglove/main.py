"""``ame foxglove`` / ``python -m services.foxglove``: argument parsing only."""

from __future__ import annotations

import sys

from common.runtime import run_service
from services.foxglove.config import FoxgloveConfig

MISSING_SDK = (
    "the Foxglove bridge needs the foxglove-sdk package: "
    "bash deploy/install.sh --extras foxglove "
    "(in another environment: pip install 'ame[foxglove]')"
)


def sdk_available() -> bool:
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv=None) -> int:
    if not sdk_available():
        sys.stderr.write(f"foxglove: {MISSING_SDK}\n")
        return 2
    from services.foxglove.node import FoxgloveNode, FoxgloveUnavailable

    try:
        return run_service(
            FoxgloveNode,
            FoxgloveConfig,
            argv,
            description="Serve the AME keys live to Foxglove on a WebSocket "
            "(default ws://127.0.0.1:8765; --set port=N)",
        )
    except FoxgloveUnavailable as exc:
        sys.stderr.write(f"foxglove: {exc}\n")
        return 3


def cmd_export(argv=None) -> int:
    """``ame export IN.mcap OUT.mcap``."""
    if not sdk_available():
        sys.stderr.write(f"ame export: {MISSING_SDK}\n")
        return 2
    from services.foxglove.recording import cmd_export as run

    return run(argv)
