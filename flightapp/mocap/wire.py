"""The SITL mocap wire format, version 1 (docs/mocap-wire.md): one UDP datagram per frame.

Little-endian. Header (32 bytes), then `body_count` records of 80 bytes:

    header  <4s H H I Q I H H I>  magic b"FAMC", version, flags, frame_number, timestamp_us,
                                  latency_us, body_count, header_size (=32), reserved (0)
    body    <H H 20s 3d 4d>       id, body flags, name (ASCII, NUL padded), position, quaternion

Header flags: bit 0 = y-up (else z-up), bit 1 = millimetres (else metres); other bits must be 0.
Body flags: bit 0 = tracking valid; other bits must be 0.

On the wire, positions and orientations are in the frame/units the header declares. The decoder
converts to flightapp's world frame (ENU, z up, metres): the y-up convention is
(x, y, z)_yup = (x, z, -y)_zup (a proper rotation: -90 deg about x), applied to positions and, as
R_yup = C R_zup, to orientations (the body frames are unchanged).

The decoder is strict: anything malformed raises MocapDecodeError with a DecodeErrorReason.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

MAGIC = b"FAMC"
VERSION = 1
HEADER = struct.Struct("<4sHHIQIHHI")
BODY = struct.Struct("<HH20s3d4d")
HEADER_SIZE = HEADER.size  # 32
BODY_SIZE = BODY.size  # 80
NAME_LEN = 20
MAX_BODIES = 16  # 32 + 16 * 80 = 1312 bytes: one Ethernet frame, no IP fragmentation
MAX_DATAGRAM = HEADER_SIZE + MAX_BODIES * BODY_SIZE
QUAT_NORM_TOL = 1e-3  # |q| must be within 1 +- this

FLAG_Y_UP = 0x1
FLAG_MM = 0x2
BODY_FLAG_VALID = 0x1

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class UpAxis(StrEnum):
    Z = "z"
    Y = "y"


class LengthUnit(StrEnum):
    M = "m"
    MM = "mm"


@dataclass(frozen=True, slots=True)
class WireConvention:
    """Frame convention and units the sender declares in the header."""

    up: UpAxis = UpAxis.Z
    unit: LengthUnit = LengthUnit.M

    @property
    def flags(self) -> int:
        return (FLAG_Y_UP if self.up is UpAxis.Y else 0) | (
            FLAG_MM if self.unit is LengthUnit.MM else 0
        )

    @staticmethod
    def from_flags(flags: int) -> WireConvention:
        return WireConvention(
            up=UpAxis.Y if flags & FLAG_Y_UP else UpAxis.Z,
            unit=LengthUnit.MM if flags & FLAG_MM else LengthUnit.M,
        )


@dataclass(frozen=True, slots=True)
class RigidBodyPose:
    """One tracked body, world frame ENU z-up, metres; quaternion (w, x, y, z) body -> world."""

    id: int
    name: str
    position: Vec3
    quaternion: Quat
    valid: bool = True


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """One mocap frame in flightapp's world frame.

    timestamp_us: capture time on the source's clock [us]; latency_us: the source's declared delay
    from capture to transmission [us]; convention: what was on the wire (informational on decode).
    """

    frame_number: int
    timestamp_us: int
    latency_us: int
    bodies: tuple[RigidBodyPose, ...]
    convention: WireConvention = WireConvention()

    @property
    def timestamp_s(self) -> float:
        return self.timestamp_us * 1e-6

    @property
    def latency_s(self) -> float:
        return self.latency_us * 1e-6

    def body(self, id_: int) -> RigidBodyPose | None:
        for b in self.bodies:
            if b.id == id_:
                return b
        return None


class DecodeErrorReason(StrEnum):
    TOO_SHORT = "too_short"
    BAD_MAGIC = "bad_magic"
    BAD_VERSION = "bad_version"
    BAD_HEADER_SIZE = "bad_header_size"
    BAD_FLAGS = "bad_flags"
    TOO_MANY_BODIES = "too_many_bodies"
    BAD_LENGTH = "bad_length"
    BAD_NAME = "bad_name"
    DUPLICATE_ID = "duplicate_id"
    NON_FINITE = "non_finite"
    BAD_QUATERNION = "bad_quaternion"
    BAD_RESERVED = "bad_reserved"


class MocapDecodeError(ValueError):
    """A datagram that is not a valid version-1 mocap frame."""

    def __init__(self, reason: DecodeErrorReason, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason.value}: {detail}" if detail else reason.value)


class MocapEncodeError(ValueError):
    """A frame that cannot be put on the wire (too many bodies, bad name, non-finite values...)."""


# ---------------------------------------------------------------- frame conversions
_S = math.sqrt(0.5)
# C (z-up -> y-up): rotation of -90 deg about x, quaternion (cos(-45), sin(-45), 0, 0)
_QC: Quat = (_S, -_S, 0.0, 0.0)
_QC_INV: Quat = (_S, _S, 0.0, 0.0)


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def world_to_wire(p: Vec3, q: Quat, conv: WireConvention) -> tuple[Vec3, Quat]:
    """ENU z-up metres -> the wire convention."""
    x, y, z = p
    if conv.up is UpAxis.Y:
        x, y, z = x, z, -y
        q = _qmul(_QC, q)
    if conv.unit is LengthUnit.MM:
        x, y, z = 1000.0 * x, 1000.0 * y, 1000.0 * z
    return (x, y, z), q


def wire_to_world(p: Vec3, q: Quat, conv: WireConvention) -> tuple[Vec3, Quat]:
    """The wire convention -> ENU z-up metres."""
    x, y, z = p
    if conv.unit is LengthUnit.MM:
        x, y, z = x / 1000.0, y / 1000.0, z / 1000.0
    if conv.up is UpAxis.Y:
        x, y, z = x, -z, y
        q = _qmul(_QC_INV, q)
    return (x, y, z), q


# ---------------------------------------------------------------- encode / decode
def encode_frame(frame: MocapFrame, convention: WireConvention | None = None) -> bytes:
    """World-frame frame -> datagram in `convention` (default: frame.convention)."""
    conv = frame.convention if convention is None else convention
    n = len(frame.bodies)
    if n > MAX_BODIES:
        raise MocapEncodeError(f"{n} bodies > {MAX_BODIES}")
    parts = [
        HEADER.pack(
            MAGIC,
            VERSION,
            conv.flags,
            frame.frame_number & 0xFFFFFFFF,
            frame.timestamp_us,
            frame.latency_us,
            n,
            HEADER_SIZE,
            0,
        )
    ]
    for b in frame.bodies:
        try:
            name = b.name.encode("ascii")
        except UnicodeEncodeError:
            name = b"\x00"
        if len(name) > NAME_LEN or b"\x00" in name or not b.name.isprintable():
            raise MocapEncodeError(f"body name {b.name!r}: ASCII, no NUL, <= {NAME_LEN} bytes")
        p, q = world_to_wire(b.position, b.quaternion, conv)
        vals = (*p, *q)
        if not all(math.isfinite(v) for v in vals):
            raise MocapEncodeError(f"body {b.id}: non-finite pose")
        parts.append(BODY.pack(b.id, BODY_FLAG_VALID if b.valid else 0, name, *vals))
    return b"".join(parts)


def decode_frame(data: bytes | bytearray | memoryview) -> MocapFrame:
    """Datagram -> MocapFrame in the world frame (ENU, z up, metres). Strict: raises
    MocapDecodeError naming the reason for anything that is not a well-formed version-1 frame."""
    buf = bytes(data)
    if len(buf) < HEADER_SIZE:
        raise MocapDecodeError(DecodeErrorReason.TOO_SHORT, f"{len(buf)} bytes")
    magic, version, flags, fnum, ts, lat, n, hsize, reserved = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise MocapDecodeError(DecodeErrorReason.BAD_MAGIC, repr(magic))
    if version != VERSION:
        raise MocapDecodeError(DecodeErrorReason.BAD_VERSION, str(version))
    if hsize != HEADER_SIZE:
        raise MocapDecodeError(DecodeErrorReason.BAD_HEADER_SIZE, str(hsize))
    if flags & ~(FLAG_Y_UP | FLAG_MM):
        raise MocapDecodeError(DecodeErrorReason.BAD_FLAGS, hex(flags))
    if reserved != 0:
        raise MocapDecodeError(DecodeErrorReason.BAD_RESERVED, hex(reserved))
    if n > MAX_BODIES:
        raise MocapDecodeError(DecodeErrorReason.TOO_MANY_BODIES, str(n))
    if len(buf) != HEADER_SIZE + n * BODY_SIZE:
        raise MocapDecodeError(DecodeErrorReason.BAD_LENGTH, f"{len(buf)} bytes for {n} bodies")
    conv = _CONVENTIONS[flags]  # flags checked above: 0..3
    identity = flags == 0  # z up, metres: the wire is the world frame
    bodies: list[RigidBodyPose] = []
    seen: set[int] = set()
    names = _NAMES
    isfinite = math.isfinite
    sqrt = math.sqrt
    # the length was checked: exactly n records follow the header
    for bid, bflags, raw, x, y, z, qw, qx, qy, qz in BODY.iter_unpack(
        memoryview(buf)[HEADER_SIZE:]
    ):
        if bflags & ~BODY_FLAG_VALID:
            raise MocapDecodeError(DecodeErrorReason.BAD_FLAGS, f"body {bid}: {hex(bflags)}")
        if bid in seen:
            raise MocapDecodeError(DecodeErrorReason.DUPLICATE_ID, str(bid))
        seen.add(bid)
        name = names.get(raw)
        if name is None:
            name = _decode_name(raw, bid)
            if len(names) >= _NAME_CACHE_SIZE:
                names.clear()
            names[raw] = name
        # one sum is finite iff every term is, unless finite terms overflow: then term by term
        if not isfinite(x + y + z + qw + qx + qy + qz) and not all(
            isfinite(v) for v in (x, y, z, qw, qx, qy, qz)
        ):
            raise MocapDecodeError(DecodeErrorReason.NON_FINITE, f"body {bid}")
        qn = sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if abs(qn - 1.0) > QUAT_NORM_TOL:
            raise MocapDecodeError(DecodeErrorReason.BAD_QUATERNION, f"body {bid}: |q| = {qn}")
        q = (qw / qn, qx / qn, qy / qn, qz / qn)
        if identity:
            p: Vec3 = (x, y, z)
        else:
            p, q = wire_to_world((x, y, z), q, conv)
            if not all(isfinite(v) for v in p):  # mm -> m cannot overflow, but stay strict
                raise MocapDecodeError(DecodeErrorReason.NON_FINITE, f"body {bid}")
        bodies.append(RigidBodyPose(bid, name, p, q, bool(bflags & BODY_FLAG_VALID)))
    return MocapFrame(fnum, ts, lat, tuple(bodies), conv)


_CONVENTIONS = tuple(WireConvention.from_flags(f) for f in range(4))
_NAMES: dict[bytes, str] = {}  # raw name field -> decoded name (valid ones only)
_NAME_CACHE_SIZE = 256  # bounded: garbage names (a fuzzer, a broken sender) cannot grow it


def _decode_name(raw: bytes, bid: int) -> str:
    end = raw.find(b"\x00")
    name, pad = (raw, b"") if end < 0 else (raw[:end], raw[end:])
    if pad.strip(b"\x00"):
        raise MocapDecodeError(DecodeErrorReason.BAD_NAME, f"body {bid}: bytes after NUL")
    try:
        text = name.decode("ascii")
    except UnicodeDecodeError:
        raise MocapDecodeError(DecodeErrorReason.BAD_NAME, f"body {bid}: not ASCII") from None
    if not text.isprintable():
        raise MocapDecodeError(DecodeErrorReason.BAD_NAME, f"body {bid}: not printable")
    return text


def make_frame(
    frame_number: int,
    timestamp_us: int,
    bodies: Sequence[RigidBodyPose],
    latency_us: int = 0,
    convention: WireConvention | None = None,
) -> MocapFrame:
    return MocapFrame(
        frame_number, timestamp_us, latency_us, tuple(bodies), convention or WireConvention()
    )
