"""The SITL mocap emitter over real UDP on 127.0.0.1 (port 0): rate, noise, dropouts, faults,
latency, and the y-up/mm convention through the decoder."""

from __future__ import annotations

import asyncio
import math
import socket
from typing import Protocol

import numpy as np
import pytest

from flightapp.clock import Clock, ManualClock
from flightapp.mocap.wire import LengthUnit, MocapFrame, UpAxis, WireConvention, decode_frame
from flightapp.sim.lockstep import LoopClock
from flightapp.sim.mocap_emitter import EmitterConfig, MocapEmitter
from flightapp.sim.physics import BodyPose


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, clock: Clock) -> None:
        self.frames: list[MocapFrame] = []
        self.arrivals: list[float] = []
        self._clock = clock

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        self.frames.append(decode_frame(data))
        self.arrivals.append(self._clock.now())


async def _receiver(
    clock: Clock,
) -> tuple[asyncio.DatagramTransport, _Receiver, int]:
    loop = asyncio.get_running_loop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    transport, proto = await loop.create_datagram_endpoint(lambda: _Receiver(clock), sock=sock)
    return transport, proto, sock.getsockname()[1]


class _HasNow(Protocol):
    def now(self) -> float: ...


class _Source:
    """Moving bodies as functions of the clock's time (stand-in for World.body_poses)."""

    def __init__(self, clock: _HasNow) -> None:
        self.clock = clock

    def __call__(self) -> tuple[BodyPose, ...]:
        t = self.clock.now()
        c, s = math.cos(0.2), math.sin(0.2)
        return (
            BodyPose("bar", (t, 2.0, 3.0), (c, 0.0, 0.0, s)),
            BodyPose("vehicle1", (1.0, -t, 0.5), (1.0, 0.0, 0.0, 0.0)),
            BodyPose("vehicle2", (0.0, 0.0, 1.0 + t), (c, s, 0.0, 0.0)),
        )


async def _run(
    cfg: EmitterConfig, duration: float, clock: Clock
) -> tuple[_Receiver, MocapEmitter, _Source]:
    transport, rx, port = await _receiver(clock)
    src = _Source(clock)
    em = MocapEmitter(src, ("127.0.0.1", port), clock, cfg)
    try:
        await em.run(duration)
        await asyncio.sleep(0.05)  # let the last datagrams arrive
    finally:
        transport.close()
    return rx, em, src


@pytest.mark.sitl
@pytest.mark.lockstep
@pytest.mark.asyncio
@pytest.mark.parametrize("rate", [100.0, 500.0])
async def test_rate_on_the_loop_clock(rate: float) -> None:
    """Rate and spacing over real UDP on the loop's own clock. Lockstep time: the wall clock of
    this shared VM stalls for 100-200 ms at times, which made a +-10% wall-time window flaky."""
    clock = LoopClock()
    rx, em, _ = await _run(EmitterConfig(rate_hz=rate), 0.5, clock)
    n = len(rx.frames)
    assert n == em.stats.sent == round(0.5 * rate)
    ts = np.diff([f.timestamp_us for f in rx.frames])
    assert np.all(ts == round(1e6 / rate))
    arrivals = np.diff(rx.arrivals)
    np.testing.assert_allclose(arrivals, 1.0 / rate, rtol=1e-6)  # each frame arrives on its tick
    assert [b.name for b in rx.frames[0].bodies] == ["bar", "vehicle1", "vehicle2"]
    assert [b.id for b in rx.frames[0].bodies] == [1, 2, 3]


@pytest.mark.sitl
@pytest.mark.asyncio
async def test_noise_statistics_and_determinism() -> None:
    cfg = EmitterConfig(
        rate_hz=500, position_noise_std_m=0.01, orientation_noise_std_rad=0.02, seed=5
    )
    clock = ManualClock()
    rx, _, _ = await _run(cfg, 4.0, clock)
    assert len(rx.frames) == 2000
    err = np.array(
        [[f.bodies[1].position[0] - 1.0, f.bodies[1].position[2] - 0.5] for f in rx.frames]
    )
    assert abs(err.mean()) < 4 * 0.01 / math.sqrt(err.size)
    assert err.std() == pytest.approx(0.01, rel=0.05)
    # orientation: body 2 is the identity, its noisy quaternion's angle ~ chi(3) * sigma
    ang = np.array([2 * math.acos(min(1.0, abs(f.bodies[1].quaternion[0]))) for f in rx.frames])
    rms = math.sqrt(float(np.mean(ang**2)))
    assert rms == pytest.approx(0.02 * math.sqrt(3), rel=0.05)
    rx2, _, _ = await _run(cfg, 0.2, ManualClock())
    assert rx2.frames[:50] == rx.frames[:50]


@pytest.mark.sitl
@pytest.mark.asyncio
async def test_dropouts() -> None:
    cfg = EmitterConfig(rate_hz=500, dropout_prob=0.2, seed=3)
    rx, em, _ = await _run(cfg, 4.0, ManualClock())
    st = em.stats
    assert st.captured == 2000
    assert st.sent + st.dropped == 2000
    assert len(rx.frames) == st.sent
    assert st.dropped == pytest.approx(400, abs=4 * math.sqrt(2000 * 0.2 * 0.8))
    nums = [f.frame_number for f in rx.frames]
    assert nums == sorted(nums)
    assert nums[-1] - nums[0] + 1 - len(nums) == st.dropped - nums[0] - (1999 - nums[-1])


@pytest.mark.sitl
@pytest.mark.asyncio
async def test_y_up_mm_round_trip_through_the_decoder() -> None:
    clock = ManualClock()
    conv = WireConvention(UpAxis.Y, LengthUnit.MM)
    rx, _, src = await _run(EmitterConfig(rate_hz=100, convention=conv), 0.5, clock)
    assert len(rx.frames) == 50
    for f in rx.frames:
        assert f.convention == conv
        truth = src.__class__(_Frozen(f.timestamp_s))()
        for b, tb in zip(f.bodies, truth, strict=True):
            np.testing.assert_allclose(b.position, tb.position, atol=1e-9)
            np.testing.assert_allclose(b.quaternion, tb.quaternion, atol=1e-12)


class _Frozen:
    def __init__(self, t: float) -> None:
        self.t = t

    def now(self) -> float:
        return self.t


@pytest.mark.sitl
@pytest.mark.asyncio
async def test_latency_jitter_and_body_faults() -> None:
    clock = ManualClock()
    transport, rx, port = await _receiver(clock)
    src = _Source(clock)
    em = MocapEmitter(src, ("127.0.0.1", port), clock, EmitterConfig(rate_hz=100, latency_s=0.03))
    try:
        await em.run(0.5)
        em.drop_body(1)
        em.freeze_body(2)
        em.delay_body(3, 0.1)
        await em.run(0.5)
        em.clear_faults()
        await em.run(0.2)
        await asyncio.sleep(0.05)
    finally:
        transport.close()
    first = rx.frames[:50]
    assert [f.latency_us for f in first] == [30_000] * 50, [f.latency_us for f in first]
    lat = np.array(rx.arrivals[:50]) - np.array([f.timestamp_s for f in first])
    # never before capture + latency (ManualClock: the receiver's read may run a tick later)
    assert np.all(lat >= 0.03 - 1e-9)
    assert np.all(lat <= 0.03 + 0.025)
    faulted = rx.frames[50:100]
    assert all(not f.bodies[0].valid for f in faulted)
    frozen = {f.bodies[1].position for f in faulted}
    assert len(frozen) == 1
    for f in faulted[15:]:  # history covers the delay after 0.1 s
        t_past = f.timestamp_s - 0.1
        np.testing.assert_allclose(f.bodies[2].position, (0.0, 0.0, 1.0 + t_past), atol=1e-9)
    after = rx.frames[100:]
    assert all(f.bodies[0].valid for f in after)
    assert after[-1].bodies[1].position[1] == pytest.approx(-after[-1].timestamp_s)


def test_config_bounds() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        EmitterConfig(rate_hz=1000)
    with pytest.raises(ValueError, match="dropout"):
        EmitterConfig(dropout_prob=1.5)
