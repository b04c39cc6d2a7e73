"""Polling helper for loopback protocol tests: wait until another task's state satisfies `pred`."""

from __future__ import annotations

import asyncio
from collections.abc import Callable


async def wait_for(pred: Callable[[], bool], within: float = 3.0, step: float = 0.01) -> None:
    async with asyncio.timeout(within):
        while not pred():  # noqa: ASYNC110 - the state belongs to sockets/tasks, not an Event
            await asyncio.sleep(step)
