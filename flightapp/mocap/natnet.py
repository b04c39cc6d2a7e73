"""OptiTrack NatNet (Motive), versions 3.0 to 4.1: our own client and decoder for rigid bodies.

The protocol (OptiTrack NatNet SDK: "NatNet: Data Packet Format", PacketClient / NatNetClient
samples), all little-endian, over UDP:

- Every message: <H H> = message id, payload size (bytes after these 4); then the payload.
  Ids: 0 connect, 1 server info, 2 request, 3 response, 4 request model definitions, 5 model
  definitions, 6 request frame, 7 frame of data, 8 message string, 9 disconnect, 10 keep-alive,
  100 unrecognized request.
- The client sends "connect" (payload "Ping\\0") to the server's command port (1510); the server
  answers "server info" to the sender: app name char[256], app version u8[4], NatNet version u8[4],
  then (3.0+) the high-resolution clock frequency u64 [ticks/s], data port u16, multicast u8,
  multicast group u8[4].
- Frames go to the multicast group (default 239.255.42.99) on the data port (1511) or, in unicast,
  to the address the client's connect came from (the client then sends keep-alives).
- Model definitions: count i32; per data set: type i32 (0 marker set, 1 rigid body, 2 skeleton,
  3 force plate, 4 device, 5 camera, 6 asset), (4.1+) its size in bytes i32, then its data. A rigid
  body: name (NUL-terminated), id i32, parent id i32, offset 3 x f32, marker count n i32, n x 3 f32
  positions, n x i32 active labels, (4.0+) n marker names.
- Frame of data: frame number i32; then sections, each count i32 and (4.1+) size i32 in bytes:
  marker sets (name, n, n x 3 f32), unlabeled markers (3 x f32), rigid bodies (id i32, position
  3 x f32, quaternion qx qy qz qw 4 x f32, mean marker error f32, params i16 with bit 0 = tracking
  valid), skeletons (id, rigid-body count, rigid bodies), (4.1+) assets, labeled markers (id i32,
  3 x f32, size f32, params i16, residual f32), force plates and devices (id, channel count, per
  channel: frame count and f32 values); the suffix: timecode u32, sub-timecode u32, timestamp f64
  [s], camera mid-exposure, data received and transmit stamps u64 [clock ticks], (4.1+) precision
  timestamp seconds u32 and fraction u32, params i16 (bit 0 recording, bit 1 tracked models
  changed); an optional end-of-data tag i32.

Source time = mid-exposure stamp / clock frequency; latency = (transmit - mid-exposure) / clock
frequency, both from the server's clock (3.0+). Motive streams metres, y up by default (Motive's
"Up Axis" setting); `SourceConvention` converts. Rigid bodies are named from the model
definitions; a mission can also select one by id as "#N".
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum

from flightapp.mocap.conventions import SourceConvention, matrix_to_quat, quat_to_matrix
from flightapp.mocap.receiver import MocapReceiver, ProtocolError
from flightapp.mocap.wire import MocapFrame, RigidBodyPose

log = logging.getLogger(__name__)

COMMAND_PORT = 1510
DATA_PORT = 1511
MULTICAST_GROUP = "239.255.42.99"
SUPPORTED = ((3, 0), (3, 1), (4, 0), (4, 1))
HEADER = struct.Struct("<HH")
RIGID_BODY = struct.Struct("<i3f4ffh")  # 38 bytes
SERVER_INFO = struct.Struct("<256s4B4BQHB4B")
QUAT_NORM_TOL = 1e-3


class MsgId(IntEnum):
    CONNECT = 0
    SERVERINFO = 1
    REQUEST = 2
    RESPONSE = 3
    REQUEST_MODELDEF = 4
    MODELDEF = 5
    REQUEST_FRAMEOFDATA = 6
    FRAMEOFDATA = 7
    MESSAGESTRING = 8
    DISCONNECT = 9
    KEEPALIVE = 10
    UNRECOGNIZED_REQUEST = 100


def message(msg: MsgId, payload: bytes = b"") -> bytes:
    return HEADER.pack(int(msg), len(payload)) + payload


def parse_version(text: str) -> tuple[int, int]:
    parts = text.split(".")
    try:
        v = (int(parts[0]), int(parts[1]) if len(parts) > 1 else 0)
    except ValueError:
        raise ProtocolError("bad_version", text) from None
    if v not in SUPPORTED:
        raise ProtocolError("unsupported_version", text)
    return v


@dataclass(frozen=True, slots=True)
class ServerInfo:
    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int
    data_port: int
    multicast: bool
    multicast_group: str


def encode_server_info(info: ServerInfo) -> bytes:
    g = [int(x) for x in info.multicast_group.split(".")]
    return message(
        MsgId.SERVERINFO,
        SERVER_INFO.pack(
            info.app_name.encode("ascii")[:255],
            *info.app_version,
            *info.natnet_version,
            info.clock_hz,
            info.data_port,
            1 if info.multicast else 0,
            *g,
        ),
    )


def decode_server_info(payload: bytes) -> ServerInfo:
    if len(payload) < SERVER_INFO.size:
        raise ProtocolError("too_short", f"server info {len(payload)} bytes")
    v = SERVER_INFO.unpack_from(payload, 0)
    name = v[0].split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return ServerInfo(
        name,
        (v[1], v[2], v[3], v[4]),
        (v[5], v[6], v[7], v[8]),
        v[9],
        v[10],
        bool(v[11]),
        ".".join(str(x) for x in v[12:16]),
    )


# ------------------------------------------------------------------ a bounds-checked reader
class _Reader:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.buf):
            raise ProtocolError("truncated", f"need {n} bytes at {self.pos} of {len(self.buf)}")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, s: struct.Struct) -> tuple[object, ...]:
        return s.unpack(self.take(s.size))

    def i32(self) -> int:
        v: int = struct.unpack("<i", self.take(4))[0]
        return v

    def count(self, limit: int = 1_000_000) -> int:
        n = self.i32()
        if n < 0 or n > limit:
            raise ProtocolError("bad_count", str(n))
        return n

    def string(self) -> str:
        end = self.buf.find(b"\x00", self.pos)
        if end < 0:
            raise ProtocolError("truncated", "unterminated string")
        raw = self.buf[self.pos : end]
        self.pos = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("bad_name", repr(raw)) from None

    def skip(self, n: int) -> None:
        self.take(n)


# ------------------------------------------------------------------ model definitions
def decode_modeldef(payload: bytes, version: tuple[int, int]) -> dict[int, str]:
    """Rigid-body id -> name. Data sets of other types are skipped (by size from 4.1 on)."""
    r = _Reader(payload)
    out: dict[int, str] = {}
    for _ in range(r.count(10_000)):
        dtype = r.i32()
        size = r.count(len(payload)) if version >= (4, 1) else None
        start = r.pos
        if dtype == 1:
            name = r.string()
            rb_id = r.i32()
            r.skip(4 + 12)  # parent id, offset
            n = r.count(10_000)
            r.skip(12 * n + 4 * n)
            if version >= (4, 0):
                for _ in range(n):
                    r.string()
            out[rb_id] = name
        elif dtype == 0 and size is None:
            r.string()
            for _ in range(r.count(10_000)):
                r.string()
        elif size is None:
            raise ProtocolError("unsupported_dataset", f"type {dtype} before NatNet 4.1")
        if size is not None:
            if r.pos - start > size:
                raise ProtocolError("bad_length", f"data set of type {dtype}")
            r.pos = start + size
    return out


def encode_modeldef(bodies: Sequence[tuple[int, str]], version: tuple[int, int]) -> bytes:
    parts = [struct.pack("<i", len(bodies))]
    for rb_id, name in bodies:
        d = name.encode("utf-8") + b"\x00" + struct.pack("<ii3f", rb_id, -1, 0.0, 0.0, 0.0)
        d += struct.pack("<i", 0)  # no markers
        parts.append(struct.pack("<i", 1))
        if version >= (4, 1):
            parts.append(struct.pack("<i", len(d)))
        parts.append(d)
    return message(MsgId.MODELDEF, b"".join(parts))


# ------------------------------------------------------------------ frames
@dataclass(frozen=True, slots=True)
class NatNetBody:
    id: int
    position: tuple[float, float, float]  # source frame and unit
    quaternion_xyzw: tuple[float, float, float, float]
    valid: bool
    error: float = 0.0


def encode_frame(
    frame_number: int,
    bodies: Sequence[NatNetBody],
    version: tuple[int, int],
    timestamp_s: float,
    clock_hz: int,
    latency_s: float,
) -> bytes:
    """A frame of data with rigid bodies only (the other sections empty)."""
    v41 = version >= (4, 1)

    def section(count: int, data: bytes = b"") -> bytes:
        return struct.pack("<i", count) + (struct.pack("<i", len(data)) if v41 else b"") + data

    rbs = b"".join(
        RIGID_BODY.pack(b.id, *b.position, *b.quaternion_xyzw, b.error, 1 if b.valid else 0)
        for b in bodies
    )
    mid = round(timestamp_s * clock_hz)
    tx = mid + round(latency_s * clock_hz)
    body = struct.pack("<i", frame_number)
    body += section(0) + section(0) + section(len(bodies), rbs) + section(0)
    if v41:
        body += section(0)  # assets
    body += section(0) + section(0) + section(0)  # labeled markers, force plates, devices
    body += struct.pack("<IIdQQQ", 0, 0, timestamp_s, mid, (mid + tx) // 2, tx)
    if v41:
        secs = math.floor(timestamp_s)
        body += struct.pack("<II", secs, round((timestamp_s - secs) * 2**32) & 0xFFFFFFFF)
    body += struct.pack("<h", 0)
    return message(MsgId.FRAMEOFDATA, body)


def _skip_section(r: _Reader, v41: bool, per_item: int | None, parse: object = None) -> None:
    n = r.count()
    if v41:
        size = r.count(len(r.buf))
        r.skip(size)
        return
    if per_item is not None:
        r.skip(n * per_item)
        return
    assert callable(parse)
    for _ in range(n):
        parse(r)


def _skip_marker_set(r: _Reader) -> None:
    r.string()
    r.skip(12 * r.count())


def _skip_skeleton(r: _Reader) -> None:
    r.skip(4)
    r.skip(RIGID_BODY.size * r.count())


def _skip_channels(r: _Reader) -> None:
    r.skip(4)
    for _ in range(r.count()):
        r.skip(4 * r.count())


def decode_frame_payload(
    payload: bytes,
    version: tuple[int, int],
    clock_hz: int,
    names: dict[int, str],
    conv: SourceConvention,
) -> MocapFrame:
    v41 = version >= (4, 1)
    r = _Reader(payload)
    fnum = r.i32()
    _skip_section(r, v41, None, _skip_marker_set)
    _skip_section(r, v41, 12)
    n = r.count(100_000)
    if v41:
        size = r.count(len(payload))
        if size != n * RIGID_BODY.size:
            raise ProtocolError("bad_length", f"rigid-body section {size} bytes for {n}")
    bodies: list[RigidBodyPose] = []
    seen: set[int] = set()
    for _ in range(n):
        rb_id, x, y, z, qx, qy, qz, qw, _err, params = r.unpack(RIGID_BODY)
        assert isinstance(rb_id, int)
        assert isinstance(params, int)
        if rb_id in seen:
            raise ProtocolError("duplicate_id", str(rb_id))
        seen.add(rb_id)
        vals = [float(v) for v in (x, y, z, qx, qy, qz, qw)]  # type: ignore[arg-type]
        valid = bool(params & 0x1)
        name = names.get(rb_id, "")
        if not valid:
            bodies.append(RigidBodyPose(rb_id, name, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), False))
            continue
        if not all(math.isfinite(v) for v in vals):
            raise ProtocolError("non_finite", f"rigid body {rb_id}")
        qn = math.sqrt(sum(v * v for v in vals[3:]))
        if abs(qn - 1.0) > QUAT_NORM_TOL:
            raise ProtocolError("bad_quaternion", f"rigid body {rb_id}: |q| = {qn:.6f}")
        q = (vals[6] / qn, vals[3] / qn, vals[4] / qn, vals[5] / qn)
        p = conv.position_to_world(vals[:3])
        qw_ = matrix_to_quat(conv.rotation_to_world(quat_to_matrix(q)))
        bodies.append(RigidBodyPose(rb_id, name, p, qw_, True))
    _skip_section(r, v41, None, _skip_skeleton)
    if v41:
        _skip_section(r, v41, None)
    _skip_section(r, v41, 26 if version >= (3, 0) else 22)
    _skip_section(r, v41, None, _skip_channels)
    _skip_section(r, v41, None, _skip_channels)
    _tc, _tcs, ts, mid, _rcv, tx = r.unpack(struct.Struct("<IIdQQQ"))
    if v41:
        r.skip(8)
    r.skip(2)
    if len(payload) - r.pos not in (0, 4):  # an end-of-data tag may follow
        raise ProtocolError("bad_length", f"{len(payload) - r.pos} bytes after the frame")
    assert isinstance(mid, int)
    assert isinstance(tx, int)
    assert isinstance(ts, float)
    if clock_hz > 0 and mid > 0:
        t_us = round(mid * 1e6 / clock_hz)
        lat_us = max(0, round((tx - mid) * 1e6 / clock_hz))
    else:
        # ts * 1e6 overflows to inf for ts > ~1.8e302 (fuzzing): round(inf) raises
        t_us = round(ts * 1e6) if math.isfinite(ts * 1e6) and ts >= 0 else 0
        lat_us = 0
    return MocapFrame(fnum, t_us, lat_us, tuple(bodies))


class NatNetDecoder:
    """Stateful datagram decoder: learns the version and clock from server info and the names from
    model definitions; frames before the version is known are rejected (`no_server_info`)."""

    def __init__(self, conv: SourceConvention, version: tuple[int, int] | None = None) -> None:
        self.conv = conv
        self.version = version
        self.clock_hz = 0
        self.names: dict[int, str] = {}
        self.server: ServerInfo | None = None

    def __call__(self, data: bytes) -> MocapFrame | None:
        if len(data) < HEADER.size:
            raise ProtocolError("too_short", f"{len(data)} bytes")
        mid, size = HEADER.unpack_from(data, 0)
        if size != len(data) - HEADER.size:
            raise ProtocolError("bad_length", f"payload size {size} in a {len(data)}-byte datagram")
        payload = data[HEADER.size :]
        if mid == MsgId.FRAMEOFDATA:
            if self.version is None:
                raise ProtocolError("no_server_info", "frame before server info")
            return decode_frame_payload(payload, self.version, self.clock_hz, self.names, self.conv)
        if mid == MsgId.SERVERINFO:
            info = decode_server_info(payload)
            v = (info.natnet_version[0], info.natnet_version[1])
            if v not in SUPPORTED:
                raise ProtocolError("unsupported_version", f"{v[0]}.{v[1]}")
            self.server, self.version, self.clock_hz = info, v, info.clock_hz
            return None
        if mid == MsgId.MODELDEF:
            if self.version is None:
                raise ProtocolError("no_server_info", "model definitions before server info")
            self.names.update(decode_modeldef(payload, self.version))
            return None
        if mid in set(MsgId):
            return None
        raise ProtocolError("bad_message_id", str(mid))


# ------------------------------------------------------------------ client
class _Forward(asyncio.DatagramProtocol):
    def __init__(self, receiver: MocapReceiver) -> None:
        self.receiver = receiver

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.receiver.datagram_received(data, addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("natnet socket: %s", exc)


@dataclass(slots=True)
class NatNetStatus:
    requests: int = 0
    transports: list[asyncio.DatagramTransport] = field(default_factory=list)


class NatNetClient:
    """Talks to Motive's command port, receives frames by multicast (group given) or unicast."""

    def __init__(
        self,
        receiver: MocapReceiver,
        server: str,
        command_port: int = COMMAND_PORT,
        data_port: int = DATA_PORT,
        multicast_group: str | None = MULTICAST_GROUP,
        local: str = "0.0.0.0",
        convention: SourceConvention | None = None,
        version: tuple[int, int] | None = None,
        keepalive_s: float = 1.0,
    ) -> None:
        self.receiver = receiver
        self.server = server
        self.command_port = command_port
        self.data_port = data_port
        self.group = multicast_group
        self.local = local
        self.decoder = NatNetDecoder(convention or SourceConvention(("x", "-z", "y"), "m"), version)
        receiver.decoder = self.decoder
        self.keepalive_s = keepalive_s
        self.status = NatNetStatus()
        self._cmd: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None

    @property
    def server_info(self) -> ServerInfo | None:
        return self.decoder.server

    async def open(self) -> int:
        """Open the sockets and start the handshake task; returns the port frames arrive on."""
        loop = asyncio.get_running_loop()
        cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        cmd_sock.setblocking(False)
        cmd_sock.bind((self.local if self.group is None else "", 0))
        t, _ = await loop.create_datagram_endpoint(lambda: _Forward(self.receiver), sock=cmd_sock)
        self._cmd = t
        self.status.transports.append(t)
        port = int(cmd_sock.getsockname()[1])
        if self.group is not None:
            ds = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            ds.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ds.setblocking(False)
            ds.bind(("", self.data_port))
            iface = "0.0.0.0" if self.local in ("", "0.0.0.0") else self.local
            ds.setsockopt(
                socket.IPPROTO_IP,
                socket.IP_ADD_MEMBERSHIP,
                socket.inet_aton(self.group) + socket.inet_aton(iface),
            )
            dt, _ = await loop.create_datagram_endpoint(lambda: _Forward(self.receiver), sock=ds)
            self.status.transports.append(dt)
            port = int(ds.getsockname()[1])
        self._task = asyncio.create_task(self._handshake(), name="natnet-client")
        return port

    def send(self, msg: MsgId, payload: bytes = b"") -> None:
        if self._cmd is not None:
            with contextlib.suppress(OSError):
                self._cmd.sendto(message(msg, payload), (self.server, self.command_port))
                self.status.requests += 1

    async def _handshake(self) -> None:
        while True:
            if self.decoder.server is None:
                self.send(MsgId.CONNECT, b"Ping\x00")
            elif not self.decoder.names:
                self.send(MsgId.REQUEST_MODELDEF)
            elif self.group is None:
                self.send(MsgId.KEEPALIVE)
            await asyncio.sleep(self.keepalive_s if self.decoder.names else 0.2)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self.send(MsgId.DISCONNECT)
        for t in self.status.transports:
            t.close()
        self.status.transports.clear()
        self._cmd = None
