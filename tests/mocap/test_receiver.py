"""The runtime's mocap receiver over real UDP on loopback."""

from __future__ import annotations

import asyncio
import socket

import pytest

from flightapp.clock import WallClock
from flightapp.mocap.receiver import BodyMap, MocapReceiver
from flightapp.mocap.wire import RigidBodyPose, encode_frame, make_frame

BODIES = BodyMap("bar", ("astec", "tarot"))


def _frame(k: int, valid_tarot: bool = True) -> bytes:
    bodies = [
        RigidBodyPose(1, "bar", (0.1 * k, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0)),
        RigidBodyPose(2, "astec", (1.0, 0.0, 1.8), (1.0, 0.0, 0.0, 0.0)),
        RigidBodyPose(3, "tarot", (-1.0, 0.0, 1.6), (1.0, 0.0, 0.0, 0.0), valid_tarot),
    ]
    return encode_frame(make_frame(k, 1000 * k, bodies, latency_us=2500))


async def _open(rx: MocapReceiver) -> tuple[socket.socket, tuple[str, int]]:
    port = await rx.open("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return tx, ("127.0.0.1", port)


async def _settle() -> None:
    for _ in range(20):
        await asyncio.sleep(0.005)


@pytest.mark.asyncio
async def test_newest_frame_wins_and_skips_are_counted() -> None:
    rx = MocapReceiver(BODIES, WallClock())
    tx, addr = await _open(rx)
    try:
        for k in range(1, 11):
            tx.sendto(_frame(k), addr)
        await _settle()
        obs = await asyncio.wait_for(rx.slot.take_newer(), 1.0)
        assert obs.frame_number == 10
        assert obs.bar is not None
        assert obs.bar.position[0] == pytest.approx(1.0)
        assert obs.latency == pytest.approx(0.0025)
        assert rx.counters.accepted == 10
        assert rx.counters.skipped == 9
        # nothing newer yet: take_newer waits
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(rx.slot.take_newer(), 0.05)
    finally:
        tx.close()
        rx.close()


@pytest.mark.asyncio
async def test_stale_malformed_and_foreign_datagrams_are_dropped_and_counted() -> None:
    rx = MocapReceiver(BODIES, WallClock(), allow_from=frozenset({"127.0.0.1"}))
    tx, addr = await _open(rx)
    try:
        tx.sendto(_frame(5), addr)
        tx.sendto(_frame(4), addr)  # older: dropped
        tx.sendto(b"\x00" * 40, addr)  # garbage
        tx.sendto(_frame(6)[:-7], addr)  # truncated
        await _settle()
        assert rx.counters.accepted == 1
        assert rx.counters.stale == 1
        assert sum(rx.counters.rejected.values()) == 2
        obs = rx.slot.peek()
        assert obs is not None
        assert obs.frame_number == 5
    finally:
        tx.close()
        rx.close()
    rx2 = MocapReceiver(BODIES, WallClock(), allow_from=frozenset({"10.1.2.3"}))
    tx2, addr2 = await _open(rx2)
    try:
        tx2.sendto(_frame(1), addr2)
        await _settle()
        assert rx2.counters.foreign == 1
        assert rx2.slot.peek() is None
    finally:
        tx2.close()
        rx2.close()


@pytest.mark.asyncio
async def test_an_invalid_body_is_reported_missing() -> None:
    rx = MocapReceiver(BODIES, WallClock())
    tx, addr = await _open(rx)
    try:
        tx.sendto(_frame(1, valid_tarot=False), addr)
        obs = await asyncio.wait_for(rx.slot.take_newer(), 1.0)
        assert obs.vehicles[0] is not None
        assert obs.vehicles[1] is None
    finally:
        tx.close()
        rx.close()


@pytest.mark.asyncio
async def test_a_backlog_in_the_kernel_is_drained_and_the_newest_frame_wins() -> None:
    """Frames queued while the loop was busy: one wake-up reads them all and the consumer gets the
    newest (asyncio's datagram transport hands them over one per loop iteration, oldest first: at
    1000 Hz the control loop then ran 115 ms behind on stale frames)."""
    rx = MocapReceiver(BODIES, WallClock())
    tx, addr = await _open(rx)
    try:
        for k in range(1, 61):  # sent while the loop is not running: all queue in the kernel
            tx.sendto(_frame(k), addr)
        obs = await asyncio.wait_for(rx.slot.take_newer(), 1.0)
        assert obs.frame_number == 60
        assert rx.counters.accepted == 60
        assert rx.counters.skipped == 59  # replaced before the consumer took them
        # and the consumer woke once, not 60 times: nothing newer is pending now
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(rx.slot.take_newer(), 0.05)
    finally:
        tx.close()
        rx.close()


def test_a_subscriber_sees_every_accepted_frame_beside_on_frame_until_it_unsubscribes() -> None:
    from flightapp.mocap.wire import decode_frame

    hooked: list[int] = []
    rx = MocapReceiver(BODIES, WallClock(), on_frame=lambda f: hooked.append(f.frame_number))
    seen: list[int] = []
    unsubscribe = rx.subscribe(lambda f: seen.append(f.frame_number))
    for k in (1, 2, 3):
        frame = decode_frame(_frame(k))
        assert frame is not None
        assert rx.accept(frame)
    unsubscribe()
    frame = decode_frame(_frame(4))
    assert frame is not None
    assert rx.accept(frame)
    assert seen == [1, 2, 3]
    assert hooked == [1, 2, 3, 4]  # nobody's hook was replaced


def test_dropouts_count_frames_without_a_body_and_a_split_frame_once() -> None:
    from flightapp.mocap.wire import MocapFrame

    rx = MocapReceiver(BODIES, WallClock())
    pose = (1.0, 0.0, 0.0, 0.0)
    bar = RigidBodyPose(1, "bar", (0.0, 0.0, 0.4), pose)
    astec = RigidBodyPose(2, "astec", (1.0, 0.0, 1.8), pose)
    tarot_lost = RigidBodyPose(3, "tarot", (0.0, 0.0, 0.0), pose, False)
    assert rx.accept(MocapFrame(0, 0, 0, (bar, astec, tarot_lost)))
    # a Vicon frame split over two datagrams: astec and tarot missing until the second part
    assert rx.accept(MocapFrame(1, 0, 0, (bar,)), partial=True)
    assert rx.accept(MocapFrame(1, 0, 0, (astec,)), partial=True)
    s = rx.summary({"bar": {"jump": 2, "reacquired": 1}, "astec": {}, "tarot": {}})
    assert s.dropouts == {"bar": 0, "astec": 0, "tarot": 2}
    assert s.frames_accepted == 2
    assert s.gate_rejected == {"bar": 2, "astec": 0, "tarot": 0}
    assert s.as_json()["system"] == "sim"
