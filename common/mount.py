"""The camera's mount on the robot, ``base_T_camera``, as the running mapper has it.

Frames from a real camera (the RealSense service, the ROS 2 bridge) carry no pose; the
mapper places them with its configured ``base_T_camera``. The Foxglove bridge and the
recorders ask the mapper for it on ``config/mapper`` (its config reply), so the camera in
Foxglove's 3-D view hangs where the mapper maps from, whatever profile or ``--set`` set
it. No Foxglove SDK here: ``ame record`` (msgpack) uses it too.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import msgpack
import numpy as np
import zenoh

from common.geometry import camera_mount
from common.keys import Keys

ASK_PERIOD_S = 5.0  # ask again this often (a mapper restarted with another mount)
ASK_TIMEOUT_S = 1.0

log = logging.getLogger("ame.mount")


def mount_from_status(status) -> np.ndarray | None:
    """``base_T_camera`` from a ``config/mapper`` reply body; None if it has none.

    ``ValueError`` if it has one that is not a rigid transform.
    """
    try:
        values = status["config"]["mapper"]["base_T_camera"]
    except (KeyError, TypeError):
        return None
    return camera_mount(values)


def ask_mapper(session: zenoh.Session, keys: Keys, timeout_s: float = ASK_TIMEOUT_S):
    """The running mapper's ``base_T_camera`` (4x4), or None (no mapper, no answer)."""
    for reply in session.get(keys.config("mapper"), timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            status = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
            mount = mount_from_status(status)
        except (ValueError, msgpack.UnpackException) as exc:
            log.warning("the mapper's base_T_camera is not usable: %s", exc)
            continue
        if mount is not None:
            return mount
    return None


class MountWatcher:
    """Asks the mapper now, every ``period_s`` and whenever ``poke`` is called (the
    mapper's liveliness token appeared); ``on_mount(t)`` gets each new answer."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        on_mount: Callable[[np.ndarray], None],
        stop: threading.Event,
        period_s: float = ASK_PERIOD_S,
    ):
        self._session, self._keys, self._on_mount = session, keys, on_mount
        self._stop, self._period_s = stop, period_s
        self._poke = threading.Event()
        self.mount: np.ndarray | None = None

    def poke(self) -> None:
        self._poke.set()

    def poke_when_the_mapper_comes(self):
        """A liveliness subscriber that pokes when the mapper's token appears (also one
        already there: a first ask can come before the router has its queryable); keep it
        and undeclare it with the session's other entities."""

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                self.poke()

        return self._session.liveliness().declare_subscriber(
            self._keys.alive("mapper"), on_token, history=True
        )

    def run(self) -> None:
        while not self._stop.is_set():
            self._poke.clear()
            try:
                mount = ask_mapper(self._session, self._keys)
            except Exception as exc:  # a closing session: try again, or stop
                log.debug("asking the mapper for base_T_camera failed: %s", exc)
                mount = None
            if mount is not None and (self.mount is None or not np.array_equal(mount, self.mount)):
                self.mount = mount
                log.info("camera mount from the mapper: base_T_camera = %s", mount.ravel().tolist())
                self._on_mount(mount)
            self._sleep()

    def _sleep(self) -> None:
        """Until the next ask: ``period_s``, a poke or the stop, whichever comes first."""
        deadline = time.monotonic() + self._period_s
        while not (self._stop.is_set() or self._poke.is_set()):
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self._poke.wait(min(left, 0.1))  # sliced: the stop is another event
