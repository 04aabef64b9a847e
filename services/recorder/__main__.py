"""``python -m services.recorder OUT.mcap``: the recorder as a service (msgpack; ``ame
record --foxglove`` for Foxglove's schemas)."""

from services.recorder.main import cmd_record

raise SystemExit(cmd_record())
