"""The frame-sink interface of the SITL mocap emitter, the SITL wire sink, and `make_sink`."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Sequence
from typing import Protocol

from flightapp.mocap.wire import MocapFrame, encode_frame

FORMATS = ("sitl", "qtm", "natnet", "vicon")


class FrameSink(Protocol):
    """Where the emitter's frames go. `send` gets world-frame frames (ENU, z up, m) whose latency_us
    is the capture-to-send delay; it must not block."""

    async def start(self) -> None: ...

    def send(self, frame: MocapFrame) -> None: ...

    async def close(self) -> None: ...


class UdpSender:
    """A connectionless UDP sender (ICMP port-unreachable on loopback is ignored)."""

    def __init__(self) -> None:
        self.transport: asyncio.DatagramTransport | None = None
        self.sent = 0

    async def start(self, local: tuple[str, int] = ("127.0.0.1", 0)) -> None:
        if self.transport is not None:
            return  # started already
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, local_addr=local
        )

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.transport is None:
            return
        with contextlib.suppress(OSError):
            self.transport.sendto(data, addr)
            self.sent += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None


class SitlUdpSink:
    """flightapp's SITL wire format v1 to one UDP target (what the emitter always did)."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self._udp = UdpSender()

    async def start(self) -> None:
        await self._udp.start(("0.0.0.0", 0))

    def send(self, frame: MocapFrame) -> None:
        self._udp.sendto(encode_frame(frame), self.target)

    @property
    def sent(self) -> int:
        return self._udp.sent

    async def close(self) -> None:
        self._udp.close()


def make_sink(fmt: str, target: tuple[str, int], body_names: Sequence[str]) -> FrameSink:
    """sitl, vicon: push to `target`; qtm, natnet: a server bound at `target` (natnet unicast)."""
    if fmt == "sitl":
        return SitlUdpSink(target)
    if fmt == "vicon":
        from flightapp.sim.mocap_servers.vicon_server import ViconTrackerSink

        return ViconTrackerSink(target, body_names)
    if fmt == "qtm":
        from flightapp.sim.mocap_servers.qtm_server import QtmServer

        return QtmServer(target[0], target[1], body_names)
    if fmt == "natnet":
        from flightapp.sim.mocap_servers.natnet_server import NatNetServer

        return NatNetServer(target[0], target[1], body_names)
    raise ValueError(f"mocap output format {fmt!r}: expected one of {', '.join(FORMATS)}")
