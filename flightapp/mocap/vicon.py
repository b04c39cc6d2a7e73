"""Vicon Tracker UDP object stream: our own decoder (no DataStream SDK binding installs here).

Vicon Tracker (Properties of the Local Vicon System: "UDP Object Stream", destination IP and port,
default 51001) pushes one or more datagrams per captured frame, little-endian:

    packet  <I B>      FrameNumber u32, ItemsInBlock u8, then the items
    item    <B H>      ItemID u8 (0 = object), ItemDataSize u16 (bytes after this 3-byte header)
    object  <24s 6d>   ItemName char[24] (NUL-terminated), TransX, TransY, TransZ [mm],
                       RotX, RotY, RotZ [rad], Euler XYZ: R = Rx(RotX) Ry(RotY) Rz(RotZ), body ->
                       Vicon global (z up)

ItemDataSize of an object is 72. Items of other ids are skipped by their size. Tracker splits the
objects of one frame over several datagrams when they do not fit in one: the receiver merges
datagrams with the same frame number (`partial` frames). The stream carries neither a capture
time nor a latency: the source time is frame number / rate_hz (Tracker's camera rate, from the
mission) and the latency is 0 (unknown). An object Tracker cannot see is sent with an all-zero
pose; it is reported as not tracked.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from flightapp.mocap.conventions import (
    Mat3,
    SourceConvention,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    matrix_to_quat,
)
from flightapp.mocap.receiver import ProtocolError
from flightapp.mocap.wire import MocapFrame, RigidBodyPose

DEFAULT_PORT = 51001
PACKET_HEADER = struct.Struct("<IB")
ITEM_HEADER = struct.Struct("<BH")
OBJECT = struct.Struct("<24s6d")
ITEM_OBJECT = 0
NAME_LEN = 24


def encode_packet(
    frame_number: int,
    objects: Sequence[tuple[str, tuple[float, float, float], Mat3 | None]],
) -> bytes:
    """One datagram. objects: (name, position [source unit], rotation body -> source global or
    None for not tracked, sent as all zeros)."""
    if len(objects) > 255:
        raise ValueError("at most 255 items per packet")
    parts = [PACKET_HEADER.pack(frame_number & 0xFFFFFFFF, len(objects))]
    for name, p, r in objects:
        raw = name.encode("ascii")
        if len(raw) >= NAME_LEN:
            raise ValueError(f"object name {name!r}: at most {NAME_LEN - 1} characters")
        if r is None:
            vals: tuple[float, ...] = (0.0,) * 6
        else:
            vals = (*p, *matrix_to_euler_xyz(r))
        parts.append(ITEM_HEADER.pack(ITEM_OBJECT, OBJECT.size))
        parts.append(OBJECT.pack(raw, *vals))
    return b"".join(parts)


class ViconTrackerDecoder:
    def __init__(self, conv: SourceConvention | None = None, rate_hz: float = 100.0) -> None:
        self.conv = conv or SourceConvention(unit="mm")
        self.rate_hz = rate_hz

    def __call__(self, data: bytes) -> MocapFrame | None:
        buf = bytes(data)
        if len(buf) < PACKET_HEADER.size:
            raise ProtocolError("too_short", f"{len(buf)} bytes")
        fnum, n = PACKET_HEADER.unpack_from(buf, 0)
        pos = PACKET_HEADER.size
        bodies: list[RigidBodyPose] = []
        names: set[str] = set()
        for _ in range(n):
            if pos + ITEM_HEADER.size > len(buf):
                raise ProtocolError("truncated", "item header past the end")
            item_id, size = ITEM_HEADER.unpack_from(buf, pos)
            pos += ITEM_HEADER.size
            if pos + size > len(buf):
                raise ProtocolError("truncated", f"item of {size} bytes past the end")
            if item_id == ITEM_OBJECT:
                if size != OBJECT.size:
                    raise ProtocolError("bad_item_size", f"object item of {size} bytes")
                raw, *vals = OBJECT.unpack_from(buf, pos)
                name = _name(raw)
                if name in names:
                    raise ProtocolError("duplicate_name", name)
                names.add(name)
                bodies.append(self._body(len(bodies) + 1, name, vals))
            pos += size
        if pos != len(buf):
            raise ProtocolError("bad_length", f"{len(buf) - pos} bytes after {n} items")
        t_us = round(fnum * 1e6 / self.rate_hz)
        return MocapFrame(fnum, t_us, 0, tuple(bodies))

    def _body(self, bid: int, name: str, vals: Sequence[float]) -> RigidBodyPose:
        if not all(math.isfinite(v) for v in vals):
            raise ProtocolError("non_finite", f"object {name!r}")
        if all(v == 0.0 for v in vals):
            return RigidBodyPose(bid, name, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), False)
        r = euler_xyz_to_matrix(vals[3], vals[4], vals[5])
        p = self.conv.position_to_world(vals[:3])
        q = matrix_to_quat(self.conv.rotation_to_world(r))
        return RigidBodyPose(bid, name, p, q, True)


def _name(raw: bytes) -> str:
    end = raw.find(b"\x00")
    if end < 0:
        raise ProtocolError("bad_name", "object name not NUL-terminated")
    try:
        text = raw[:end].decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError("bad_name", "not ASCII") from None
    if not text or not text.isprintable():
        raise ProtocolError("bad_name", repr(text))
    return text
