"""UDP transport of a mock autopilot: one asyncio datagram endpoint per link (TCP and serial:
stream_transport.py, behind the same interface).

Like PX4's MAVLink UDP instances, each link binds a local port and sends to a configured remote
(host, port); once a datagram arrives, replies go to the sender's address (the remote "follows"
the peer, as PX4 does for a partner it has heard from). Received datagrams go into one bounded
queue shared by all links (a full queue drops the datagram, counted).
"""

from __future__ import annotations

import asyncio
import logging
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from flightapp.clock import Clock
from flightapp.mavlink.frames import FrameSplitter

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LinkConfig:
    name: str  # e.g. "api" (offboard/companion) or "gcs"
    local_port: int  # 0: OS-chosen
    remote_host: str = "127.0.0.1"
    remote_port: int = 14550
    bind_host: str = "127.0.0.1"
    follow_sender: bool = True  # reply to the address we last heard valid MAVLink from
    telemetry: bool = True  # stream telemetry on this link (False: only replies, e.g. vision in)
    # udp (default); tcp: a server on bind_host:local_port (stream_transport.TcpServerLink);
    # tcp_client: connects out to remote_host:remote_port and reconnects (a companion or
    # mavlink-router towards a listening ground station; stream_transport.TcpClientLink);
    # pty: a serial line whose far end is the symlink device_path (stream_transport.PtySerialLink)
    transport: Literal["udp", "tcp", "tcp_client", "pty"] = "udp"
    device_path: str = ""
    bytes_per_s: float | None = None  # pty: emulate a line of this capacity (baud / 10)
    # pty: the line is a SiK radio pair: it injects RADIO_STATUS towards the app at 1 Hz
    # (stream_transport.PtySerialLink)
    radio: bool = False


@dataclass(slots=True)
class LineLoss:
    """A link losing whole frames at random (faults.LoseFrames) until `until` (clock time)."""

    up: float  # probability that a frame towards the autopilot is lost
    down: float  # ... from the autopilot
    until: float
    rng: random.Random
    now: Callable[[], float]

    def lose(self, probability: float) -> bool:
        return probability > 0.0 and self.now() < self.until and self.rng.random() < probability


@dataclass(frozen=True, slots=True)
class Datagram:
    link: str
    data: bytes
    addr: tuple[str, int]


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self._link.on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable etc.: the peer is not listening (yet); not fatal for UDP
        self._link.send_errors += 1
        log.debug("link %s: socket error %s", self._link.config.name, exc)


class LinkBase:
    """What every transport of the mock shares: its config, the hand-over to the endpoint's
    bounded receive queue, the counters. `_setup` is the transport's own state."""

    stream = False  # True: bytes arrive split and joined (one parser per stream)

    def __init__(
        self,
        config: LinkConfig,
        rx_queue: asyncio.Queue[Datagram],
        on_queue_full: Callable[[], None] | None = None,
    ) -> None:
        self.config = config
        self._rx = rx_queue
        self._on_queue_full = on_queue_full
        self.heard_from: tuple[str, int] | None = None
        self.rx_dropped_queue_full = 0
        self.send_errors = 0
        self.tx_bytes = 0
        self.rx_bytes = 0
        # frames the link itself lost (LineLoss): the truth both ends' gap counters are judged by
        self.lost_up = 0
        self.lost_down = 0
        self.loss: LineLoss | None = None
        self._splitter: FrameSplitter | None = None
        self._setup()

    def _setup(self) -> None:
        pass

    def heard(self, addr: tuple[str, int]) -> None:
        """A valid MAVLink packet came from addr."""
        self.heard_from = addr

    def set_loss(self, loss: LineLoss | None) -> None:
        self.loss = loss
        if loss is not None and self._splitter is None:
            # kept once made: a frame cut across chunks must not lose its head to a clear
            self._splitter = FrameSplitter()

    def lost_down_now(self) -> bool:
        """Whether the frame being sent is lost on the way (counted)."""
        if self.loss is None or not self.loss.lose(self.loss.down):
            return False
        self.lost_down += 1
        return True

    def _lose_up(self, data: bytes) -> bytes:
        """`data` without the whole frames the line loses towards the autopilot."""
        if self._splitter is None:
            return data
        if not self.stream:
            self._splitter = FrameSplitter()  # a datagram holds whole frames: start clean
        kept = []
        for chunk, is_frame in self._splitter.feed(data):
            if is_frame and self.loss is not None and self.loss.lose(self.loss.up):
                self.lost_up += 1
            else:
                kept.append(chunk)
        return b"".join(kept)

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self.rx_bytes += len(data)
        data = self._lose_up(data)
        if not data:
            return
        try:
            self._rx.put_nowait(Datagram(self.config.name, bytes(data), addr))
        except asyncio.QueueFull:
            self.rx_dropped_queue_full += 1
            if self._on_queue_full is not None:
                self._on_queue_full()

    async def run(self, clock: Clock) -> None:
        return  # nothing to pace or reconnect (the pty overrides)


class UdpLink(LinkBase):
    def _setup(self) -> None:
        self._transport: asyncio.DatagramTransport | None = None
        self.remote: tuple[str, int] = (self.config.remote_host, self.config.remote_port)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self), local_addr=(self.config.bind_host, self.config.local_port)
        )
        self._transport = transport

    @property
    def local_port(self) -> int:
        if self._transport is None:
            raise RuntimeError("link not open")
        return int(self._transport.get_extra_info("sockname")[1])

    def heard(self, addr: tuple[str, int]) -> None:
        """A valid MAVLink packet came from addr: make it our partner (if following)."""
        self.heard_from = addr
        if self.config.follow_sender:
            self.remote = addr

    def send(self, data: bytes) -> None:
        if self._transport is None or self._transport.is_closing() or self.lost_down_now():
            return
        try:
            self._transport.sendto(data, self.remote)
        except OSError as exc:  # pragma: no cover - depends on the OS
            self.send_errors += 1
            log.debug("link %s: send failed: %s", self.config.name, exc)

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def px4_sitl_links(
    instance: int, *, base_api: int = 14540, gcs_port: int = 14550, bind_ports: bool = True
) -> list[LinkConfig]:
    """PX4 SITL layout: instance i binds 14580+i and sends to 14540+i (offboard API link),
    binds 18570+i and sends to 14550 (GCS link). bind_ports=False binds OS-chosen ports."""
    return [
        LinkConfig("api", 14580 + instance if bind_ports else 0, remote_port=base_api + instance),
        LinkConfig("gcs", 18570 + instance if bind_ports else 0, remote_port=gcs_port),
    ]


def ardupilot_sitl_links(instance: int, *, bind_ports: bool = True) -> list[LinkConfig]:
    """ArduPilot SITL's own convention is a TCP server on 5760+10i (MAVProxy then fans out to UDP
    14550/14551). The mock has no TCP; it speaks UDP the way MAVProxy's --out does: it sends to
    14550+10i (GCS) and 14551+10i (API), binding 15760+10i / 15761+10i for replies."""
    return [
        LinkConfig(
            "api", 15761 + 10 * instance if bind_ports else 0, remote_port=14551 + 10 * instance
        ),
        LinkConfig(
            "gcs", 15760 + 10 * instance if bind_ports else 0, remote_port=14550 + 10 * instance
        ),
    ]
