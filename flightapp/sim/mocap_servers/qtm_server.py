"""A QTM real-time server emulator (protocol 1.x, little-endian port): 6D bodies over TCP or UDP.

It answers what flightapp's client, Qualisys' own SDK (qtm-rt) and Qualisys' C++ SDK (as bundled by
libmotioncapture) send: the welcome string on connect, Version, QTMVersion, ByteOrder, GetState,
GetParameters (6D or All), GetCurrentFrame, StreamFrames (AllFrames | Frequency:n |
FrequencyDivisor:n, optional UDP[:addr]:port, components 6D, 6DRes, 6DEuler, 6DEulerRes, with 3D /
3DNoLabels empty beside them), StreamFrames Stop, TakeControl, ReleaseControl; anything else gets
an error packet.
Layouts: flightapp.mocap.qualisys.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass

from flightapp.mocap.conventions import Mat3, SourceConvention, quat_to_matrix
from flightapp.mocap.qualisys import (
    COMPONENT_NAMES,
    HEADER,
    WELCOME,
    ComponentType,
    PacketType,
    QtmEvent,
    encode_data_packet,
    packet,
    parameters_xml,
    parse_string,
    string_packet,
)
from flightapp.mocap.wire import MocapFrame
from flightapp.sim.mocap_servers.base import UdpSender

log = logging.getLogger(__name__)


@dataclass(slots=True)
class _Stream:
    writer: asyncio.StreamWriter
    udp: tuple[str, int] | None = None
    every: int = 1  # FrequencyDivisor
    period_us: int = 0  # Frequency:n
    last_us: int | None = None
    components: tuple[ComponentType, ...] = (ComponentType.C6D,)
    count: int = 0


class QtmServer:
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        body_names: Sequence[str] = (),
        convention: SourceConvention | None = None,
        version: str = "1.25",
    ) -> None:
        self.host = host
        self.port = port
        self.names = list(body_names)
        self.conv = convention or SourceConvention(unit="mm")
        self.version = version
        self._server: asyncio.Server | None = None
        self._clients: dict[asyncio.StreamWriter, _Stream | None] = {}
        self._versions: dict[asyncio.StreamWriter, str] = {}  # protocol version set per client
        self._udp = UdpSender()
        self._last: MocapFrame | None = None
        self.commands: list[str] = []
        self.frames_sent = 0

    async def start(self) -> None:
        if self._server is not None:
            return  # started already (the SITL launch binds it before the emitter runs)
        self._server = await asyncio.start_server(self._handle, self.host, self.port)
        self.port = int(self._server.sockets[0].getsockname()[1])
        await self._udp.start((self.host, 0))

    @property
    def clients(self) -> int:
        return len(self._clients)

    # ------------------------------------------------------------ frames
    def _bodies(self, frame: MocapFrame) -> list[tuple[tuple[float, float, float], Mat3] | None]:
        by_name = {b.name: b for b in frame.bodies}
        out: list[tuple[tuple[float, float, float], Mat3] | None] = []
        for n in self.names:
            b = by_name.get(n)
            if b is None or not b.valid:
                out.append(None)
            else:
                out.append(
                    (
                        self.conv.position_from_world(b.position),
                        self.conv.rotation_from_world(quat_to_matrix(b.quaternion)),
                    )
                )
        return out

    def encode(
        self, frame: MocapFrame, components: tuple[ComponentType, ...] = (ComponentType.C6D,)
    ) -> bytes:
        return encode_data_packet(
            frame.frame_number, frame.timestamp_us, self._bodies(frame), components
        )

    def send(self, frame: MocapFrame) -> None:
        if not self.names:
            self.names = [b.name for b in frame.bodies]
        self._last = frame
        cache: dict[tuple[ComponentType, ...], bytes] = {}
        for w, st in list(self._clients.items()):
            if st is None:
                continue
            st.count += 1
            if st.every > 1 and (st.count - 1) % st.every:
                continue
            if (
                st.period_us
                and st.last_us is not None
                and frame.timestamp_us - st.last_us < st.period_us - 50
            ):
                continue
            st.last_us = frame.timestamp_us
            data = cache.get(st.components)
            if data is None:
                data = cache[st.components] = self.encode(frame, st.components)
            if st.udp is not None:
                self._udp.sendto(data, st.udp)
            elif not w.is_closing():
                w.write(data)
            self.frames_sent += 1

    def inject(self, data: bytes) -> None:
        """Write raw bytes to every connected client (fault injection)."""
        for w in self._clients:
            if not w.is_closing():
                w.write(data)

    def event(self, ev: QtmEvent) -> None:
        self.inject(packet(PacketType.EVENT, bytes([int(ev)])))

    # ------------------------------------------------------------ commands
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._clients[writer] = None
        peer = writer.get_extra_info("peername")
        try:
            writer.write(string_packet(PacketType.COMMAND, WELCOME))
            while True:
                head = await reader.readexactly(HEADER.size)
                size, ptype = HEADER.unpack(head)
                if size < HEADER.size or size > 1 << 20:
                    break
                payload = await reader.readexactly(size - HEADER.size)
                if ptype == PacketType.COMMAND:
                    self._command(writer, parse_string(payload), peer)
                elif ptype == PacketType.XML:
                    writer.write(string_packet(PacketType.COMMAND, "Setting parameters succeeded"))
                await writer.drain()
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            self._clients.pop(writer, None)
            self._versions.pop(writer, None)
            writer.close()
            with contextlib.suppress(OSError, ConnectionError):
                await writer.wait_closed()

    def _command(self, w: asyncio.StreamWriter, text: str, peer: tuple[str, int] | None) -> None:
        self.commands.append(text)
        words = text.split()
        cmd = words[0].lower() if words else ""
        args = [a.lower() for a in words[1:]]

        def reply(s: str) -> None:
            w.write(string_packet(PacketType.COMMAND, s))

        def error(s: str) -> None:
            w.write(string_packet(PacketType.ERROR, s))

        if cmd == "version":
            if args:
                self._versions[w] = words[1]
                reply(f"Version set to {words[1]}")
            else:
                reply(f"Version is {self._versions.get(w, self.version)}")
        elif cmd == "qtmversion":
            reply("QTM Version is 2024.2 (flightapp emulator)")
        elif cmd == "byteorder":
            reply("Byte order is little endian")
        elif cmd == "getstate":
            w.write(packet(PacketType.EVENT, bytes([int(QtmEvent.CAPTURE_STARTED)])))
        elif cmd == "getparameters":
            if not args or not ({"6d", "all"} & set(args)):
                error("Parse error")
            else:
                version = self._versions.get(w, self.version)
                w.write(string_packet(PacketType.XML, parameters_xml(self.names, version)))
        elif cmd in ("takecontrol", "releasecontrol"):
            reply("You are now master" if cmd == "takecontrol" else "You are now a regular client")
        elif cmd == "getcurrentframe":
            if self._last is None:
                w.write(packet(PacketType.NO_MORE_DATA, b""))
            else:
                comps = _components(args)
                if comps is None:
                    error("Parse error")
                else:
                    w.write(self.encode(self._last, comps))
        elif cmd == "streamframes":
            self._stream(w, args, peer, error)
        else:
            error("Parse error")

    def _stream(
        self, w: asyncio.StreamWriter, args: list[str], peer: tuple[str, int] | None, error: object
    ) -> None:
        assert callable(error)
        if args[:1] == ["stop"]:
            self._clients[w] = None
            return
        st = _Stream(w)
        names: list[str] = []
        for a in args:
            if a == "allframes":
                pass
            elif a.startswith("frequency:"):
                try:
                    st.period_us = round(1e6 / float(a.split(":", 1)[1]))
                except (ValueError, ZeroDivisionError):
                    error("Parse error")
                    return
            elif a.startswith("frequencydivisor:"):
                try:
                    st.every = max(1, int(a.split(":", 1)[1]))
                except ValueError:
                    error("Parse error")
                    return
            elif a.startswith("udp"):
                parts = a.split(":")
                try:
                    if len(parts) == 2:
                        st.udp = (str(peer[0]) if peer else "127.0.0.1", int(parts[1]))
                    elif len(parts) == 3:
                        st.udp = (parts[1], int(parts[2]))
                    else:
                        raise ValueError(a)
                except ValueError:
                    error("Parse error")
                    return
            else:
                names.append(a)
        comps = _components(names)
        if comps is None:
            error("Unknown component" if names else "Parse error")
            return
        st.components = comps
        self._clients[w] = st

    async def close(self) -> None:
        for w in list(self._clients):
            w.close()
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
            self._server = None
        self._udp.close()


def _components(names: Sequence[str]) -> tuple[ComponentType, ...] | None:
    """The requested components in request order (3D ones carry no markers), or None when none is
    a 6D component or one is unknown."""
    try:
        comps = tuple(dict.fromkeys(COMPONENT_NAMES[n] for n in names))
    except KeyError:
        return None
    if not any(c not in (ComponentType.C3D, ComponentType.C3D_NO_LABELS) for c in comps):
        return None
    return comps
