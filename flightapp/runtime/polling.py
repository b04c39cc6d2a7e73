"""Busy-polling around each expected mocap frame (`flightapp fly --busy-poll MS`).

Why: on a virtual machine (and on any host whose idle CPUs drop into deep sleep states), a thread
that slept in epoll_wait for a few milliseconds runs its next microseconds several times slower:
caches and TLBs were taken by whoever ran meanwhile, the vCPU was halted and has to be resumed.
Measured here (2026-12-18, 2 vCPUs, Firecracker): a sendto() after a 4 ms sleep took p50 23-44 us
against 9-24 us after spinning the same 4 ms; a small pure-Python loop 5.7-11 us against 2.0-5.1
us. A control cycle that starts right after a sleep pays that on every line. So, for a short
window around the moment the next frame is due, the event loop polls its sockets without
sleeping; the rest of the period it sleeps as usual.

Mechanism: `PollingSelector` is the event loop's selector (an epoll selector). The mocap receiver
tells it when the next frame is due (`expect`, from the frame it just read and the mocap rate);
from `lead_s` before that moment until the frame (or anything else) is ready, the loop's next timer
is due, or `lag_s` past the moment, `select` polls with a zero timeout instead of sleeping. Timers
are never delayed: a spin ends at the loop's next timer. A frame that does not come ends the spin
after `lag_s`, and with no new frame no spin starts again: mocap loss costs no CPU.

Cost: a core's time for (lead + up to 1 ms of epoll's millisecond rounding + the frame's jitter)
per frame, e.g. about a quarter of one core at 250 Hz with the 0.5 ms default lead. Real time only:
a lockstep loop has no wall-clock moment to spin towards.
"""

from __future__ import annotations

import math
import selectors
import time
from collections.abc import Callable

DEFAULT_LEAD_S = 0.5e-3  # spin from this long before the next frame is due
DEFAULT_LAG_S = 1.0e-3  # ... until this long after it, at most (a late or lost frame)


class PollingSelector(selectors.EpollSelector):
    """An epoll selector that polls instead of sleeping around an expected event (module doc)."""

    def __init__(
        self,
        lead_s: float = DEFAULT_LEAD_S,
        lag_s: float = DEFAULT_LAG_S,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (lead_s > 0.0 and lag_s >= 0.0):
            raise ValueError(f"busy-poll window: lead {lead_s} s must be > 0, lag {lag_s} s >= 0")
        super().__init__()
        self._now = now  # the event loop's clock (asyncio's loop.time() is time.monotonic())
        self.lead_s = lead_s
        self.lag_s = lag_s
        self._expect: float | None = None  # time.monotonic() when the next frame is due
        self.polls = 0  # select calls that polled rather than slept
        self.polled_s = 0.0  # time spent polling in them [s]

    def expect(self, t_monotonic: float) -> None:
        """The next frame is due at `t_monotonic` (time.monotonic(), the event loop's clock)."""
        self._expect = t_monotonic

    def _poll(self, timeout: float | None) -> list[tuple[selectors.SelectorKey, int]]:
        """epoll itself (the tests watch what it is asked)."""
        return super().select(timeout)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        due = self._expect
        if due is None:
            return self._poll(timeout)
        clock = self._now
        now = clock()
        stop = due + self.lag_s
        if now >= stop:  # the frame did not come in its window: sleep until told again
            self._expect = None
            return self._poll(timeout)
        deadline = math.inf if timeout is None else now + max(timeout, 0.0)
        start = due - self.lead_s
        if now < start:
            # epoll sleeps in whole milliseconds, rounded up: round down instead, so that the
            # spin starts no later than `start`
            nap = math.floor((min(start, deadline) - now) * 1e3) * 1e-3
            if nap > 0.0:
                ready = self._poll(nap)
                if ready or clock() >= deadline:
                    return ready
        end = min(deadline, stop)
        t0 = clock()
        poll = self._poll
        ready = poll(0)
        while not ready and clock() < end:
            ready = poll(0)
        self.polls += 1
        self.polled_s += clock() - t0
        return ready
