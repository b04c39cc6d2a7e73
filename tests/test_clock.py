from __future__ import annotations

import asyncio
import time

import pytest

from flightapp.clock import ManualClock, ScaledClock


@pytest.mark.asyncio
async def test_scaled_clock_runs_faster_than_real_time() -> None:
    clock = ScaledClock(speed=20.0)
    t0_wall, t0 = time.monotonic(), clock.now()
    await clock.sleep(1.0)  # one simulated second
    wall, sim = time.monotonic() - t0_wall, clock.now() - t0
    assert sim >= 1.0
    assert wall < 0.5  # 1/20 s nominal; generous for a loaded machine


@pytest.mark.asyncio
async def test_manual_clock_advances_only_when_told() -> None:
    clock = ManualClock(start=5.0)
    assert clock.now() == 5.0
    await clock.sleep_until(7.5)
    assert clock.now() == 7.5
    await clock.sleep_until(1.0)  # never backwards
    assert clock.now() == 7.5
    with pytest.raises(ValueError, match="backwards"):
        clock.advance(-1.0)


def test_scaled_clock_rejects_non_positive_speed() -> None:
    with pytest.raises(ValueError, match="speed"):
        ScaledClock(speed=0.0)


def test_wall_clock_sleep_is_cancellable() -> None:
    async def main() -> None:
        task = asyncio.create_task(ScaledClock(1.0).sleep(100.0))
        await asyncio.sleep(0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(main())
