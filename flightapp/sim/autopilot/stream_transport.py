"""Stream transports of a mock autopilot, behind UdpLink's small interface (open, send, heard,
close, local_port, run): a TCP server (as ArduPilot SITL serves 5760, or mavlink-router), a TCP
client connecting out to a listening app (a companion computer), and a serial line on a
pseudo-terminal pair (as a USB cable or a telemetry radio).

The pty's far end is published as a symlink at `LinkConfig.device_path` (the app's
serial://DEVICE), so that the device can vanish and come back like a USB device re-enumerating:
`vanish(seconds)` closes the line and removes the symlink, then opens a new pty there.

With `LinkConfig.bytes_per_s`, the pty emulates a slow line (a 57600-baud radio carries 5760 B/s):
what the autopilot sends waits in a bounded transmit buffer drained at that rate (overflow: whole
frames dropped, counted), and what the app sends is read at that rate only, so the app's side of
the line backs up as a real one does. Saturation is then visible on both sides.

With `LinkConfig.radio`, the line is a SiK radio pair: the ground radio injects RADIO_STATUS
(system 51, component 68, as SiK's firmware does) towards the app once a second of the clock:
`rxerrors` the frames the line lost towards the app (faults.LoseFrames), `txbuf` the free share of
its uplink buffer (what the app wrote that the line has not carried yet), fixed signal figures.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import logging
import os
import struct
import termios
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock
from flightapp.mavlink.stream import TcpPeer, configure_raw, keep_connected
from flightapp.sim.autopilot.transport import Datagram, LinkBase, LinkConfig, UdpLink

log = logging.getLogger(__name__)

RATE_TICK_S = 0.005  # the emulated line moves bytes in steps of this much time
TX_BUFFER_BYTES = 2048  # a radio's / UART driver's transmit buffer
MAX_FRAME_BYTES = 280  # the largest MAVLink 2 frame (255-byte payload, header, CRC, signature)
RADIO_SYSID, RADIO_COMPID = 51, 68  # SiK's RADIO_SOURCE_SYSTEM '3', RADIO_SOURCE_COMPONENT 'D'
RADIO_PERIOD_S = 1.0  # SiK sends RADIO_STATUS about once a second
# the emulated radios' signal figures (SiK units: rssi 0-255, about 1.9 per dB): a good link
RADIO_RSSI, RADIO_REMRSSI, RADIO_NOISE, RADIO_REMNOISE = 200, 195, 40, 42


def _send_on(link: LinkBase, peer: TcpPeer | None, data: bytes) -> None:
    """A TCP link's send: to its connection if it has one, unless the line loses this frame."""
    if peer is None or link.lost_down_now():
        return
    if peer.write(data):
        link.tx_bytes += len(data)


class TcpServerLink(LinkBase):
    """Listens on bind_host:local_port (0: OS-chosen); the newest client is the partner."""

    stream = True

    def _setup(self) -> None:
        self._server: asyncio.Server | None = None
        self._client: TcpPeer | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(
            lambda: TcpPeer(self),
            self.config.bind_host,
            self.config.local_port,
            reuse_address=True,
        )

    @property
    def local_port(self) -> int:
        if self._server is None:
            raise RuntimeError("link not open")
        return int(self._server.sockets[0].getsockname()[1])

    def _tcp_data(self, data: bytes, peer: tuple[str, int]) -> None:
        self.on_datagram(data, peer)

    def _attach(self, proto: TcpPeer) -> None:
        old, self._client = self._client, proto
        if old is not None:
            old.close()

    def _detach(self, proto: TcpPeer, why: str) -> None:
        if proto is self._client:
            self._client = None

    def send(self, data: bytes) -> None:
        _send_on(self, self._client, data)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        self._client = None
        if self._server is not None:
            self._server.close()
            self._server = None


class TcpClientLink(LinkBase):
    """Connects out to remote_host:remote_port (the app listening with tcpin), as a companion
    computer or mavlink-router does towards a ground station; reconnects with backoff on the
    clock (flightapp.mavlink.stream.keep_connected) when the connection drops or is refused."""

    stream = True

    def _setup(self) -> None:
        self._peer: TcpPeer | None = None
        self._lost = asyncio.Event()
        self.connects = 0
        self.disconnects = 0

    async def open(self) -> None:
        """Nothing to open: run() connects (the app may not listen yet)."""

    @property
    def local_port(self) -> int:
        p = self._peer
        if p is None or p.transport is None:
            raise RuntimeError(f"link {self.config.name}: not connected")
        return int(p.transport.get_extra_info("sockname")[1])

    def _tcp_data(self, data: bytes, peer: tuple[str, int]) -> None:
        self.on_datagram(data, peer)

    def _attach(self, proto: TcpPeer) -> None:
        self._peer = proto
        self.connects += 1
        self._lost.clear()
        log.info("link %s: connected to %s:%d", self.config.name, *proto.peer)

    def _detach(self, proto: TcpPeer, why: str) -> None:
        if proto is self._peer:
            self._peer = None
            self.disconnects += 1
            self._lost.set()
            log.info("link %s: connection lost (%s)", self.config.name, why)

    def send(self, data: bytes) -> None:
        _send_on(self, self._peer, data)

    def drop_connection(self) -> None:
        """Close the connection now (tests: the network drops it); run() connects again."""
        if self._peer is not None:
            self._peer.close()

    async def run(self, clock: Clock) -> None:
        cfg = self.config
        await keep_connected(
            clock, self, cfg.remote_host, cfg.remote_port, lambda: self._peer is not None, self._lost
        )

    def close(self) -> None:
        if self._peer is not None:
            self._peer.close()
        self._peer = None


# --------------------------------------------------------------------------------------- serial
class PtySerialLink(LinkBase):
    """A serial line on a pty pair; the app opens `config.device_path` (a symlink to the pty)."""

    stream = True

    def _setup(self) -> None:
        if not self.config.device_path:
            raise ValueError(f"link {self.config.name}: a pty link needs a device_path")
        self.tx_dropped_rate = 0  # frames the emulated line had no room for
        self._master: int | None = None
        self._slave: int | None = None  # held, so the line stays up until the app opens it
        self._tx: deque[bytes] = deque()
        self._tx_bytes_queued = 0
        self._back_at: float | None = None  # vanished until this time (clock)
        self._vanish_request: float | None = None
        self.vanished = 0
        self.radio_status_sent = 0
        self._radio = mavlink.MAVLink(None, srcSystem=RADIO_SYSID, srcComponent=RADIO_COMPID)

    @property
    def rate_limited(self) -> bool:
        return self.config.bytes_per_s is not None

    async def open(self) -> None:
        self._create()

    def _create(self) -> None:
        master, slave = os.openpty()
        os.set_blocking(master, False)
        configure_raw(slave, 57600)  # raw before the app opens it: no echo of its frames
        configure_raw(master, 57600)
        self._master, self._slave = master, slave
        path = self.config.device_path
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.symlink(os.ttyname(slave), path)
        if not self.rate_limited:
            asyncio.get_running_loop().add_reader(master, self._readable)
        log.info("link %s: serial line %s -> %s", self.config.name, path, os.ttyname(slave))

    def _destroy(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.config.device_path)
        m, s = self._master, self._slave
        self._master = self._slave = None
        self._tx.clear()
        self._tx_bytes_queued = 0
        if m is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(m)
            os.close(m)
        if s is not None:
            os.close(s)

    @property
    def local_port(self) -> int:
        raise RuntimeError(f"link {self.config.name}: a serial line has no port")

    def _readable(self) -> None:
        if self._master is None:
            return
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, OSError):
            return  # EIO: nobody has the line open right now
        if data:
            self.on_datagram(data, ("serial", 0))

    def send(self, data: bytes) -> None:
        m = self._master
        if m is None or self.lost_down_now():
            return
        self._to_app(m, data)

    def _to_app(self, m: int, data: bytes) -> None:
        if self.rate_limited:
            if self._tx_bytes_queued + len(data) > TX_BUFFER_BYTES:
                self.tx_dropped_rate += 1
                return
            self._tx.append(data)
            self._tx_bytes_queued += len(data)
            return
        try:
            n = os.write(m, data)
        except OSError:
            self.send_errors += 1  # the app's side is full (not reading): a lost frame
            return
        self.tx_bytes += n

    def line_noise(self, data: bytes) -> None:
        """Raw bytes onto the line towards the app, past the framing (tests: a noisy line)."""
        if self._master is not None:
            with contextlib.suppress(OSError):
                os.write(self._master, data)

    def uplink_waiting(self) -> int:
        """Bytes the app wrote that the line has not carried yet (the pty's input count)."""
        if self._master is None:
            return 0
        try:
            buf = fcntl.ioctl(self._master, termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int(struct.unpack("i", buf)[0])

    def send_radio_status(self) -> None:
        """One RADIO_STATUS towards the app, as the ground radio injects it: not subject to the
        air's losses (it is made on the ground side), but to the line's rate and buffer."""
        m = self._master
        if m is None:
            return
        free = max(0.0, 1.0 - self.uplink_waiting() / TX_BUFFER_BYTES)
        msg = self._radio.radio_status_encode(
            RADIO_RSSI, RADIO_REMRSSI, round(100 * free), RADIO_NOISE, RADIO_REMNOISE,
            self.lost_down & 0xFFFF, 0,
        )  # fmt: skip
        frame = bytes(msg.pack(self._radio))
        self._radio.seq = (self._radio.seq + 1) % 256
        self.radio_status_sent += 1
        self._to_app(m, frame)

    def vanish(self, seconds: float) -> None:
        """The device disappears for `seconds` (clock time), then comes back (a new pty at the
        same path, as a USB device re-enumerates)."""
        self._vanish_request = seconds

    async def run(self, clock: Clock) -> None:
        """Vanish/return, and the rate emulation's pacing."""
        budget_in = budget_out = 0.0
        last = clock.now()
        radio_due = last + RADIO_PERIOD_S
        while True:
            now = clock.now()
            elapsed, last = now - last, now
            if self.config.radio and now >= radio_due:
                radio_due = max(radio_due + RADIO_PERIOD_S, now)
                self.send_radio_status()
            if self._vanish_request is not None:
                self._back_at = now + self._vanish_request
                self._vanish_request = None
                self._destroy()
                self.vanished += 1
                log.info("link %s: serial device gone", self.config.name)
            if self._back_at is not None and now >= self._back_at:
                self._back_at = None
                self._create()
                log.info("link %s: serial device back", self.config.name)
            rate = self.config.bytes_per_s
            if rate is not None and self._master is not None:
                # the line's time since the last step (a late step moves more), but unused
                # line time is not saved up beyond what one frame needs
                gain = rate * elapsed
                cap = gain + MAX_FRAME_BYTES
                budget_out = min(budget_out + gain, cap)
                budget_in = min(budget_in + gain, cap)
                budget_out = self._drain(budget_out)
                budget_in = self._read_paced(budget_in)
            await clock.sleep(RATE_TICK_S)

    def _drain(self, budget: float) -> float:
        """Write whole frames while the line's time allows (a frame is on the wire whole)."""
        m = self._master
        while m is not None and self._tx and len(self._tx[0]) <= budget:
            frame = self._tx.popleft()
            self._tx_bytes_queued -= len(frame)
            budget -= len(frame)
            try:
                self.tx_bytes += os.write(m, frame)
            except OSError:
                self.send_errors += 1
        return budget

    def _read_paced(self, budget: float) -> float:
        m = self._master
        n = int(budget)
        if m is None or n <= 0:
            return budget
        try:
            data = os.read(m, n)
        except (BlockingIOError, OSError):
            return budget
        if data:
            self.on_datagram(data, ("serial", 0))
        return budget - len(data)

    def close(self) -> None:
        self._destroy()


AnyLink = UdpLink | TcpServerLink | TcpClientLink | PtySerialLink


def make_transport(
    cfg: LinkConfig,
    rx_queue: asyncio.Queue[Datagram],
    on_queue_full: Callable[[], None] | None = None,
) -> AnyLink:
    """The link of `cfg.transport`, feeding the endpoint's bounded receive queue."""
    if cfg.transport == "tcp":
        return TcpServerLink(cfg, rx_queue, on_queue_full)
    if cfg.transport == "tcp_client":
        return TcpClientLink(cfg, rx_queue, on_queue_full)
    if cfg.transport == "pty":
        return PtySerialLink(cfg, rx_queue, on_queue_full)
    return UdpLink(cfg, rx_queue, on_queue_full)
