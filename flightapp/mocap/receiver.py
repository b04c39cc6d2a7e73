"""Mocap input for the flight runtime: UDP datagrams -> decoded frames -> the newest one.

Delivery guarantee: *newest wins*. The receiver keeps exactly one frame, the newest by frame number;
a consumer that falls behind skips frames (counted) and always gets the latest. Nothing queues, so
latency cannot grow. Datagrams from addresses outside the allowlist, undecodable ones and frames
older than the one held are dropped and counted by reason.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightapp.clock import Clock
from flightapp.flight.estimator import Pose
from flightapp.mocap.wire import MocapDecodeError, MocapFrame, decode_frame

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BodyMap:
    """Which rigid body is which, by name as the mocap system streams it."""

    bar: str
    vehicles: tuple[str, str]


@dataclass(frozen=True, slots=True)
class MocapObservation:
    """One frame, mapped to the bar and the vehicles; poses in the world frame (ENU, m)."""

    seq: int  # receiver's own count of accepted frames
    frame_number: int
    t_arrival: float  # on the injected clock
    t_source: float  # the source's capture time [s], its own clock
    latency: float  # the source's declared latency [s]
    bar: Pose | None
    vehicles: tuple[Pose | None, Pose | None]


@dataclass(slots=True)
class ReceiverCounters:
    datagrams: int = 0
    accepted: int = 0
    skipped: int = 0  # accepted frames the consumer never took (it was slower than the stream)
    foreign: int = 0  # from an address not on the allowlist
    stale: int = 0  # frame number not newer than the newest held
    rejected: Counter[str] = field(default_factory=Counter)  # decode errors by reason


class NewestFrame:
    """A one-slot mailbox: put() replaces, take_newer() waits for something newer than last taken."""

    def __init__(self) -> None:
        self._value: MocapObservation | None = None
        self._event = asyncio.Event()
        self._taken_seq = 0

    def put(self, obs: MocapObservation) -> None:
        self._value = obs
        self._event.set()

    def peek(self) -> MocapObservation | None:
        return self._value

    @property
    def taken_seq(self) -> int:
        return self._taken_seq

    async def take_newer(self) -> MocapObservation:
        while self._value is None or self._value.seq <= self._taken_seq:
            self._event.clear()
            await self._event.wait()
        obs = self._value
        self._taken_seq = obs.seq
        return obs


def _to_pose(frame: MocapFrame, name: str) -> Pose | None:
    for b in frame.bodies:
        if b.name == name:
            if not b.valid:
                return None
            return Pose(np.asarray(b.position, dtype=float), np.asarray(b.quaternion, dtype=float))
    return None


class MocapReceiver(asyncio.DatagramProtocol):
    def __init__(
        self,
        bodies: BodyMap,
        clock: Clock,
        allow_from: frozenset[str] | None = None,
        on_frame: Callable[[MocapFrame], None] | None = None,
    ) -> None:
        self.bodies = bodies
        self.clock = clock
        self.allow_from = allow_from  # None: any source (the SITL default on loopback)
        self.counters = ReceiverCounters()
        self.slot = NewestFrame()
        self._on_frame = on_frame
        self._newest_frame_number: int | None = None
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self, host: str, port: int) -> int:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=(host, port))
        self._transport = transport
        return int(transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        c = self.counters
        c.datagrams += 1
        if self.allow_from is not None and str(addr[0]) not in self.allow_from:
            c.foreign += 1
            return
        try:
            frame = decode_frame(data)
        except MocapDecodeError as exc:
            c.rejected[exc.reason.value] += 1
            return
        if (
            self._newest_frame_number is not None
            and frame.frame_number <= self._newest_frame_number
        ):
            c.stale += 1
            return
        self._newest_frame_number = frame.frame_number
        prev = self.slot.peek()
        if prev is not None and prev.seq > self.slot.taken_seq:  # replaced before anyone took it
            c.skipped += 1
        c.accepted += 1
        obs = MocapObservation(
            seq=c.accepted,
            frame_number=frame.frame_number,
            t_arrival=self.clock.now(),
            t_source=frame.timestamp_s,
            latency=frame.latency_s,
            bar=_to_pose(frame, self.bodies.bar),
            vehicles=(
                _to_pose(frame, self.bodies.vehicles[0]),
                _to_pose(frame, self.bodies.vehicles[1]),
            ),
        )
        self.slot.put(obs)
        if self._on_frame is not None:
            self._on_frame(frame)

    def error_received(self, exc: Exception) -> None:
        log.debug("mocap socket error: %s", exc)
