"""Qualisys Track Manager (QTM) real-time protocol, version 1.x: our own client for 6DOF bodies.

The protocol (Qualisys, "QTM Real-time Server Protocol Documentation", versions 1.2x):

- TCP to the QTM host, port 22223 (the little-endian server; 22222 is the legacy big-endian one).
- Every packet: header <I I> = size (bytes, header included), type; then the payload.
  Types: 0 error, 1 command, 2 XML, 3 data, 4 no more data, 5 C3D file, 6 event, 7 discover,
  8 QTM file. Command, error and XML payloads are NUL-terminated ASCII strings.
- On connect the server sends the command string "QTM RT Interface connected".
- The client sends commands as command packets: "Version 1.25" (answer "Version set to 1.25"),
  "GetParameters 6D" (answer: an XML packet whose <The_6D> lists each <Body> with its <Name>, in the
  order of the data), "StreamFrames AllFrames|Frequency:n [UDP[:addr]:port] 6D" (no answer: data
  packets follow, on the TCP connection or as UDP datagrams to the given port), "StreamFrames Stop".
- Data packet payload: <q I I> = timestamp [us, QTM's capture clock], frame number, component
  count; then each component <I I> = size (its 8-byte header included), type, and its data.
  6D (type 5): <I H H> = body count, 2D drop rate, 2D out-of-sync rate; per body 12 x float32:
  x, y, z [mm], then the 3 x 3 rotation matrix, column by column (r11 r21 r31 r12 ...), body ->
  QTM global. 6D + residual (type 11): the same plus one float32 residual per body. A body QTM
  does not track is sent as NaN.
- Event packet payload: one byte, the event number (e.g. 12 = QTM shutting down).

The protocol gives no capture-to-send latency: frames carry latency 0 (unknown). Positions and
rotations are in QTM's global frame (z up, mm by default); `SourceConvention` converts them.

Strictness: a data packet whose sizes do not add up, with an unknown body count, infinities or a
rotation matrix that is not a rotation, is rejected with a reason (ProtocolError) and counted by
the receiver; a corrupt TCP stream (impossible packet size) drops the connection and reconnects.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from flightapp.mocap.conventions import (
    Mat3,
    SourceConvention,
    matrix_to_euler_xyz,
    matrix_to_quat,
    orthonormal_error,
)
from flightapp.mocap.receiver import MocapReceiver, ProtocolError
from flightapp.mocap.wire import MocapFrame, RigidBodyPose

log = logging.getLogger(__name__)

DEFAULT_PORT = 22223
PROTOCOL_VERSION = "1.25"
HEADER = struct.Struct("<II")
DATA_HEADER = struct.Struct("<qII")
COMPONENT_HEADER = struct.Struct("<II")
SIXD_HEADER = struct.Struct("<IHH")
SIXD_BODY = struct.Struct("<12f")
SIXD_RES_BODY = struct.Struct("<13f")
MAX_PACKET = 1 << 24  # a size beyond this is a corrupt stream
MAX_BODIES = 1024
ROTATION_TOL = 1e-3
WELCOME = "QTM RT Interface connected"


class PacketType(IntEnum):
    ERROR = 0
    COMMAND = 1
    XML = 2
    DATA = 3
    NO_MORE_DATA = 4
    C3D_FILE = 5
    EVENT = 6
    DISCOVER = 7
    QTM_FILE = 8


class ComponentType(IntEnum):
    C3D = 1
    C3D_NO_LABELS = 2
    C6D = 5
    C6D_EULER = 6
    C6D_RESIDUAL = 11
    C6D_EULER_RESIDUAL = 12


# StreamFrames / GetCurrentFrame component names (lower case) -> type, for the emulator
COMPONENT_NAMES: dict[str, ComponentType] = {
    "3d": ComponentType.C3D,
    "3dnolabels": ComponentType.C3D_NO_LABELS,
    "6d": ComponentType.C6D,
    "6deuler": ComponentType.C6D_EULER,
    "6dres": ComponentType.C6D_RESIDUAL,
    "6deulerres": ComponentType.C6D_EULER_RESIDUAL,
}


class QtmEvent(IntEnum):
    CONNECTED = 1
    CONNECTION_CLOSED = 2
    CAPTURE_STARTED = 3
    CAPTURE_STOPPED = 4
    CAMERA_SETTINGS_CHANGED = 11
    QTM_SHUTTING_DOWN = 12


# ------------------------------------------------------------------ packets
def packet(ptype: PacketType, payload: bytes) -> bytes:
    return HEADER.pack(HEADER.size + len(payload), int(ptype)) + payload


def string_packet(ptype: PacketType, text: str) -> bytes:
    return packet(ptype, text.encode("ascii") + b"\x00")


def parse_string(payload: bytes) -> str:
    end = payload.find(b"\x00")
    raw = payload if end < 0 else payload[:end]
    return raw.decode("ascii", errors="replace")


def body_names_from_xml(xml_text: str) -> tuple[str, ...]:
    """The 6DOF body names, in data order, from a GetParameters 6D answer."""
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as exc:
        raise ProtocolError("bad_xml", str(exc)) from None
    six = root.find("The_6D")
    if six is None:
        raise ProtocolError("bad_xml", "no The_6D element")
    names = []
    for body in six.findall("Body"):
        name = body.findtext("Name")
        if name is None:
            raise ProtocolError("bad_xml", "Body without Name")
        names.append(name.strip())
    return tuple(names)


def parameters_xml(names: Sequence[str], version: str = PROTOCOL_VERSION) -> str:
    """The <The_6D> parameters for `names` (what the emulator answers to GetParameters 6D), in the
    layout of the client's protocol `version`: from 1.21 each <Body> has Name, Enabled, Color;
    up to 1.20 a <Bodies> count, each <Body> with Name, RGBColor and its points, and QTM's default
    Euler definition (the layout the C++ SDK reads for those versions)."""
    root = ET.Element(f"QTM_Parameters_Ver_{version}")
    six = ET.SubElement(root, "The_6D")
    if _version_tuple(version) >= (1, 21):
        for n in names:
            b = ET.SubElement(six, "Body")
            ET.SubElement(b, "Name").text = n
            ET.SubElement(b, "Enabled").text = "true"
            ET.SubElement(b, "Color", R="255", G="0", B="0")
        ET.SubElement(six, "Euler")
        return ET.tostring(root, encoding="unicode")
    ET.SubElement(six, "Bodies").text = str(len(names))
    for n in names:
        b = ET.SubElement(six, "Body")
        ET.SubElement(b, "Name").text = n
        ET.SubElement(b, "RGBColor").text = "255"
        for x, y in ((50.0, 0.0), (-25.0, 43.3), (-25.0, -43.3)):  # a marker triangle [mm]
            pt = ET.SubElement(b, "Point")
            ET.SubElement(pt, "X").text = f"{x:g}"
            ET.SubElement(pt, "Y").text = f"{y:g}"
            ET.SubElement(pt, "Z").text = "0"
    euler = ET.SubElement(six, "Euler")
    for tag, axis in (("First", "X"), ("Second", "Y"), ("Third", "Z")):
        ET.SubElement(euler, tag).text = axis
    return ET.tostring(root, encoding="unicode")


def _version_tuple(version: str) -> tuple[int, int]:
    """'1.19' -> (1, 19); anything unparsable counts as the current layout (1.21 and later)."""
    try:
        major, minor = version.split(".", 1)
        return int(major), int(minor)
    except ValueError:
        return (1, 25)


Body6D = tuple[tuple[float, float, float], Mat3] | None


def encode_6d_packet(
    frame_number: int,
    timestamp_us: int,
    bodies: Sequence[Body6D],
    residual: bool = False,
) -> bytes:
    """A data packet with one 6D component. bodies[k]: (position [source unit], rotation matrix
    body -> source global) or None for a body not tracked (sent as NaN)."""
    ctype = ComponentType.C6D_RESIDUAL if residual else ComponentType.C6D
    return encode_data_packet(frame_number, timestamp_us, bodies, (ctype,))


def encode_component(ctype: ComponentType, bodies: Sequence[Body6D]) -> bytes:
    """One component (its 8-byte header included). 6D: position then the rotation matrix column by
    column; 6D Euler: position then QTM's default Euler angles in degrees (rotated axes X, Y, Z:
    R = Rx(a1) Ry(a2) Rz(a3)); residual variants add one float; 3D components carry no markers
    (the emulator tracks rigid bodies only). Untracked bodies are NaN."""
    nan = float("nan")
    if ctype in (ComponentType.C3D, ComponentType.C3D_NO_LABELS):
        comp = SIXD_HEADER.pack(0, 0, 0)  # marker count, 2D drop rate, out-of-sync rate
    else:
        euler = ctype in (ComponentType.C6D_EULER, ComponentType.C6D_EULER_RESIDUAL)
        residual = ctype in (ComponentType.C6D_RESIDUAL, ComponentType.C6D_EULER_RESIDUAL)
        width = (6 if euler else 12) + (1 if residual else 0)
        fmt = struct.Struct(f"<{width}f")
        parts = [SIXD_HEADER.pack(len(bodies), 0, 0)]
        for b in bodies:
            if b is None:
                vals = [nan] * width
            else:
                p, r = b
                if euler:
                    rot = [math.degrees(a) for a in matrix_to_euler_xyz(r)]
                else:
                    rot = [r[row][col] for col in range(3) for row in range(3)]
                vals = [p[0], p[1], p[2], *rot] + ([0.5] if residual else [])
            parts.append(fmt.pack(*vals))
        comp = b"".join(parts)
    return COMPONENT_HEADER.pack(COMPONENT_HEADER.size + len(comp), int(ctype)) + comp


def encode_data_packet(
    frame_number: int,
    timestamp_us: int,
    bodies: Sequence[Body6D],
    components: Sequence[ComponentType],
) -> bytes:
    """A data packet with the given components, in that order."""
    comps = b"".join(encode_component(c, bodies) for c in components)
    head = DATA_HEADER.pack(timestamp_us, frame_number & 0xFFFFFFFF, len(components))
    return packet(PacketType.DATA, head + comps)


def decode_data_payload(payload: bytes, names: Sequence[str], conv: SourceConvention) -> MocapFrame:
    """A data packet's payload (after the 8-byte header) -> world-frame frame. Strict."""
    if len(payload) < DATA_HEADER.size:
        raise ProtocolError("too_short", f"{len(payload)} bytes")
    ts, fnum, ncomp = DATA_HEADER.unpack_from(payload, 0)
    pos = DATA_HEADER.size
    bodies: list[RigidBodyPose] | None = None
    for _ in range(ncomp):
        if pos + COMPONENT_HEADER.size > len(payload):
            raise ProtocolError("bad_length", "component header past the end")
        csize, ctype = COMPONENT_HEADER.unpack_from(payload, pos)
        if csize < COMPONENT_HEADER.size or pos + csize > len(payload):
            raise ProtocolError("bad_length", f"component size {csize}")
        if ctype in (ComponentType.C6D, ComponentType.C6D_RESIDUAL):
            if bodies is not None:
                raise ProtocolError("duplicate_component", "two 6D components")
            bodies = _decode_6d(
                payload[pos + COMPONENT_HEADER.size : pos + csize],
                ctype == ComponentType.C6D_RESIDUAL,
                names,
                conv,
            )
        pos += csize
    if pos != len(payload):
        raise ProtocolError("bad_length", f"{len(payload) - pos} bytes after the components")
    if bodies is None:
        raise ProtocolError("no_6d", "data packet without a 6D component")
    return MocapFrame(fnum, ts, 0, tuple(bodies))


def _decode_6d(
    data: bytes, residual: bool, names: Sequence[str], conv: SourceConvention
) -> list[RigidBodyPose]:
    if len(data) < SIXD_HEADER.size:
        raise ProtocolError("bad_length", "6D component too short")
    count, _drop, _oos = SIXD_HEADER.unpack_from(data, 0)
    fmt = SIXD_RES_BODY if residual else SIXD_BODY
    if count > MAX_BODIES or len(data) != SIXD_HEADER.size + count * fmt.size:
        raise ProtocolError("bad_length", f"{len(data)} bytes for {count} bodies")
    if count != len(names):
        raise ProtocolError("body_count", f"{count} bodies, parameters list {len(names)}")
    out: list[RigidBodyPose] = []
    for k in range(count):
        vals = fmt.unpack_from(data, SIXD_HEADER.size + k * fmt.size)
        v12 = vals[:12]
        if any(math.isnan(v) for v in v12):
            out.append(RigidBodyPose(k + 1, names[k], (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), False))
            continue
        if not all(math.isfinite(v) for v in v12):
            raise ProtocolError("non_finite", f"body {names[k]!r}")
        m = v12[3:]
        r: Mat3 = ((m[0], m[3], m[6]), (m[1], m[4], m[7]), (m[2], m[5], m[8]))  # column-major
        if orthonormal_error(r) > ROTATION_TOL:
            raise ProtocolError("bad_rotation", f"body {names[k]!r}")
        p = conv.position_to_world(v12[:3])
        q = matrix_to_quat(conv.rotation_to_world(r))
        out.append(RigidBodyPose(k + 1, names[k], p, q, True))
    return out


def decode_packet_header(head: bytes) -> tuple[int, PacketType]:
    size, ptype = HEADER.unpack(head)
    if size < HEADER.size or size > MAX_PACKET:
        raise ProtocolError("bad_size", str(size))
    try:
        return size, PacketType(ptype)
    except ValueError:
        raise ProtocolError("bad_type", str(ptype)) from None


# ------------------------------------------------------------------ client
@dataclass(slots=True)
class QtmStatus:
    connected: bool = False
    connects: int = 0
    server_errors: int = 0
    events: int = 0
    last_error: str = ""
    body_names: tuple[str, ...] = ()


class QtmClient:
    """Connects to QTM, reads the 6DOF body names, streams 6D frames into `receiver`; reconnects.

    transport "tcp": frames arrive on the command connection (no loss, in order); "udp": QTM sends
    each frame as a datagram to `receiver`'s UDP socket (opened by the caller; newest wins,
    late/duplicate ones counted stale) and the TCP connection only carries commands.
    """

    def __init__(
        self,
        receiver: MocapReceiver,
        host: str,
        port: int = DEFAULT_PORT,
        convention: SourceConvention | None = None,
        rate_hz: float | None = None,
        udp_port: int | None = None,
        reconnect_s: float = 1.0,
        timeout_s: float = 5.0,
    ) -> None:
        self.receiver = receiver
        self.host = host
        self.port = port
        self.conv = convention or SourceConvention(unit="mm")
        self.rate_hz = rate_hz
        self.udp_port = udp_port
        self.reconnect_s = reconnect_s
        self.timeout_s = timeout_s
        self.status = QtmStatus()
        self._names: tuple[str, ...] = ()
        if udp_port is not None:
            receiver.decoder = self.decode_datagram

    def stream_command(self) -> str:
        rate = "AllFrames" if self.rate_hz is None else f"Frequency:{self.rate_hz:g}"
        udp = "" if self.udp_port is None else f" UDP:{self.udp_port}"
        return f"StreamFrames {rate}{udp} 6D"

    def decode_datagram(self, data: bytes) -> MocapFrame | None:
        """UDP transport: one datagram = one whole packet (header included)."""
        if len(data) < HEADER.size:
            raise ProtocolError("too_short", f"{len(data)} bytes")
        size, ptype = decode_packet_header(data[: HEADER.size])
        if size != len(data):
            raise ProtocolError("bad_length", f"size {size} in a {len(data)}-byte datagram")
        if ptype is not PacketType.DATA:
            return None
        if not self._names:
            raise ProtocolError("no_parameters", "data before the 6D parameters")
        return decode_data_payload(data[HEADER.size :], self._names, self.conv)

    async def run(self) -> None:
        """Connect, stream, and reconnect after any loss, until cancelled."""
        while True:
            try:
                await self._session()
            except (OSError, asyncio.IncompleteReadError, TimeoutError) as exc:
                self.status.last_error = f"{type(exc).__name__}: {exc}"
                log.warning("qtm %s:%d: %s", self.host, self.port, self.status.last_error)
            except ProtocolError as exc:
                self.receiver.reject(exc.reason)
                self.status.last_error = str(exc)
                log.warning("qtm %s:%d: corrupt stream: %s", self.host, self.port, exc)
            self.status.connected = False
            await asyncio.sleep(self.reconnect_s)

    async def _session(self) -> None:
        reader, writer = await asyncio.wait_for(
            asyncio.open_connection(self.host, self.port), self.timeout_s
        )
        try:
            self.status.connects += 1
            ptype, payload = await self._read(reader)
            if ptype is not PacketType.COMMAND or parse_string(payload) != WELCOME:
                raise ProtocolError("bad_welcome", parse_string(payload))
            answer = await self._command(reader, writer, f"Version {PROTOCOL_VERSION}")
            if not answer.startswith("Version set to"):
                raise ProtocolError("bad_version", answer)
            xml_text = await self._command(reader, writer, "GetParameters 6D", PacketType.XML)
            self._names = body_names_from_xml(xml_text)
            self.status.body_names = self._names
            writer.write(string_packet(PacketType.COMMAND, self.stream_command()))
            await writer.drain()
            self.status.connected = True
            log.info("qtm %s:%d: streaming 6D bodies %s", self.host, self.port, list(self._names))
            while True:
                ptype, payload = await self._read(reader)
                self._dispatch(ptype, payload)
        finally:
            writer.close()
            with contextlib.suppress(OSError, asyncio.CancelledError):
                await writer.wait_closed()

    def _dispatch(self, ptype: PacketType, payload: bytes) -> None:
        rx = self.receiver
        rx.counters.datagrams += 1
        if ptype is PacketType.DATA:
            try:
                frame = decode_data_payload(payload, self._names, self.conv)
            except ProtocolError as exc:
                rx.reject(exc.reason)
                return
            rx.accept(frame)
        elif ptype is PacketType.ERROR:
            self.status.server_errors += 1
            self.status.last_error = parse_string(payload)
            rx.reject("server_error")
        else:
            if ptype is PacketType.EVENT:
                self.status.events += 1
                if payload[:1] == bytes([QtmEvent.QTM_SHUTTING_DOWN]):
                    log.warning("qtm: QTM is shutting down")
            rx.counters.control += 1

    async def _read(self, reader: asyncio.StreamReader) -> tuple[PacketType, bytes]:
        head = await reader.readexactly(HEADER.size)
        size, ptype = decode_packet_header(head)
        payload = await reader.readexactly(size - HEADER.size)
        return ptype, payload

    async def _command(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        cmd: str,
        expect: PacketType = PacketType.COMMAND,
    ) -> str:
        writer.write(string_packet(PacketType.COMMAND, cmd))
        await writer.drain()
        while True:
            ptype, payload = await asyncio.wait_for(self._read(reader), self.timeout_s)
            if ptype is PacketType.ERROR:
                raise ProtocolError("command_refused", f"{cmd!r}: {parse_string(payload)}")
            if ptype is expect:
                return parse_string(payload)
            # events may arrive at any time; anything else before the answer is ignored
            self.receiver.counters.control += 1
