"""Lockstep time for SITL: an asyncio event loop whose clock is virtual.

The loop's time() is a virtual clock. When nothing is ready to run and no socket has data, the loop
does not sleep: it jumps the virtual clock to the next scheduled timer (as PX4's lockstep SITL
advances only when every component is done). Load on the host therefore slows a simulated flight
down instead of making it miss deadlines, and a run is repeatable.

Pacing: with speed K the virtual clock never runs ahead of K x the wall clock (K = inf: as fast as
possible). Loopback UDP between tasks of this process is delivered synchronously by the kernel, so a
datagram sent before a jump is seen before the jump.

Limits: threads (asyncio.to_thread, MAVSDK's C++ core) keep wall time, so virtual time can pass
while a thread works; the MAVSDK backend is therefore refused in lockstep, and nothing on the
control path runs in a thread.
"""

from __future__ import annotations

import asyncio
import math
import selectors
import time
from typing import Any


class _LockstepSelector(selectors.BaseSelector):
    def __init__(self, loop_time: VirtualTime) -> None:
        self._sel = selectors.DefaultSelector()
        self._vt = loop_time

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._sel.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._sel.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._sel.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is None:
            return self._sel.select(None)  # nothing scheduled: wait for I/O in real time
        ready = self._sel.select(0)
        if ready or timeout <= 0:
            return ready
        self._vt.advance(timeout)
        return self._sel.select(0)

    def close(self) -> None:
        self._sel.close()

    def get_map(self) -> Any:
        return self._sel.get_map()

    def get_key(self, fileobj: Any) -> selectors.SelectorKey:
        return self._sel.get_key(fileobj)


class VirtualTime:
    def __init__(self, speed: float) -> None:
        if not speed > 0:
            raise ValueError(f"lockstep speed must be > 0, got {speed}")
        self.now = 0.0
        self.speed = speed
        self._wall0 = time.monotonic()
        self.jumps = 0

    def advance(self, dt: float) -> None:
        self.now += dt
        self.jumps += 1
        if math.isfinite(self.speed):
            ahead = self.now / self.speed - (time.monotonic() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)  # pacing: never faster than speed x real time


class LockstepEventLoop(asyncio.SelectorEventLoop):
    def __init__(self, speed: float = math.inf) -> None:
        self.virtual = VirtualTime(speed)
        super().__init__(selector=_LockstepSelector(self.virtual))

    def time(self) -> float:
        return self.virtual.now


class LoopClock:
    """The Clock of whatever loop runs: virtual in a LockstepEventLoop, monotonic otherwise."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = speed

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))

    async def sleep_until(self, t: float) -> None:
        await asyncio.sleep(max(0.0, t - self.now()))
