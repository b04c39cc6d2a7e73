"""Lockstep time: virtual time only advances when the loop is idle, paced to speed x real time."""

from __future__ import annotations

import asyncio
import math
import socket
import time

from flightapp.sim.lockstep import LockstepEventLoop, LoopClock


def _run(coro_fn, speed: float = math.inf):  # type: ignore[no-untyped-def]
    with asyncio.Runner(loop_factory=lambda: LockstepEventLoop(speed)) as r:
        return r.run(coro_fn())


def test_a_long_sleep_takes_no_wall_time() -> None:
    async def main() -> float:
        clock = LoopClock()
        t0 = clock.now()
        await clock.sleep(3600.0)
        return clock.now() - t0

    w0 = time.monotonic()
    dt = _run(main)
    assert dt >= 3600.0
    assert time.monotonic() - w0 < 1.0


def test_pacing_keeps_to_the_speed() -> None:
    async def main() -> None:
        for _ in range(10):
            await asyncio.sleep(0.05)

    w0 = time.monotonic()
    _run(main, speed=5.0)  # 0.5 virtual seconds at 5x: about 0.1 s of wall time
    assert time.monotonic() - w0 >= 0.09


def test_busy_work_stops_virtual_time() -> None:
    """CPU work between awaits costs no virtual time: deadlines cannot be missed by host load."""

    async def main() -> float:
        clock = LoopClock()
        t0 = clock.now()
        x = 0.0
        for k in range(200_000):
            x += math.sin(k)
        return clock.now() - t0

    assert _run(main) == 0.0


def test_udp_between_tasks_is_delivered_before_time_jumps() -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        got: list[float] = []

        class P(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: object) -> None:
                got.append(loop.time())

        transport, _ = await loop.create_datagram_endpoint(P, local_addr=("127.0.0.1", 0))
        port = transport.get_extra_info("sockname")[1]
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = []
        for _ in range(50):
            sent.append(loop.time())
            tx.sendto(b"x", ("127.0.0.1", port))
            await asyncio.sleep(0.01)
        tx.close()
        transport.close()
        return [g - s for g, s in zip(got, sent, strict=True)]

    delays = _run(main)
    assert len(delays) == 50
    assert max(delays) == 0.0  # received in the same virtual instant it was sent
