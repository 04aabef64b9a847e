"""The recorder service: every key under ``ame/{robot}/`` (or the given expressions)
into a recording, as it arrives.

Reads: ``ame/{robot}/**`` undecoded (``subscribe_raw``), less the ``config/`` and
``alive/`` keys. Writes: nothing on Zenoh; a file. It is a service like the others,
so ``ame status`` and ``ame get config recorder`` show what it has written. What the
file holds is the ``make_recorder`` it is given: :class:`common.recording.McapRecorder`
(msgpack, for ``ame replay``) unless ``ame record --foxglove`` hands it the Foxglove
service's writer (the application chooses; services do not import each other).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from common.mount import MountWatcher
from common.recording import MOUNT_METADATA, McapRecorder, QueuedRecorder
from common.runtime import Service

MakeRecorder = Callable[[Path, str], QueuedRecorder]  # (file, robot id) -> a recorder


class RecorderNode(Service):
    """Records every key under ame/{robot}/ (or the given expressions) to MCAP.

    It is a service like the others, so ``ame status`` and ``ame get config
    recorder`` show how many messages it has written.
    """

    name = "recorder"

    def __init__(
        self,
        cfg,
        runtime,
        out: Path,
        exprs: list[str] | None = None,
        make_recorder: MakeRecorder = McapRecorder,
        fmt: str = "msgpack",
    ):
        super().__init__(cfg, runtime)
        self.out, self.exprs = out, exprs
        self.make_recorder, self.fmt = make_recorder, fmt
        self.rec: QueuedRecorder | None = None
        self.mount_watcher: MountWatcher | None = None

    def setup(self):
        rec = self.make_recorder(self.out, self.keys.robot)
        self.rec = rec
        self._watch_mount(rec)
        skip = (self.keys.prefix + "/config/", self.keys.prefix + "/alive/")
        for expr in self.exprs or [self.keys.everything]:

            def on_sample(payload, sample, _skip=skip, _rec=rec):
                key = str(sample.key_expr)
                if not key.startswith(_skip):
                    _rec.offer(key, payload)

            self.subscribe_raw(expr, on_sample)

    def _watch_mount(self, rec: QueuedRecorder) -> None:
        """The mapper's base_T_camera into the file (metadata ``mapper``), so ame export and
        Foxglove place a real camera, which sends no pose, on the robot."""

        def on_mount(t) -> None:
            rec.offer_metadata(MOUNT_METADATA, {"base_T_camera": json.dumps(t.ravel().tolist())})

        watcher = MountWatcher(self._live_session, self.keys, on_mount, self.stop_event)
        self._entities.append(watcher.poke_when_the_mapper_comes())
        self.thread(watcher.run, "recorder:mount")
        self.mount_watcher = watcher

    def extra_status(self):
        rec = self.rec
        mount = None if self.mount_watcher is None else self.mount_watcher.mount
        return {
            "file": str(self.out),
            "written": rec.written if rec else 0,
            "dropped": rec.dropped if rec else 0,
            "format": self.fmt,
            "camera_mount": None if mount is None else mount.ravel().tolist(),
        }

    def teardown(self):
        if self.rec is not None:
            self.rec.close()
