"""A Foxglove WebSocket client that is not the SDK, for tests.

It speaks the protocol from its specification (foxglove/ws-protocol, v1): JSON text
frames ``serverInfo``, ``advertise``, ``unadvertise``, ``status`` from the server, and
``subscribe``/``unsubscribe`` from the client; binary frames with opcode 1 carry message
data as ``u8 opcode, u32 subscription id, u64 log time (ns), payload`` little-endian. The
payloads are decoded with ``foxglove-schemas-protobuf``, the schema package Foxglove
publishes, independently of the SDK that encoded them.
"""

from __future__ import annotations

import importlib
import json
import struct
import threading

from websockets.sync.client import connect

# The SDK accepts the new name; older servers spoke foxglove.websocket.v1 (same protocol).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 1
_HEADER = struct.Struct("<BIQ")


def protobuf_class(schema_name: str):
    """``foxglove.Grid`` -> foxglove_schemas_protobuf.Grid_pb2.Grid."""
    pkg, _, name = schema_name.partition(".")
    assert pkg == "foxglove", schema_name
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def decode(channel: dict, payload: bytes):
    """A message payload decoded by its channel's advertised encoding."""
    if channel["encoding"] == "json":
        return json.loads(payload)
    assert channel["encoding"] == "protobuf", channel
    msg = protobuf_class(channel["schemaName"])()
    msg.ParseFromString(payload)
    return msg


class FoxgloveClient:
    """Collects everything the server sends on a background thread."""

    def __init__(self, url: str, open_timeout_s: float = 10.0):
        self.ws = connect(
            url,
            subprotocols=SUBPROTOCOLS,
            open_timeout=open_timeout_s,
            max_size=None,
            compression=None,
        ).__enter__()
        self.subprotocol = self.ws.subprotocol
        self._lock = threading.Lock()
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # advertised, by channel id
        self.statuses: list[dict] = []
        self.frames: dict[int, list] = {}  # subscription id -> [(log_ns, payload)]
        self.bad_frames: list[bytes] = []  # binary frames that break the framing
        self._sub_ids: dict[str, int] = {}
        self._next_id = 1
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True, name="fox-client")
        self._thread.start()

    def _read(self) -> None:
        try:
            while True:
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                else:
                    self._on_binary(frame)
        except Exception:
            pass
        finally:
            self.closed.set()

    def _on_text(self, m: dict) -> None:
        with self._lock:
            op = m.get("op")
            if op == "serverInfo":
                self.server_info = m
            elif op == "advertise":
                for ch in m["channels"]:
                    self.channels[ch["id"]] = ch
            elif op == "unadvertise":
                for cid in m["channelIds"]:
                    self.channels.pop(cid, None)
            elif op == "status":
                self.statuses.append(m)

    def _on_binary(self, frame: bytes) -> None:
        if len(frame) < _HEADER.size or frame[0] != MESSAGE_DATA:
            with self._lock:
                self.bad_frames.append(frame)
            return
        _op, sub_id, log_ns = _HEADER.unpack_from(frame)
        with self._lock:
            self.frames.setdefault(sub_id, []).append((log_ns, bytes(frame[_HEADER.size :])))

    # -- queries
    def channel(self, topic: str) -> dict | None:
        with self._lock:
            for ch in self.channels.values():
                if ch["topic"] == topic:
                    return ch
        return None

    def topics(self) -> dict[str, str]:
        with self._lock:
            return {ch["topic"]: ch["schemaName"] for ch in self.channels.values()}

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            ch = self.channel(topic)
            assert ch is not None, f"{topic} not advertised"
            sid = self._next_id
            self._next_id += 1
            self._sub_ids[topic] = sid
            subs.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def raw(self, topic: str) -> list[tuple[int, bytes]]:
        with self._lock:
            return list(self.frames.get(self._sub_ids[topic], []))

    def messages(self, topic: str) -> list:
        ch = self.channel(topic)
        return [decode(ch, payload) for _ns, payload in self.raw(topic)]

    def count(self, topic: str) -> int:
        return len(self.raw(topic))

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)

    def abort(self) -> None:
        """Drop the TCP connection without a closing handshake, as a crashed tab would."""
        self.ws.socket.close()
        self._thread.join(timeout=5)
