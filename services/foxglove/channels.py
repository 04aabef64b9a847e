"""Foxglove SDK channels for the converter's topics, bound to one SDK context.

A context is one set of sinks: the live WebSocket server has its own, each MCAP file its
own, so a recorder and a live bridge in one process never write into each other.
"""

from __future__ import annotations

import threading
from typing import Any

import foxglove
from foxglove import channels as fch
from foxglove import messages as fm

from services.foxglove import convert as cv

# The schema each topic carries (the camera image's depends on camera_format).
LIVE_TYPES = {
    cv.T_DEPTH: fm.RawImage,
    cv.T_CALIB: fm.CameraCalibration,
    cv.T_SALIENCY: fm.RawImage,
    cv.T_HEAT: fm.RawImage,
    cv.T_OVERLAY: fm.CompressedImage,
    cv.T_OCCUPANCY: fm.Grid,
    cv.T_ATTENTIVENESS: fm.Grid,
    cv.T_TF: fm.FrameTransforms,
    cv.T_FORCE: fm.SceneUpdate,
    cv.T_STATS: dict,
    cv.T_EVENTS: fm.Log,
    cv.T_HEALTH: dict,
    cv.T_NOTICE: fm.ImageAnnotations,
}


def topic_types(camera_format: str) -> dict[str, type]:
    image = fm.CompressedImage if camera_format == "jpeg" else fm.RawImage
    return {cv.T_IMAGE: image, **LIVE_TYPES}


class ChannelSet:
    """Typed channels by topic, created on first use (or all at once with ``declare``)."""

    def __init__(self, context: foxglove.Context):
        self.context = context
        # a foxglove.Channel (JSON) or one of foxglove.channels' typed ones: no common base
        self.channels: dict[str, Any] = {}
        self.logged: dict[str, int] = {}
        self._lock = threading.Lock()

    def _make(self, topic: str, kind: type):
        if kind is dict:
            return foxglove.Channel(topic, schema=cv.JSON_SCHEMAS[topic], context=self.context)
        cls = getattr(fch, f"{kind.__name__}Channel")
        return cls(topic, context=self.context)

    def declare(self, types: dict[str, type]) -> None:
        for topic, kind in types.items():
            if topic not in self.channels:
                self.channels[topic] = self._make(topic, kind)

    def get(self, topic: str, message):
        ch = self.channels.get(topic)
        if ch is None:
            with self._lock:
                ch = self.channels.get(topic)
                if ch is None:
                    ch = self.channels[topic] = self._make(topic, type(message))
        return ch

    def has_sinks(self, topic: str) -> bool:
        ch = self.channels.get(topic)
        return ch is not None and ch.has_sinks()

    def log(self, topic: str, message, log_ns: int | None = None) -> None:
        self.get(topic, message).log(message, log_time=log_ns)
        with self._lock:
            self.logged[topic] = self.logged.get(topic, 0) + 1

    def close(self) -> None:
        for ch in self.channels.values():
            try:
                ch.close()
            except Exception:
                pass
