"""The busy-polling selector (runtime/polling.py) on a synthetic clock: when it sleeps, for how
long, when it polls, and that nothing it does delays the loop's timers or a ready socket. The
epoll underneath is real (a socket pair); only the clock is scripted."""

from __future__ import annotations

import asyncio
import selectors
import socket
from collections.abc import Iterator

import pytest

from flightapp.runtime.polling import PollingSelector


class FakeTime:
    """Each reading advances the clock by `step` (a poll costs time), plus what a sleep took."""

    def __init__(self, step: float = 50e-6) -> None:
        self.t = 100.0
        self.step = step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


class Spy(PollingSelector):
    """Records every epoll call's timeout; a sleep advances the fake clock by its timeout."""

    def __init__(self, clock: FakeTime, lead_s: float = 1e-3, lag_s: float = 1e-3) -> None:
        super().__init__(lead_s, lag_s, now=clock)
        self.clock = clock
        self.timeouts: list[float | None] = []

    def _poll(self, timeout: float | None) -> list[tuple[selectors.SelectorKey, int]]:
        self.timeouts.append(timeout)
        ready = super()._poll(0)  # never really sleep in a test
        if not ready and timeout:
            self.clock.t += timeout
        return ready


@pytest.fixture
def pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    a.setblocking(False)
    b.setblocking(False)
    yield a, b
    a.close()
    b.close()


def test_without_an_expected_frame_it_is_epoll(pair: tuple[socket.socket, socket.socket]) -> None:
    clock = FakeTime()
    sel = Spy(clock)
    sel.register(pair[0], selectors.EVENT_READ)
    assert sel.select(0.004) == []
    assert sel.timeouts == [0.004]
    assert sel.polls == 0


def test_it_naps_whole_milliseconds_then_polls_until_the_frame(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    clock = FakeTime()
    sel = Spy(clock, lead_s=1e-3, lag_s=1e-3)
    sel.register(pair[0], selectors.EVENT_READ)
    sel.expect(clock.t + 3.7e-3)  # the frame due in 3.7 ms: spin from 2.7 ms on
    ready = sel.select(0.010)  # the loop's next timer in 10 ms
    # the nap: 2.7 ms rounded down to 2 ms (epoll would round up), so polling starts in time
    assert sel.timeouts[0] == pytest.approx(2e-3)
    assert all(t == 0 for t in sel.timeouts[1:])
    assert ready == []  # nothing came: the spin ended at the window's end, not the timer's
    assert clock.t == pytest.approx(100.0 + 3.7e-3 + 1e-3, abs=1e-4)
    assert sel.polls == 1
    # the frame did not come in its window: the next select sleeps again, all of its timeout
    sel.timeouts.clear()
    sel.select(0.004)
    assert sel.timeouts == [0.004]


def test_a_ready_socket_ends_the_spin_at_once(pair: tuple[socket.socket, socket.socket]) -> None:
    clock = FakeTime()
    sel = Spy(clock)
    key = sel.register(pair[0], selectors.EVENT_READ)
    sel.expect(clock.t + 0.5e-3)  # inside the lead: no nap
    pair[1].send(b"frame")
    ready = sel.select(0.010)
    assert [k for k, _ in ready] == [key]
    assert sel.timeouts == [0]
    assert sel.polls == 1


def test_the_loops_next_timer_ends_the_spin(pair: tuple[socket.socket, socket.socket]) -> None:
    clock = FakeTime()
    sel = Spy(clock)
    sel.register(pair[0], selectors.EVENT_READ)
    t0 = clock.t
    sel.expect(t0 + 0.5e-3)
    assert sel.select(0.2e-3) == []  # a timer due in 0.2 ms: the spin stops there
    assert clock.t - t0 < 0.5e-3
    assert sel.polls == 1


def test_a_timer_before_the_window_is_served_by_the_nap(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    clock = FakeTime()
    sel = Spy(clock)
    sel.register(pair[0], selectors.EVENT_READ)
    sel.expect(clock.t + 5e-3)
    assert sel.select(1e-3) == []  # the loop's timer in 1 ms, the window opens at 4 ms
    assert sel.timeouts == [pytest.approx(1e-3)]
    assert sel.polls == 0


def test_a_bad_window_is_refused() -> None:
    with pytest.raises(ValueError, match="lead"):
        PollingSelector(0.0)
    with pytest.raises(ValueError, match="lag"):
        PollingSelector(1e-3, -1.0)


def test_an_event_loop_runs_on_it() -> None:
    """asyncio's selector loop on the real clock: callbacks, timers and sockets as usual."""
    sel = PollingSelector(0.5e-3)
    loop = asyncio.SelectorEventLoop(sel)
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    a.setblocking(False)
    try:
        got: list[bytes] = []

        async def main() -> None:
            done = asyncio.get_running_loop().create_future()

            def readable() -> None:
                got.append(a.recv(100))
                if len(got) == 5:
                    done.set_result(None)

            loop.add_reader(a.fileno(), readable)
            for k in range(5):
                sel.expect(loop.time() + 2e-3)
                await asyncio.sleep(2e-3)
                b.send(b"%d" % k)
            await asyncio.wait_for(done, 2.0)
            loop.remove_reader(a.fileno())

        loop.run_until_complete(main())
        assert got == [b"0", b"1", b"2", b"3", b"4"]
        assert sel.polls >= 1
    finally:
        loop.close()
        a.close()
        b.close()
