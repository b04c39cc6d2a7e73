"""Mocap input for the flight runtime: UDP datagrams -> decoded frames -> the newest one.

Delivery guarantee: *newest wins*. The receiver keeps exactly one frame, the newest by frame number;
a consumer that falls behind skips frames (counted) and always gets the latest. Nothing queues, so
latency cannot grow. Datagrams from addresses outside the allowlist, undecodable ones and frames
older than the one held are dropped and counted by reason.

The receiver is protocol-neutral: a `decoder` turns a datagram into a world-frame MocapFrame (default:
the SITL wire format, flightapp.mocap.wire), or None for a protocol's control datagrams (server
info, model definitions). Stream clients that are not one-datagram-per-frame (the QTM RT protocol
over TCP) hand decoded frames to `accept()`. Either way the same checks and counters apply.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flightapp.clock import Clock
from flightapp.flight.estimator import Pose
from flightapp.mocap.wire import MocapDecodeError, MocapFrame, RigidBodyPose, decode_frame

log = logging.getLogger(__name__)

# A frame number this far below the newest held is a restarted source (QTM/Motive restarted, a
# counter wrap), not a late datagram: it is accepted and counted as a restart.
RESTART_GAP = 1000
# ... and so is any older frame number once nothing newer has arrived for this long [s].
RESTART_SILENCE_S = 0.5


class ProtocolError(ValueError):
    """A datagram or packet that is not a valid message of its protocol; `.reason` is a short key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


class DatagramDecoder(Protocol):
    """datagram -> frame (world ENU m), None for a control message; raises ProtocolError or
    MocapDecodeError for anything malformed."""

    def __call__(self, data: bytes) -> MocapFrame | None: ...


@dataclass(frozen=True, slots=True)
class BodyMap:
    """Which rigid body is which, by name as the mocap system streams it."""

    bar: str
    vehicles: tuple[str, str]

    def names(self) -> tuple[str, str, str]:
        return self.bar, self.vehicles[0], self.vehicles[1]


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
    stale: int = 0  # frame number not newer than the newest held (late or duplicated)
    rejected: Counter[str] = field(default_factory=Counter)  # decode errors by reason
    control: int = 0  # protocol control messages (server info, model definitions, events)
    missed: int = 0  # frame numbers skipped by the source stream (gaps: dropped on the way)
    restarts: int = 0  # frame number fell back by more than RESTART_GAP: the source restarted
    merged: int = 0  # datagrams that completed an already-held frame (Vicon: objects split)
    # accepted frames in which the bar, vehicle 1, vehicle 2 was missing or not tracked
    body_missing: list[int] = field(default_factory=lambda: [0, 0, 0])

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass(frozen=True, slots=True)
class MocapSummary:
    """What the mocap input did over a flight (the summary's `mocap` object): the system configured,
    the adapter that received the frames, and its counts."""

    system: str
    adapter: str
    frames_accepted: int
    frames_skipped: int  # accepted but never taken (the consumer was slower)
    frames_missed: int  # frame numbers the source skipped (dropped on the way)
    stale: int
    rejected: dict[str, int]  # decode errors by reason
    gate_rejected: dict[str, int]  # the estimator's mocap gate, rejections per body
    dropouts: dict[str, int]  # per body: accepted frames where it was missing or not tracked
    restarts: int

    def as_json(self) -> dict[str, object]:
        return {
            "system": self.system,
            "adapter": self.adapter,
            "frames_accepted": self.frames_accepted,
            "frames_skipped": self.frames_skipped,
            "frames_missed": self.frames_missed,
            "stale": self.stale,
            "rejected": dict(sorted(self.rejected.items())),
            "gate_rejected": self.gate_rejected,
            "dropouts": self.dropouts,
            "restarts": self.restarts,
        }


class NewestFrame:
    """A one-slot mailbox: put() replaces, take_newer() waits for something newer than last taken.

    Or, without a task switch: a `consumer` callback, which the receiver calls synchronously once
    it has published the newest frame of a wake-up (after draining its socket), and which takes
    it with take_nowait()."""

    def __init__(self) -> None:
        self._value: MocapObservation | None = None
        self._event = asyncio.Event()
        self._taken_seq = 0
        self.consumer: Callable[[], None] | None = None

    def take_nowait(self) -> MocapObservation | None:
        """The newest frame if it is newer than the last taken (and take it), else None."""
        obs = self._value
        if obs is None or obs.seq <= self._taken_seq:
            return None
        self._taken_seq = obs.seq
        return obs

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


def find_body(bodies: tuple[RigidBodyPose, ...], name: str) -> RigidBodyPose | None:
    """The body called `name`; `#N` (N digits) selects the body whose id is N (NatNet ids)."""
    for b in bodies:
        if b.name == name:
            return b
    if name.startswith("#") and name[1:].isdigit():
        bid = int(name[1:])
        for b in bodies:
            if b.id == bid:
                return b
    return None


def _to_pose(frame: MocapFrame, name: str) -> Pose | None:
    b = find_body(frame.bodies, name)
    if b is None or not b.valid:
        return None
    return Pose(np.asarray(b.position, dtype=float), np.asarray(b.quaternion, dtype=float))


MAX_DRAIN = 4096  # datagrams read per wake-up at most (the rest wait for the next one)
MAX_DATAGRAM = 65535


class MocapReceiver(asyncio.DatagramProtocol):
    def __init__(
        self,
        bodies: BodyMap,
        clock: Clock,
        allow_from: frozenset[str] | None = None,
        on_frame: Callable[[MocapFrame], None] | None = None,
        decoder: DatagramDecoder | None = None,
    ) -> None:
        self.bodies = bodies
        self.decoder: DatagramDecoder = decoder if decoder is not None else decode_frame
        self.partial_frames = False  # datagrams may each carry part of a frame (Vicon Tracker)
        self.clock = clock
        self.allow_from = allow_from  # None: any source (the SITL default on loopback)
        self.counters = ReceiverCounters()
        self.slot = NewestFrame()
        self.on_frame = on_frame
        # further listeners of every accepted frame (`subscribe`), after on_frame
        self._listeners: tuple[Callable[[MocapFrame], None], ...] = ()
        self._newest_frame_number: int | None = None
        self._held: MocapFrame | None = None
        self._missing_held = (False, False, False)  # which bodies the held frame lacked
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._draining = False  # inside _readable: the consumer runs once, after the drain
        # told time.monotonic() of each accepted frame (the busy-poll selector's hint: the next
        # one is due a period later, runtime/polling.py); None: nobody asks
        self.frame_hint: Callable[[float], None] | None = None
        self.system = "sim"  # the mission's mocap.system and the adapter feeding this receiver
        self.adapter = "flightapp SITL wire v1"

    async def open(self, host: str, port: int) -> int:
        """Bind a non-blocking UDP socket and read it from the loop.

        Not asyncio's datagram transport: that reads one datagram per loop iteration, so under load
        the frames queued in the kernel were handled oldest first (measured: at 1000 Hz the control
        loop ran 115 ms behind on stale frames). Here each wake-up drains the socket.
        """
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._sock, self._loop = sock, loop
        loop.add_reader(sock.fileno(), self._readable)
        return int(sock.getsockname()[1])

    def subscribe(self, listener: Callable[[MocapFrame], None]) -> Callable[[], None]:
        """Call `listener` with every accepted frame until the returned function is called (for
        a measurement over a window, e.g. the preflight's mocap rate: nobody's hook is replaced)."""
        self._listeners = (*self._listeners, listener)

        def unsubscribe() -> None:
            self._listeners = tuple(x for x in self._listeners if x is not listener)

        return unsubscribe

    def close(self) -> None:
        if self._sock is not None:
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None

    def _readable(self) -> None:
        """Read and decode everything queued in one go. accept() keeps the newest by frame number
        (a reordered older frame is stale); the control task wakes once and takes that newest."""
        sock = self._sock
        if sock is None:
            return
        recvfrom = sock.recvfrom
        received = self.datagram_received
        self._draining = True
        try:
            for _ in range(MAX_DRAIN):
                try:
                    data, addr = recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:  # e.g. ICMP errors surfacing on the socket
                    log.debug("mocap socket error: %s", exc)
                    break
                received(data, addr)
        finally:
            self._draining = False
        consumer = self.slot.consumer
        if consumer is not None:
            consumer()  # the newest frame of this wake-up, straight to the control cycle

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        c = self.counters
        c.datagrams += 1
        if self.allow_from is not None and str(addr[0]) not in self.allow_from:
            c.foreign += 1
            return
        try:
            frame = self.decoder(data)
        except MocapDecodeError as exc:
            c.rejected[exc.reason.value] += 1
            return
        except ProtocolError as exc:
            c.rejected[exc.reason] += 1
            return
        if frame is None:
            c.control += 1
            return
        self.accept(frame, partial=self.partial_frames)

    def reject(self, reason: str) -> None:
        """Count a malformed message found by a stream client (not a datagram)."""
        self.counters.rejected[reason] += 1

    def accept(self, frame: MocapFrame, partial: bool = False) -> bool:
        """A decoded world-frame frame: drop it if stale, else publish it (newest wins).

        partial: the frame may be one of several datagrams of the same capture (Vicon Tracker splits
        objects over datagrams); one with the frame number held completes the held frame.
        """
        c = self.counters
        newest = self._newest_frame_number
        fn = frame.frame_number
        if partial and newest is not None and fn == newest and self._held is not None:
            names = {b.name for b in self._held.bodies}
            extra = tuple(b for b in frame.bodies if b.name not in names)
            if not extra:
                c.stale += 1
                return False
            frame = MocapFrame(
                fn,
                self._held.timestamp_us,
                self._held.latency_us,
                self._held.bodies + extra,
                self._held.convention,
            )
            c.merged += 1
            c.accepted -= 1  # the same capture, republished
            for k, missing in enumerate(self._missing_held):
                c.body_missing[k] -= missing  # counted again below, on the completed frame
        elif newest is not None and fn <= newest:
            held = self.slot.peek()
            silent = held is not None and self.clock.now() - held.t_arrival > RESTART_SILENCE_S
            if newest - fn <= RESTART_GAP and not silent:
                c.stale += 1
                return False
            c.restarts += 1
        elif newest is not None and fn > newest + 1:
            c.missed += fn - newest - 1
        self._newest_frame_number = fn
        self._held = frame
        prev = self.slot.peek()
        if prev is not None and prev.seq > self.slot.taken_seq and prev.frame_number != fn:
            c.skipped += 1  # replaced before anyone took it
        c.accepted += 1
        bar = _to_pose(frame, self.bodies.bar)
        v1 = _to_pose(frame, self.bodies.vehicles[0])
        v2 = _to_pose(frame, self.bodies.vehicles[1])
        self._missing_held = (bar is None, v1 is None, v2 is None)
        for k, missing in enumerate(self._missing_held):
            c.body_missing[k] += missing
        obs = MocapObservation(
            seq=(prev.seq + 1) if prev is not None else 1,
            frame_number=fn,
            t_arrival=self.clock.now(),
            t_source=frame.timestamp_s,
            latency=frame.latency_s,
            bar=bar,
            vehicles=(v1, v2),
        )
        self.slot.put(obs)
        if self.frame_hint is not None:
            self.frame_hint(time.monotonic())
        if self.on_frame is not None:
            self.on_frame(frame)
        if self._listeners:
            for listener in self._listeners:
                listener(frame)
        if not self._draining:  # a frame handed in by a stream client (or a test): now
            consumer = self.slot.consumer
            if consumer is not None:
                consumer()
        return True

    def summary(self, gate: dict[str, dict[str, int]] | None = None) -> MocapSummary:
        """The flight summary's `mocap` object; `gate`: the estimator's gate_counts()."""
        c = self.counters
        names = self.bodies.names()
        return MocapSummary(
            system=self.system,
            adapter=self.adapter,
            frames_accepted=c.accepted,
            frames_skipped=c.skipped,
            frames_missed=c.missed,
            stale=c.stale,
            rejected=dict(c.rejected),
            gate_rejected={
                n: sum(v for k, v in counts.items() if k != "reacquired")
                for n, counts in (gate or {}).items()
            },
            dropouts={names[k]: c.body_missing[k] for k in range(3)},
            restarts=c.restarts,
        )

    def error_received(self, exc: Exception) -> None:
        log.debug("mocap socket error: %s", exc)
