"""Where the dashboard's snapshots come from and its commands go.

`SocketSource` is a client of the flight's control socket (flightapp.runtime.ipc): one connection,
hello with the role (operator or monitor), snapshots streamed by the flight, commands answered by
acks on the same connection (in order: the server answers one command at a time per client).
The flight's last message is {"ended": snapshot}: its final state, then the socket closes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from flightapp.runtime.snapshot import FlightSnapshot, snapshot_from_json

# what the status line says when the flight closed the socket, after its final state or without it
ENDED_TEXT = "the flight is over and closed its control socket; q closes the dashboard"
LOST_TEXT = "the flight closed the control socket without its final state"

SnapshotSink = Callable[[FlightSnapshot], None]
StatusSink = Callable[[str], None]


class SnapshotSource(Protocol):
    role: str  # "operator", "monitor" or "replay"

    async def run(self, sink: SnapshotSink, status: StatusSink) -> None:
        """Deliver snapshots to `sink` until the source ends (the flight closed the socket)."""
        ...

    async def command(self, name: str) -> dict[str, Any]:
        """Send one command; the flight's ack {"ack", "accepted", "why"}."""
        ...


class SocketSource:
    def __init__(
        self,
        path: Path,
        role: str = "monitor",
        connect_timeout_s: float = 30.0,
        ack_timeout_s: float = 5.0,
    ) -> None:
        if role not in ("operator", "monitor"):
            raise ValueError(f"role must be operator or monitor, got {role!r}")
        self.path = path
        self.role = role
        self.connect_timeout_s = connect_timeout_s
        self.ack_timeout_s = ack_timeout_s
        self._writer: asyncio.StreamWriter | None = None
        self._pending: deque[asyncio.Future[dict[str, Any]]] = deque()
        self.connected = False

    async def _connect(
        self, status: StatusSink
    ) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.connect_timeout_s
        said = False
        while True:
            try:
                return await asyncio.open_unix_connection(str(self.path), limit=1 << 22)
            except (FileNotFoundError, ConnectionRefusedError):
                if loop.time() >= deadline:
                    raise
                if not said:
                    status(f"waiting for the flight's control socket {self.path}")
                    said = True
                await asyncio.sleep(0.1)

    async def run(self, sink: SnapshotSink, status: StatusSink) -> None:
        try:
            reader, writer = await self._connect(status)
        except OSError as e:
            status(f"cannot connect to {self.path}: {e}")
            return
        self._writer = writer
        try:
            writer.write((json.dumps({"hello": self.role, "version": 1}) + "\n").encode())
            await writer.drain()
            self.connected = True
            status(f"connected to {self.path} as {self.role}")
            ended = False
            while line := await reader.readline():
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if "snapshot" in msg:
                    sink(snapshot_from_json(msg["snapshot"]))
                elif "ended" in msg:
                    sink(snapshot_from_json(msg["ended"]))
                    ended = True
                elif ("ack" in msg or "error" in msg) and self._pending:
                    fut = self._pending.popleft()
                    if not fut.done():
                        fut.set_result(msg)
            status(ENDED_TEXT if ended else LOST_TEXT)
        except (ConnectionError, asyncio.IncompleteReadError) as e:
            status(f"connection to the flight lost: {e}")
        finally:
            self.connected = False
            self._writer = None
            for fut in self._pending:
                if not fut.done():
                    fut.set_result({"accepted": False, "why": "connection closed"})
            self._pending.clear()
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()

    async def command(self, name: str) -> dict[str, Any]:
        writer = self._writer
        if writer is None or not self.connected:
            return {"ack": name, "accepted": False, "why": "not connected to the flight"}
        fut: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._pending.append(fut)
        try:
            writer.write((json.dumps({"command": name}) + "\n").encode())
            await writer.drain()
            async with asyncio.timeout(self.ack_timeout_s):
                return await fut
        except (ConnectionError, TimeoutError) as e:
            return {"ack": name, "accepted": False, "why": f"no answer from the flight ({e!r})"}
