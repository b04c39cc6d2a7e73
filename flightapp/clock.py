"""Injected time. Everything that needs "now" or "sleep" takes a Clock, so tests and the simulator
control time. Times are seconds on a monotonic axis (not wall-clock dates)."""

from __future__ import annotations

import asyncio
import time
from typing import Protocol, TypeVar

T = TypeVar("T")


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock's monotonic time axis."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait `seconds` of this clock's time."""
        ...

    async def sleep_until(self, t: float) -> None:
        """Wait until now() >= t (returns at once if already past)."""
        ...


class WallClock:
    """Real time (time.monotonic)."""

    speed = 1.0

    def now(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))

    async def sleep_until(self, t: float) -> None:
        await asyncio.sleep(max(0.0, t - self.now()))


class ScaledClock:
    """Simulated time running `speed` times faster than the wall clock (speed=1: real time).

    Every component of a faster-than-real-time SITL run must share one ScaledClock; clients with wall
    timers of their own (MAVSDK's C++ core) only work at speed 1.
    """

    def __init__(self, speed: float = 1.0, start: float = 0.0) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be > 0, got {speed}")
        self.speed = float(speed)
        self._t0_wall = time.monotonic()
        self._t0 = float(start)

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._t0_wall) * self.speed

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds) / self.speed)

    async def sleep_until(self, t: float) -> None:
        await asyncio.sleep(max(0.0, t - self.now()) / self.speed)


class ManualClock:
    """A clock that only moves when told to: for pure unit tests of timing logic (no event loop time).

    sleep()/sleep_until() advance the clock themselves, so a single coroutine under test runs through
    synthetic time instantly.
    """

    speed = float("inf")

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError("time does not go backwards")
        self._t += seconds

    async def sleep(self, seconds: float) -> None:
        self._t += max(0.0, seconds)
        await asyncio.sleep(0)

    async def sleep_until(self, t: float) -> None:
        self._t = max(self._t, t)
        await asyncio.sleep(0)


class ClockTimeout(Exception):
    """An awaited operation did not finish within its timeout on the injected clock."""


async def wait_for(clock: Clock, awaitable: asyncio.Future[T], seconds: float) -> T:
    """asyncio.wait_for, but the timeout runs on `clock` (simulated time in SITL runs).

    The awaited future is cancelled on timeout, as with asyncio.wait_for.
    """
    timer: asyncio.Future[None] = asyncio.ensure_future(clock.sleep(seconds))
    pending: set[asyncio.Future[object]] = {awaitable, timer}  # type: ignore[arg-type]
    try:
        done, _ = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
    finally:
        timer.cancel()
    if awaitable in done:
        return awaitable.result()
    awaitable.cancel()
    raise ClockTimeout(f"timed out after {seconds:g} s")
