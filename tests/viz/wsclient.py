"""A minimal Foxglove WebSocket protocol client, independent of the SDK: JSON advertise /
unadvertise / subscribe / status, binary message data (op 0x01: subscription id u32, log time u64
ns, payload, little-endian). Like the Foxglove app, it reconnects when the server goes away while
it runs and subscribes afresh.

It offers both names of the protocol: `foxglove.websocket.v1` (the ws-protocol spec) and
`foxglove.sdk.v1`, the same protocol under the name the Foxglove SDK's server (0.30) accepts; that
server refuses a client offering only the old name (HTTP 400, docs/foxglove.md)."""

from __future__ import annotations

import base64
import json
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = (Subprotocol("foxglove.websocket.v1"), Subprotocol("foxglove.sdk.v1"))


@dataclass
class Advertised:
    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: bytes


@dataclass
class Received:
    topic: str
    log_time_ns: int
    payload: bytes


@dataclass
class FoxgloveClient:
    """Connects, subscribes to `topics` as they are advertised, collects what arrives. With
    `stall_after_subscribe`, stops reading once subscribed to all of them (a client that hangs),
    on a socket with a small receive buffer so that the server's side fills at once."""

    port: int
    topics: set[str] | None  # None: every channel advertised
    stall_after_subscribe: bool = False
    connect_within_s: float = 0.0  # keep trying to connect this long (a server still starting)
    reconnect_within_s: float = 5.0  # after a disconnect (a server restarting), this long
    channels: dict[int, Advertised] = field(default_factory=dict)
    received: list[Received] = field(default_factory=list)
    subprotocol: str | None = None
    server_info: dict[str, Any] | None = None
    subscribed: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None
    status_errors: list[str] = field(default_factory=list)  # the server's error statuses
    connections: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _subs: dict[int, str] = field(default_factory=dict)

    def start(self) -> None:
        self._thread = threading.Thread(
            target=self._run, name=f"fox-client-{self.port}", daemon=True
        )
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            assert not self._thread.is_alive(), "the client thread did not stop"

    def _connect(self) -> ClientConnection:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            if self.stall_after_subscribe:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            sock.settimeout(10.0)
            sock.connect(("127.0.0.1", self.port))
            return connect(
                f"ws://127.0.0.1:{self.port}",
                sock=sock,
                subprotocols=list(SUBPROTOCOLS),
                max_size=None,
                open_timeout=10.0,
                close_timeout=1.0,
                max_queue=4 if self.stall_after_subscribe else 1024,
            )
        except BaseException:
            sock.close()
            raise

    def _connect_retrying(self, within_s: float) -> ClientConnection:
        deadline = time.monotonic() + within_s
        while True:
            try:
                return self._connect()
            except OSError:
                if time.monotonic() >= deadline or self._stop.is_set():
                    raise
                time.sleep(0.2)

    def _wanted(self, topic: str) -> bool:
        return self.topics is None or topic in self.topics

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                first = self.connections == 0
                try:
                    ws = self._connect_retrying(
                        self.connect_within_s if first else self.reconnect_within_s
                    )
                except OSError:
                    if first:
                        raise  # never connected: the test's error
                    return  # gone for good (the server closed): a normal end
                with ws:
                    self.connections += 1
                    self._session(ws)
        except BaseException as e:  # reported to the test
            self.error = e

    def _session(self, ws: ClientConnection) -> None:
        """One connection: the channels and our subscription ids start afresh (what was received
        stays). Returns when stopped or when the server closed the connection."""
        self.subprotocol = ws.subprotocol
        self.channels.clear()
        self._subs.clear()
        by_channel: dict[int, int] = {}  # channel id -> our subscription id
        next_sub = 1
        while not self._stop.is_set():
            if self.stall_after_subscribe and self.subscribed.is_set():
                time.sleep(0.05)  # hung: reads nothing more until stopped
                continue
            try:
                msg = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(msg, str):
                doc = json.loads(msg)
                op = doc.get("op")
                if op == "serverInfo":
                    self.server_info = doc
                elif op == "advertise":
                    subs = []
                    for c in doc["channels"]:
                        a = Advertised(
                            c["id"], c["topic"], c["encoding"], c["schemaName"],
                            c.get("schemaEncoding", ""), _schema_bytes(c),
                        )  # fmt: skip
                        self.channels[a.id] = a
                        if self._wanted(a.topic):
                            self._subs[next_sub] = a.topic
                            by_channel[a.id] = next_sub
                            subs.append({"id": next_sub, "channelId": a.id})
                            next_sub += 1
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    got = set(self._subs.values())
                    if got and (self.topics is None or self.topics <= got):
                        self.subscribed.set()
                elif op == "unadvertise":
                    # the channel is gone (the spec: its subscription ends with it); a channel of
                    # the same topic comes with a new advertisement and a new id
                    for cid in doc["channelIds"]:
                        self.channels.pop(cid, None)
                        sub = by_channel.pop(cid, None)
                        if sub is not None:
                            del self._subs[sub]
                elif op == "status" and doc.get("level") == 2:  # 2: error
                    self.status_errors.append(str(doc.get("message")))
            elif msg[0] == 0x01:
                sub, t = struct.unpack_from("<IQ", msg, 1)
                self.received.append(Received(self._subs[sub], t, bytes(msg[13:])))


def _schema_bytes(c: dict[str, Any]) -> bytes:
    # binary schemas (protobuf descriptors) are base64 in the advertisement; text ones as they are
    if c.get("schemaEncoding") == "protobuf":
        return base64.b64decode(c["schema"])
    return str(c["schema"]).encode()
