"""MAVLink over byte streams on asyncio: a TCP client or server, and a serial device (termios, no
pyserial), with the UDP endpoint's small interface (open / send / close / follow) plus `maintain`,
the task that (re)connects.

A stream is not a datagram: packets arrive split and joined, so the link keeps one parser for the
stream (flightapp.mavlink.datagram.parse_stream) instead of starting clean per read.

Newest-only sending holds on a stream too: a frame is written whole or not at all, and only while
the outgoing queue (what the kernel and asyncio still hold) is under `max_queue_bytes`; otherwise
it is dropped and counted, so a slow line never accumulates stale setpoints. A partly written frame
is finished before anything else is sent (the peer's parser would otherwise lose sync).

Reconnection waits on the injected clock: TCP out retries with a doubling backoff (0.1 s to 2 s);
a serial device that vanishes (USB re-enumeration, a radio unplugged) is reopened every 0.1 s until
it is back. While it is gone no HEARTBEAT arrives, so the supervisor sees a lost link, exactly as
for UDP.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import fcntl
import logging
import os
import socket
import struct
import termios
from collections.abc import Callable
from typing import Protocol

from flightapp.clock import Clock
from flightapp.mavlink.udp import EndpointStats, free_port
from flightapp.mavlink.url import SerialUrl, TcpUrl

log = logging.getLogger(__name__)

OnData = Callable[[bytes, tuple[str, int]], None]

TCP_BACKOFF_S = (0.1, 2.0)  # first retry, longest wait
SERIAL_RETRY_S = 0.1  # a missing device costs one failed open() per retry
TCP_SNDBUF = 16384  # a small kernel send buffer: stale frames must not wait in it on a slow network


class _StreamEndpoint:
    """What TCP and serial share: stats, the bounded send, the lost/connected events."""

    stream = True

    def __init__(self, on_data: OnData, max_queue_bytes: int) -> None:
        self._on_data = on_data
        self.max_queue_bytes = max_queue_bytes
        self.stats = EndpointStats()
        self.send_errors = 0
        self.sent = 0
        self.received = 0
        self._lost = asyncio.Event()
        self.connected = False
        self._opened = False
        self.on_up: Callable[[], None] | None = None  # called (soon) after each (re)connection

    async def open(self) -> None:
        """Nothing to connect yet: maintain() does (the peer may not be there yet)."""
        self._opened = True

    @property
    def is_open(self) -> bool:
        return self._opened

    def follow(self, addr: tuple[str, int]) -> None:
        """A stream has one peer: nothing to follow."""

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received += 1
        self.stats.rx_bytes += len(data)
        self._on_data(data, addr)

    def _went_down(self, why: str) -> None:
        if self.connected:
            self.connected = False
            self.stats.disconnects += 1
            log.warning("%s: connection lost (%s)", self, why)
        self._lost.set()

    def _came_up(self) -> None:
        self.connected = True
        self.stats.connects += 1
        self._lost.clear()
        if self.on_up is not None:
            asyncio.get_running_loop().call_soon(self.on_up)

    @property
    def queue_bytes(self) -> int:
        raise NotImplementedError

    def _write(self, data: bytes) -> bool:
        raise NotImplementedError

    def send(self, data: bytes) -> bool:
        if not self.connected:
            return False
        if self.queue_bytes + len(data) > self.max_queue_bytes:
            self.stats.tx_dropped_queue += 1
            return False
        if not self._write(data):
            return False
        self.sent += 1
        self.stats.tx_bytes += len(data)
        return True


# ------------------------------------------------------------------------------------------ TCP
class TcpOwner(Protocol):
    """Who a TcpPeer reports to (the app's TcpEndpoint, the mock's TcpServerLink)."""

    def _attach(self, proto: TcpPeer) -> None: ...

    def _detach(self, proto: TcpPeer, why: str) -> None: ...

    def _tcp_data(self, data: bytes, peer: tuple[str, int]) -> None: ...


class TcpPeer(asyncio.Protocol):
    """One TCP connection: no Nagle delay (a setpoint goes out when written), a small kernel send
    buffer; reports to its owner."""

    def __init__(self, owner: TcpOwner) -> None:
        self._owner = owner
        self.transport: asyncio.Transport | None = None
        self.peer: tuple[str, int] = ("", 0)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, TCP_SNDBUF)
        peer = transport.get_extra_info("peername") or ("", 0)
        self.peer = (str(peer[0]), int(peer[1]))
        self._owner._attach(self)

    def data_received(self, data: bytes) -> None:
        self._owner._tcp_data(data, self.peer)

    def connection_lost(self, exc: Exception | None) -> None:
        self._owner._detach(self, str(exc) if exc else "closed by the peer")

    def write(self, data: bytes) -> bool:
        t = self.transport
        if t is None or t.is_closing():
            return False
        t.write(data)
        return True

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


async def keep_connected(
    clock: Clock,
    owner: TcpOwner,
    host: str,
    port: int,
    connected: Callable[[], bool],
    lost: asyncio.Event,
) -> None:
    """A TCP client's life (the app's tcpout, the mock autopilot connecting out to a tcpin app):
    connect, wait until the connection is `lost` (set by the owner's _detach, cleared by its
    _attach), connect again; a failed connect retries with a doubling backoff on `clock`
    (TCP_BACKOFF_S), reset once connected. Runs until cancelled."""
    loop = asyncio.get_running_loop()
    backoff = TCP_BACKOFF_S[0]
    while True:
        if not connected():
            try:
                await loop.create_connection(lambda: TcpPeer(owner), host, port)
                backoff = TCP_BACKOFF_S[0]
            except OSError as exc:
                log.debug("tcp %s:%d: connect failed (%s); retry in %.1f s", host, port, exc, backoff)
                await clock.sleep(backoff)
                backoff = min(2 * backoff, TCP_BACKOFF_S[1])
                continue
        await lost.wait()


class TcpEndpoint(_StreamEndpoint):
    """tcpout: a client that reconnects with backoff; tcpin: a server whose newest client wins."""

    def __init__(self, url: TcpUrl, on_data: OnData, max_queue_bytes: int = 4096) -> None:
        super().__init__(on_data, max_queue_bytes)
        self.url = url
        self._proto: TcpPeer | None = None
        self._server: asyncio.Server | None = None

    def __str__(self) -> str:
        return str(self.url)

    async def open(self) -> None:
        """tcpin: listen now (so the port is known); tcpout connects in maintain()."""
        if self.url.mode == "in" and self._server is None:
            loop = asyncio.get_running_loop()
            self._server = await loop.create_server(
                lambda: TcpPeer(self), self.url.host, self.url.port, reuse_address=True
            )
        self._opened = True

    @property
    def local_port(self) -> int:
        if self._server is not None:
            return int(self._server.sockets[0].getsockname()[1])
        if self._proto is not None and self._proto.transport is not None:
            return int(self._proto.transport.get_extra_info("sockname")[1])
        raise RuntimeError("endpoint not open")

    def _tcp_data(self, data: bytes, peer: tuple[str, int]) -> None:
        self._received(data, peer)

    def _attach(self, proto: TcpPeer) -> None:
        old, self._proto = self._proto, proto
        if old is not None:
            old.close()  # tcpin: the newest client wins
        self._came_up()
        log.info("%s: connected to %s:%d", self, *proto.peer)

    def _detach(self, proto: TcpPeer, why: str) -> None:
        if proto is self._proto:
            self._proto = None
            self._went_down(why)

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._proto.peer if self._proto is not None else None

    @property
    def queue_bytes(self) -> int:
        p = self._proto
        if p is None or p.transport is None:
            return 0
        return int(p.transport.get_write_buffer_size())

    def _write(self, data: bytes) -> bool:
        return self._proto is not None and self._proto.write(data)

    async def maintain(self, clock: Clock) -> None:
        await self.open()
        if self.url.mode == "in":
            await asyncio.Event().wait()  # the server accepts on its own; runs until cancelled
            return
        await keep_connected(
            clock, self, self.url.host, self.url.port, lambda: self._proto is not None, self._lost
        )

    def close(self) -> None:
        if self._proto is not None:
            self._proto.close()
        self._proto = None
        if self._server is not None:
            self._server.close()
            self._server = None
        self.connected = False
        self._opened = False


# --------------------------------------------------------------------------------------- serial
def configure_raw(fd: int, baud: int) -> None:
    """8N1, raw (no echo, no line editing, no CR/LF translation), no flow control, at `baud`."""
    speed = getattr(termios, f"B{baud}")
    attrs = termios.tcgetattr(fd)
    iflag, oflag, cflag, lflag = attrs[0], attrs[1], attrs[2], attrs[3]
    iflag &= ~(
        termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
        | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY
    )  # fmt: skip
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    attrs[0], attrs[1], attrs[2], attrs[3] = iflag, oflag, cflag, lflag
    attrs[4] = attrs[5] = speed
    attrs[6][termios.VMIN] = 0
    attrs[6][termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def _outq(fd: int) -> int:
    """Bytes the kernel still holds to send on a tty."""
    try:
        raw = fcntl.ioctl(fd, termios.TIOCOUTQ, b"\0\0\0\0")
    except OSError:
        return 0
    return int(struct.unpack("i", raw)[0])


class SerialEndpoint(_StreamEndpoint):
    """A serial device; reopened when it vanishes and comes back."""

    def __init__(self, url: SerialUrl, on_data: OnData, max_queue_bytes: int | None = None) -> None:
        # at most ~40 ms of the line queued (two setpoint frames at the least)
        bound = max_queue_bytes if max_queue_bytes is not None else max(160, int(url.bytes_per_s * 0.04))
        super().__init__(on_data, bound)
        self.url = url
        self._fd: int | None = None
        self._pending = b""  # the rest of a partly written frame
        self._clock: Clock | None = None  # maintain()'s
        self._backlog = 0.0  # [B] the line's own queue, modelled at baud / 10 (queue_bytes)
        self._backlog_t = 0.0
        self._warned_missing = False

    def __str__(self) -> str:
        return str(self.url)

    @property
    def local_port(self) -> int:
        raise RuntimeError(f"{self.url}: a serial endpoint has no port")

    def _try_open(self) -> bool:
        try:
            fd = os.open(self.url.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            if not self._warned_missing:
                log.warning("%s: cannot open (%s); retrying every %.1f s", self, exc, SERIAL_RETRY_S)
                self._warned_missing = True
            return False
        try:
            configure_raw(fd, self.url.baud)
            termios.tcflush(fd, termios.TCIOFLUSH)  # nothing stale from before
        except (OSError, termios.error) as exc:
            os.close(fd)
            log.warning("%s: not a serial port (%s)", self, exc)
            return False
        self._fd = fd
        self._warned_missing = False
        asyncio.get_running_loop().add_reader(fd, self._readable)
        self._came_up()
        log.info("%s: open", self)
        return True

    def _readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:  # EIO / ENODEV: the device went away
            self._drop_fd(f"read: {exc}")
            return
        if not data:
            self._drop_fd("end of file")
            return
        self._received(data, ("serial", 0))

    def _drop_fd(self, why: str) -> None:
        fd, self._fd = self._fd, None
        self._pending = b""
        if fd is not None:
            loop = asyncio.get_running_loop()
            loop.remove_reader(fd)
            loop.remove_writer(fd)
            with contextlib.suppress(OSError):
                os.close(fd)
        self._went_down(why)

    @property
    def peer(self) -> tuple[str, int] | None:
        return ("serial", 0) if self._fd is not None else None

    @property
    def queue_bytes(self) -> int:
        if self._fd is None:
            return 0
        # the kernel's count where the driver keeps one, and at least what a line of this baud
        # rate cannot have sent yet (a pty or a driver that reports 0; a radio that buffers)
        return len(self._pending) + max(_outq(self._fd), int(self._line_backlog()))

    def _line_backlog(self) -> float:
        """Bytes written that the line, at baud / 10 B/s, cannot have sent yet."""
        if self._clock is None:
            return 0.0
        now = self._clock.now()
        self._backlog = max(0.0, self._backlog - (now - self._backlog_t) * self.url.bytes_per_s)
        self._backlog_t = now
        return self._backlog

    def _write(self, data: bytes) -> bool:
        fd = self._fd
        if fd is None or self._pending:
            if self._pending:
                self.stats.tx_dropped_queue += 1  # finishing a frame first: this one is dropped
            return False
        try:
            n = os.write(fd, data)
        except BlockingIOError:
            self.stats.tx_dropped_queue += 1
            return False
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.ENODEV, errno.ENXIO):
                self._drop_fd(f"write: {exc}")
            self.send_errors += 1
            return False
        self._line_backlog()
        self._backlog += len(data)
        if n < len(data):
            self._pending = data[n:]
            asyncio.get_running_loop().add_writer(fd, self._flush)
        return True

    def _flush(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            n = os.write(fd, self._pending)
        except BlockingIOError:
            return
        except OSError as exc:
            self._drop_fd(f"write: {exc}")
            return
        self._pending = self._pending[n:]
        if not self._pending:
            asyncio.get_running_loop().remove_writer(fd)

    async def maintain(self, clock: Clock) -> None:
        self._opened = True
        self._clock = clock
        while True:
            if self._fd is None and not self._try_open():
                await clock.sleep(SERIAL_RETRY_S)
                continue
            await self._lost.wait()

    def close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            with contextlib.suppress(Exception):
                loop = asyncio.get_running_loop()
                loop.remove_reader(fd)
                loop.remove_writer(fd)
            with contextlib.suppress(OSError):
                os.close(fd)
        self.connected = False
        self._opened = False


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on `host` right now, for a server that must be named before it listens
    (flightapp.mavlink.udp.free_port: FLIGHTAPP_PORT_RANGE applies)."""
    return free_port(socket.SOCK_STREAM, host)
