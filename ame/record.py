"""``ame record``: the recorder service's command, offered the Foxglove writer too.

The recorder (``services/recorder``) writes msgpack recordings; the Foxglove format is
the Foxglove service's (``services/foxglove/recording.py``, needs ``ame[foxglove]``).
Services do not import each other, so the application hands the recorder that writer.
"""

from __future__ import annotations

from pathlib import Path

from common.recording import QueuedRecorder
from services.recorder.main import cmd_record as _cmd_record


def _foxglove_recorder(path: Path, robot: str) -> QueuedRecorder:
    from services.foxglove.recording import FoxgloveRecorder  # the optional extra

    return FoxgloveRecorder(path, robot)


def cmd_record(argv=None) -> int:
    return _cmd_record(argv, {"foxglove": _foxglove_recorder})
