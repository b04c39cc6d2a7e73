"""The flight's control socket: local IPC only (a Unix domain socket, no network port).

Protocol: JSON lines. The client's first line is ``{"hello": ROLE, "version": 1}`` with ROLE one of
``monitor`` (read-only: snapshots; the only command accepted is abort), ``operator`` (every operator
command) or ``abort`` (send abort and leave). The server then streams ``{"snapshot": {...}}`` lines at
`rate_hz` to monitors and operators, and answers each ``{"command": NAME}`` with ``{"ack": NAME,
"accepted": bool, "why": str}``. A client that reads too slowly misses snapshots (never a growing
buffer); abort always gets through. When the flight is over (the safe end done), each client gets
one last ``{"ended": {...}}`` line, the final snapshot (outcome, reason, final events, armed flags),
before the server closes its connection: what an observer shows last is the flight's end, never
the snapshot of 0.1 s before it.

The socket lives in a directory only its owner can enter ($XDG_RUNTIME_DIR/flightapp, else
/tmp/flightapp-UID, mode 0700), named after the mission and the process id.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightapp.clock import Clock
from flightapp.runtime.operator import Command, CommandInbox, OperatorCommand
from flightapp.runtime.snapshot import FlightSnapshot

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
MAX_LINE = 4096
_SLOW_CLIENT_BYTES = 256 * 1024
READONLY_COMMANDS = frozenset({Command.ABORT})


def socket_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR")
    d = Path(base) / "flightapp" if base else Path(f"/tmp/flightapp-{os.getuid()}")
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(d, 0o700)  # also when it existed with wider permissions
    return d


def default_socket_path(mission_name: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in mission_name)
    return socket_dir() / f"{safe}-{os.getpid()}.sock"


def running_flights() -> list[Path]:
    """The control sockets of flights running on this machine. A socket left behind by a flight
    that was killed (SIGKILL cannot clean up) names a process that is gone: removed, not listed."""
    live = []
    for path in sorted(socket_dir().glob("*.sock")):
        pid = _socket_pid(path)
        if pid is not None and not _alive(pid):
            path.unlink(missing_ok=True)
            continue
        live.append(path)
    return live


def _socket_pid(path: Path) -> int | None:
    tail = path.stem.rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


class ControlServer:
    def __init__(
        self,
        path: Path,
        snapshot: Callable[[], FlightSnapshot],
        inbox: CommandInbox,
        clock: Clock,
        rate_hz: float = 10.0,
    ) -> None:
        self.path = path
        self._snapshot = snapshot
        self._inbox = inbox
        self._clock = clock
        self._period = 1.0 / rate_hz
        self._server: asyncio.AbstractServer | None = None
        # each connection's handler and its writer: closed and awaited when the server stops
        self._handlers: dict[asyncio.Task[Any], asyncio.StreamWriter] = {}
        self.clients = 0
        self._writers: set[asyncio.StreamWriter] = set()  # the clients that get snapshots
        self._final: dict[str, Any] | None = None  # the "ended" message, once the flight is over

    async def finish(self, within_s: float = 1.0) -> None:
        """The flight is over: every client gets the final snapshot as {"ended": ...} and its
        connection closed; waits at most `within_s` (on the loop's time) for them to take it.
        A client that connects afterwards (the server is about to stop) gets it at once."""
        self._final = {"ended": self._snapshot().as_json()}
        writers = list(self._writers)
        for w in writers:
            # written at once (no await): close() below flushes it even if the drain times out
            _write_now(w, self._final)
        drains = [asyncio.ensure_future(_drained(w)) for w in writers]
        if drains:
            _, late = await asyncio.wait(drains, timeout=within_s)
            for d in late:
                d.cancel()
        for w in writers:
            w.close()

    async def serve(self) -> None:
        """Runs until cancelled; removes the socket file on the way out."""
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self._server = await asyncio.start_unix_server(
            self._client, path=str(self.path), limit=MAX_LINE
        )
        os.chmod(self.path, 0o600)
        try:
            await asyncio.Event().wait()
        finally:
            self._server.close()
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            await self._close_clients()

    async def _close_clients(self, within_s: float = 1.0) -> None:
        """Each handler must end by returning, not be cancelled when the loop shuts down: Python
        3.11's start_unix_server logs a cancelled handler as 'asyncio ERROR Exception in callback
        ... CancelledError' (fixed in 3.12). Closing its connection gives its reader EOF; it ends."""
        for w in self._handlers.values():
            w.close()
        if self._handlers:
            await asyncio.wait(list(self._handlers), timeout=within_s)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.clients += 1
        handler = asyncio.current_task()
        if handler is not None:
            self._handlers[handler] = writer
        try:
            hello = await _read_json(reader)
            role = hello.get("hello") if hello else None
            if role not in ("monitor", "operator", "abort"):
                await _write(writer, {"error": 'expected {"hello": monitor|operator|abort}'})
                return
            if role == "abort":
                await _write(writer, self._command("abort", "ipc abort", readonly=False))
                return
            if self._final is not None:  # the flight is over: its end, then nothing more
                await _write(writer, self._final)
                return
            self._writers.add(writer)
            pusher = asyncio.create_task(self._push(writer))
            try:
                while (msg := await _read_json(reader)) is not None:
                    name = msg.get("command")
                    if not isinstance(name, str):
                        await _write(writer, {"error": 'expected {"command": NAME}'})
                        continue
                    await _write(
                        writer, self._command(name, f"ipc {role}", readonly=role == "monitor")
                    )
            finally:
                self._writers.discard(writer)
                pusher.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await pusher
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            self.clients -= 1
            if handler is not None:
                self._handlers.pop(handler, None)
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()

    def _command(self, name: str, source: str, readonly: bool) -> dict[str, Any]:
        try:
            cmd = Command(name)
        except ValueError:
            return {
                "ack": name,
                "accepted": False,
                "why": f"unknown command (one of {', '.join(c.value for c in Command)})",
            }
        if readonly and cmd not in READONLY_COMMANDS:
            return {
                "ack": name,
                "accepted": False,
                "why": "read-only monitor: only abort is allowed",
            }
        ok = self._inbox.submit(OperatorCommand(cmd, source))
        return {"ack": name, "accepted": ok, "why": "" if ok else "command queue full"}

    async def _push(self, writer: asyncio.StreamWriter) -> None:
        while self._final is None:  # after the "ended" message, no older snapshot
            if writer.transport.get_write_buffer_size() < _SLOW_CLIENT_BYTES:
                await _write(writer, {"snapshot": self._snapshot().as_json()}, drain=False)
            await self._clock.sleep(self._period)


async def _read_json(reader: asyncio.StreamReader) -> dict[str, Any] | None:
    try:
        line = await reader.readline()
    except ValueError:  # longer than MAX_LINE
        return {}
    if not line:
        return None
    try:
        obj = json.loads(line)
    except ValueError:
        return {}
    return obj if isinstance(obj, dict) else {}


def _write_now(writer: asyncio.StreamWriter, obj: dict[str, Any]) -> None:
    writer.write((json.dumps(obj, allow_nan=False) + "\n").encode())


async def _write(writer: asyncio.StreamWriter, obj: dict[str, Any], drain: bool = True) -> None:
    _write_now(writer, obj)
    if drain:
        await writer.drain()


async def _drained(writer: asyncio.StreamWriter) -> None:
    with contextlib.suppress(ConnectionError):
        await writer.drain()


async def send_command(path: Path, command: str, role: str = "operator") -> dict[str, Any]:
    """Client side: connect, say hello, send one command, return the ack (bound the wait with
    asyncio.timeout around the call)."""
    reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 22)
    try:
        if command == "abort" and role == "abort":
            await _write(writer, {"hello": "abort", "version": PROTOCOL_VERSION})
        else:
            await _write(writer, {"hello": role, "version": PROTOCOL_VERSION})
            await _write(writer, {"command": command})
        while True:
            msg = await _read_json(reader)
            if msg is None:
                raise ConnectionError("the flight closed the connection")
            if "ack" in msg or "error" in msg:
                return msg
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError):
            await writer.wait_closed()
