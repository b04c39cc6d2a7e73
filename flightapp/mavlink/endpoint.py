"""One interface over the three transports (UDP, TCP, serial): what a link needs from its
endpoint, and the factory from a parsed URL."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from flightapp.clock import Clock
from flightapp.mavlink.stream import SerialEndpoint, TcpEndpoint
from flightapp.mavlink.udp import EndpointStats, UdpEndpoint
from flightapp.mavlink.url import LinkUrl, SerialUrl, TcpUrl


class LinkEndpoint(Protocol):
    @property
    def stream(self) -> bool:
        """True: bytes arrive split and joined (parse with one parser per stream)."""
        ...

    @property
    def is_open(self) -> bool: ...

    @property
    def connected(self) -> bool: ...

    @property
    def local_port(self) -> int: ...

    @property
    def queue_bytes(self) -> int:
        """What waits to be sent (kernel + user space) [B]."""
        ...

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where replies go (UDP: the configured or followed address; a stream: its peer)."""
        ...

    stats: EndpointStats
    max_queue_bytes: int  # a frame that would make queue_bytes exceed this is dropped (streams)
    on_up: Callable[[], None] | None  # a stream's (re)connection (not called for UDP)

    async def open(self) -> None: ...

    async def maintain(self, clock: Clock) -> None:
        """(Re)connect while running; until cancelled."""
        ...

    def follow(self, addr: tuple[str, int]) -> None: ...

    def send(self, data: bytes) -> bool: ...

    def close(self) -> None: ...


def make_endpoint(url: LinkUrl, on_data: Callable[[bytes, tuple[str, int]], None]) -> LinkEndpoint:
    if isinstance(url, TcpUrl):
        return TcpEndpoint(url, on_data)
    if isinstance(url, SerialUrl):
        return SerialEndpoint(url, on_data)
    return UdpEndpoint(url, on_data)
