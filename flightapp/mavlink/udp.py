"""A MAVLink UDP endpoint on asyncio (no blocking sockets on the loop).

``udpin``: bind HOST:PORT, send to whoever we last heard from. ``udpout``: bind an OS-chosen port
and send to HOST:PORT. Received datagrams are handed to a callback synchronously (the parser is
fast and never blocks), so no queue can grow.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass

from flightapp.clock import Clock
from flightapp.mavlink.url import UdpUrl

log = logging.getLogger(__name__)


@dataclass(slots=True)
class EndpointStats:
    """Traffic of one endpoint (UDP or a stream), for the link's throughput and drops."""

    tx_bytes: int = 0
    rx_bytes: int = 0
    tx_dropped_queue: int = 0  # frames not sent: the outgoing queue was over its bound (streams)
    connects: int = 0  # successful (re)connections (streams)
    disconnects: int = 0


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, ep: UdpEndpoint) -> None:
        self._ep = ep

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self._ep._received(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        self._ep.send_errors += 1  # ICMP unreachable: the peer is not listening (yet)


class UdpEndpoint:
    stream = False  # each datagram holds whole packets
    max_queue_bytes = 0
    queue_bytes = 0  # sendto() never queues in user space
    on_up: Callable[[], None] | None = None  # never called: UDP has no connection

    def __init__(self, url: UdpUrl, on_datagram: Callable[[bytes, tuple[str, int]], None]) -> None:
        self.url = url
        self._on_datagram = on_datagram
        self._transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = (url.host, url.port) if url.mode == "out" else None
        self.send_errors = 0
        self.sent = 0
        self.received = 0
        self.stats = EndpointStats()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        local = (self.url.host, self.url.port) if self.url.mode == "in" else ("0.0.0.0", 0)
        transport, _ = await loop.create_datagram_endpoint(lambda: _Proto(self), local_addr=local)
        self._transport = transport

    @property
    def is_open(self) -> bool:
        return self._transport is not None

    @property
    def local_port(self) -> int:
        if self._transport is None:
            raise RuntimeError("endpoint not open")
        return int(self._transport.get_extra_info("sockname")[1])

    def follow(self, addr: tuple[str, int]) -> None:
        """A valid packet from the expected system came from addr: answer there (udpin)."""
        if self.url.mode == "in":
            self.peer = addr

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received += 1
        self.stats.rx_bytes += len(data)
        self._on_datagram(data, addr)

    def send(self, data: bytes) -> bool:
        if self._transport is None or self._transport.is_closing() or self.peer is None:
            return False
        try:
            self._transport.sendto(data, self.peer)
        except OSError as exc:
            self.send_errors += 1
            log.debug("send to %s failed: %s", self.peer, exc)
            return False
        self.sent += 1
        self.stats.tx_bytes += len(data)
        return True

    @property
    def connected(self) -> bool:
        return self.is_open

    async def maintain(self, clock: Clock) -> None:
        """Nothing to reconnect on UDP: bind, then wait until cancelled."""
        if not self.is_open:
            await self.open()
        await asyncio.Event().wait()

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


PORT_RANGE_ENV = "FLIGHTAPP_PORT_RANGE"


class _PortCursor:
    """Where the next free port is looked for inside FLIGHTAPP_PORT_RANGE (one per process)."""

    next: int | None = None


def free_port(kind: int, host: str = "127.0.0.1") -> int:
    """A port of socket `kind` (SOCK_DGRAM, SOCK_STREAM) free on `host` right now, for a peer that
    must be told a port before it binds (--auto-ports). The port is released when this returns,
    so another process can take it before the peer binds: with FLIGHTAPP_PORT_RANGE=LO-HI set, the
    ports come from that range instead of the OS's ephemeral ones, each call the next free one (a
    process never hands out the same port twice before the range wraps), so processes that run
    flights side by side (test workers, campaign workers) given disjoint ranges cannot collide."""
    spec = os.environ.get(PORT_RANGE_ENV)
    if not spec:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, 0))
            return int(s.getsockname()[1])
    try:
        lo_s, hi_s = spec.split("-")
        lo, hi = int(lo_s), int(hi_s)
    except ValueError:
        raise ValueError(f"{PORT_RANGE_ENV}={spec!r}: expected LO-HI, e.g. 20000-23999") from None
    if not 1024 <= lo <= hi <= 65535:
        raise ValueError(f"{PORT_RANGE_ENV}={spec!r}: expected 1024 <= LO <= HI <= 65535")
    n = hi - lo + 1
    start = _PortCursor.next if _PortCursor.next is not None and lo <= _PortCursor.next <= hi else lo
    for k in range(n):
        port = lo + (start - lo + k) % n
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
        _PortCursor.next = lo + (port - lo + 1) % n
        return port
    raise OSError(errno.EADDRINUSE, f"no free port in {PORT_RANGE_ENV}={spec}")


def held_udp_socket(host: str = "127.0.0.1", tries: int = 20) -> socket.socket:
    """A UDP socket bound to a `free_port` and kept: a port that peers send to but no one reads
    (the SITL's GCS port) must still be held, or another process can be handed it and receive
    that traffic (seen: a flight's API link took a released GCS port of another flight on this
    machine and talked to its autopilots). Never read: the kernel drops what overflows it."""
    for _ in range(tries):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, free_port(socket.SOCK_DGRAM, host)))
            return sock
        except OSError:  # taken between the probe and this bind: the next one
            sock.close()
    raise OSError(errno.EADDRINUSE, f"no UDP port could be held on {host}")


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free on `host` right now (`free_port`)."""
    return free_port(socket.SOCK_DGRAM, host)
