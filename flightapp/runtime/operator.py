"""Operator commands: from the dashboard, from signals, from `flightapp abort` (local IPC)."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from enum import Enum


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
