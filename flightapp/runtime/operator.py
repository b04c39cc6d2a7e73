"""Operator commands: from the dashboard, from signals, from `flightapp abort` (local IPC); the
headless take-off question on the terminal."""

from __future__ import annotations

import asyncio
import os
import sys
from dataclasses import dataclass
from enum import Enum
from typing import Any, TextIO


class Command(Enum):
    CONFIRM = "confirm"  # the operator's go for take-off (second step of the two-step arm)
    HOLD = "hold"  # freeze the plan: hover, keep the bar
    RESUME = "resume"
    LAND = "land"  # controlled landing: lower the bar, then the vehicles
    ABORT = "abort"  # hand over to the autopilots' own landing, now
    KILL = "kill"  # disarm in the air: only on the operator's explicit request


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    command: Command
    source: str  # "signal", "dashboard", "ipc", "cli", "test"


class CommandInbox:
    """Bounded: an operator cannot flood the runtime; ABORT always gets through (it is sticky)."""

    def __init__(self, maxsize: int = 32) -> None:
        self._q: asyncio.Queue[OperatorCommand] = asyncio.Queue(maxsize)
        self.abort_requested: OperatorCommand | None = None

    def submit(self, cmd: OperatorCommand) -> bool:
        if cmd.command is Command.ABORT and self.abort_requested is None:
            self.abort_requested = cmd
        try:
            self._q.put_nowait(cmd)
        except asyncio.QueueFull:
            return cmd.command is Command.ABORT  # recorded as sticky above
        return True

    async def get(self) -> OperatorCommand:
        return await self._q.get()


async def prompt_line(
    prompt: str, stop: asyncio.Event, fd: int | None = None, out: TextIO | None = None
) -> str | None:
    """Ask on the terminal: the answer's line, "" at the end of input, None when `stop` is set
    first (Ctrl-C is an abort). stdin is read on the event loop when it has a line (add_reader),
    not by a thread blocked in input(): such a thread outlives an abort, and the loop's shutdown
    joins it, so the process would wait for Enter after the operator's Ctrl-C."""
    fd = sys.stdin.fileno() if fd is None else fd
    out = sys.stdout if out is None else out
    out.write(prompt)
    out.flush()
    loop = asyncio.get_running_loop()
    answer: asyncio.Future[str] = loop.create_future()
    buf = bytearray()

    def readable() -> None:
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            chunk = b""
        buf.extend(chunk)
        if (not chunk or b"\n" in buf) and not answer.done():
            answer.set_result(bytes(buf).split(b"\n", 1)[0].decode(errors="replace"))

    try:
        loop.add_reader(fd, readable)
    except (PermissionError, ValueError, OSError):  # a regular file: it never blocks
        while not answer.done():
            readable()
        return answer.result()
    stopped = asyncio.ensure_future(stop.wait())
    waiting: set[asyncio.Future[Any]] = {answer, stopped}
    try:
        await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
    finally:
        loop.remove_reader(fd)
        stopped.cancel()
    if answer.done():
        return answer.result()
    out.write("\n")  # the prompt's line ends; what follows is the abort's
    out.flush()
    return None
