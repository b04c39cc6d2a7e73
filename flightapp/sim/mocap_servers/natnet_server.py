"""An OptiTrack Motive NatNet server emulator (versions 3.0-4.1): command port and frame stream.

Command port (UDP): connect -> server info to the sender (which, in unicast mode, then receives the
frames and must keep sending keep-alives); request model definitions -> the rigid bodies; request
frame of data -> the last frame; keep-alive -> nothing; request (string command) -> response with
return code 0; disconnect -> the client is dropped; anything else -> "unrecognized request".
Frames: to the multicast group and data port (multicast mode) or to every connected client
(unicast). Layouts: flightapp.mocap.natnet.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import struct
from collections.abc import Sequence

from flightapp.mocap.conventions import Y_UP, SourceConvention
from flightapp.mocap.natnet import (
    HEADER,
    MsgId,
    NatNetBody,
    ServerInfo,
    encode_frame,
    encode_modeldef,
    encode_server_info,
    message,
)
from flightapp.mocap.wire import MocapFrame

CLOCK_HZ = 10_000_000


class _Command(asyncio.DatagramProtocol):
    def __init__(self, server: NatNetServer) -> None:
        self.server = server

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.server.on_command(data, (str(addr[0]), int(addr[1])))


class NatNetServer:
    def __init__(
        self,
        host: str = "127.0.0.1",
        command_port: int = 0,
        body_names: Sequence[str] = (),
        version: tuple[int, int] = (4, 1),
        multicast_group: str | None = None,
        data_port: int = 1511,
        convention: SourceConvention | None = None,
        first_id: int = 1,
    ) -> None:
        self.host = host
        self.command_port = command_port
        self.names = list(body_names)
        self.version = version
        self.group = multicast_group
        self.data_port = data_port
        self.conv = convention or SourceConvention(Y_UP, "m")
        self.first_id = first_id
        self.clients: set[tuple[str, int]] = set()
        self.requests: list[int] = []
        self._cmd: asyncio.DatagramTransport | None = None
        self._mcast: socket.socket | None = None
        self._last: bytes | None = None
        self.frames_sent = 0

    def ids(self) -> list[tuple[int, str]]:
        return [(self.first_id + k, n) for k, n in enumerate(self.names)]

    @property
    def info(self) -> ServerInfo:
        return ServerInfo(
            "Motive (flightapp emulator)",
            (3, 1, 0, 0),
            (self.version[0], self.version[1], 0, 0),
            CLOCK_HZ,
            self.data_port,
            self.group is not None,
            self.group or "0.0.0.0",
        )

    async def start(self) -> None:
        if self._cmd is not None:
            return  # started already (the SITL launch binds it before the emitter runs)
        loop = asyncio.get_running_loop()
        self._cmd, _ = await loop.create_datagram_endpoint(
            lambda: _Command(self), local_addr=(self.host, self.command_port)
        )
        self.command_port = int(self._cmd.get_extra_info("sockname")[1])
        if self.group is not None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self.host))
            s.setblocking(False)
            self._mcast = s

    def on_command(self, data: bytes, addr: tuple[str, int]) -> None:
        if len(data) < HEADER.size or self._cmd is None:
            return
        mid, _size = HEADER.unpack_from(data, 0)
        self.requests.append(mid)
        if mid == MsgId.CONNECT:
            if self.group is None:
                self.clients.add(addr)
            self._cmd.sendto(encode_server_info(self.info), addr)
        elif mid == MsgId.REQUEST_MODELDEF:
            self._cmd.sendto(encode_modeldef(self.ids(), self.version), addr)
        elif mid == MsgId.REQUEST_FRAMEOFDATA:
            if self._last is not None:
                self._cmd.sendto(self._last, addr)
        elif mid == MsgId.KEEPALIVE:
            pass
        elif mid == MsgId.DISCONNECT:
            self.clients.discard(addr)
        elif mid == MsgId.REQUEST:
            self._cmd.sendto(message(MsgId.RESPONSE, struct.pack("<i", 0)), addr)
        else:
            self._cmd.sendto(message(MsgId.UNRECOGNIZED_REQUEST), addr)

    def encode(self, frame: MocapFrame) -> bytes:
        by_name = {b.name: b for b in frame.bodies}
        bodies = []
        for rb_id, n in self.ids():
            b = by_name.get(n)
            if b is None or not b.valid:
                bodies.append(NatNetBody(rb_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False))
                continue
            p = self.conv.position_from_world(b.position)
            w, x, y, z = self.conv.quaternion_from_world(b.quaternion)
            bodies.append(NatNetBody(rb_id, p, (x, y, z, w), True, 0.0002))
        return encode_frame(
            frame.frame_number, bodies, self.version, frame.timestamp_s, CLOCK_HZ, frame.latency_s
        )

    def send(self, frame: MocapFrame) -> None:
        if not self.names:
            self.names = [b.name for b in frame.bodies]
        data = self.encode(frame)
        self._last = data
        self.inject(data)
        self.frames_sent += 1

    def inject(self, data: bytes) -> None:
        """Send raw bytes where frames go (fault injection)."""
        if self.group is not None and self._mcast is not None:
            with contextlib.suppress(OSError):
                self._mcast.sendto(data, (self.group, self.data_port))
        elif self._cmd is not None:
            for c in list(self.clients):
                self._cmd.sendto(data, c)

    async def close(self) -> None:
        if self._cmd is not None:
            self._cmd.close()
            self._cmd = None
        if self._mcast is not None:
            self._mcast.close()
            self._mcast = None
