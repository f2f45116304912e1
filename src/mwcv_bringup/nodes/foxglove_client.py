"""A minimal client of the Foxglove WebSocket protocol (``websockets``, sync API; a test
dependency), for the bridge's tests and benchmark: written from the protocol's spec, independent
of the SDK the bridge uses, so a test through it checks the bridge, not the SDK against itself.

Text frames are JSON (``serverInfo``, ``advertise``, ``unadvertise``, ``status``); binary frames
from the server: opcode 1 = message data (u32 subscription id, u64 log time ns, payload), 2 = time
(u64 ns); from the client: opcode 1 = message data (u32 client channel id, payload).
"""
from __future__ import annotations

import json
import struct
import time

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


class FoxgloveClient:
    def __init__(self, port: int, timeout: float = 10.0) -> None:
        self._cm = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=timeout,
                           max_size=None)
        self.ws = self._cm.__enter__()
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.statuses: list[dict] = []
        self.times: list[int] = []
        # subscription id -> (log time [ns], payload, receive wall time [s, time.time()])
        self.messages: dict[int, list[tuple[int, bytes, float]]] = {}
        self._next_sub = 1

    def close(self) -> None:
        self._cm.__exit__(None, None, None)

    def pump(self, seconds: float = 0.0, until=None) -> bool:
        """Read frames for ``seconds`` (or until ``until()`` is true); returns ``until()``."""
        end = time.monotonic() + seconds
        while True:
            if until is not None and until():
                return True
            left = end - time.monotonic()
            if left <= 0:
                return bool(until()) if until is not None else True
            try:
                frame = self.ws.recv(timeout=min(left, 0.2))
            except TimeoutError:
                continue
            self._handle(frame)

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            d = json.loads(frame)
            op = d.get("op")
            if op == "serverInfo":
                self.server_info = d
            elif op == "advertise":
                for c in d["channels"]:
                    self.channels[c["topic"]] = c
            elif op == "unadvertise":
                ids = set(d["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in ids}
            elif op == "status":
                self.statuses.append(d)
            return
        if frame[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.setdefault(sub, []).append((log_time, bytes(frame[13:]), time.time()))
        elif frame[0] == 2:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def subscribe(self, topic: str) -> int:
        sid = self._next_sub
        self._next_sub += 1
        sub = {"id": sid, "channelId": self.channels[topic]["id"]}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
        return sid

    def unsubscribe(self, sid: int) -> None:
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [sid]}))

    def advertise(self, cid: int, topic: str, schema_name: str, encoding: str = "cdr") -> None:
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": cid, "topic": topic, "encoding": encoding, "schemaName": schema_name}]}))

    def publish(self, cid: int, payload: bytes) -> None:
        self.ws.send(b"\x01" + struct.pack("<I", cid) + payload)
