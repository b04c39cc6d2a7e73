"""The SITL mocap wire format (docs/mocap-wire.md): round trip, conventions, strict rejection."""

from __future__ import annotations

import contextlib
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightapp.frames import quat_to_rot
from flightapp.mocap.wire import (
    BODY_SIZE,
    HEADER_SIZE,
    MAX_BODIES,
    DecodeErrorReason,
    LengthUnit,
    MocapDecodeError,
    MocapEncodeError,
    MocapFrame,
    RigidBodyPose,
    UpAxis,
    WireConvention,
    decode_frame,
    encode_frame,
)

finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
names = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=20)
conventions = st.builds(WireConvention, st.sampled_from(UpAxis), st.sampled_from(LengthUnit))


@st.composite
def quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    v = draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
    n = math.sqrt(sum(c * c for c in v))
    if n < 1e-3:
        return (1.0, 0.0, 0.0, 0.0)
    return (v[0] / n, v[1] / n, v[2] / n, v[3] / n)


@st.composite
def frames(draw: st.DrawFn) -> MocapFrame:
    ids = draw(st.lists(st.integers(0, 65535), max_size=MAX_BODIES, unique=True))
    bodies = tuple(
        RigidBodyPose(
            i,
            draw(names),
            (draw(finite), draw(finite), draw(finite)),
            draw(quaternions()),
            draw(st.booleans()),
        )
        for i in ids
    )
    return MocapFrame(
        draw(st.integers(0, 2**32 - 1)),
        draw(st.integers(0, 2**64 - 1)),
        draw(st.integers(0, 2**32 - 1)),
        bodies,
        draw(conventions),
    )


@given(frames())
@settings(max_examples=200, deadline=None)
def test_round_trip(frame: MocapFrame) -> None:
    data = encode_frame(frame)
    assert len(data) == HEADER_SIZE + BODY_SIZE * len(frame.bodies)
    out = decode_frame(data)
    assert (out.frame_number, out.timestamp_us, out.latency_us) == (
        frame.frame_number,
        frame.timestamp_us,
        frame.latency_us,
    )
    assert out.convention == frame.convention
    assert len(out.bodies) == len(frame.bodies)
    for a, b in zip(out.bodies, frame.bodies, strict=True):
        assert (a.id, a.name, a.valid) == (b.id, b.name, b.valid)
        np.testing.assert_allclose(a.position, b.position, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.quaternion, b.quaternion, atol=1e-12)


@given(st.binary(max_size=2 * HEADER_SIZE + 3 * BODY_SIZE))
@settings(max_examples=500, deadline=None)
def test_random_bytes_only_raise_the_typed_error(data: bytes) -> None:
    with contextlib.suppress(MocapDecodeError):  # anything else fails the test
        decode_frame(data)


@given(frames(), st.data())
@settings(max_examples=300, deadline=None)
def test_corrupted_datagrams_only_raise_the_typed_error(frame: MocapFrame, data: st.DataObject) -> None:
    buf = bytearray(encode_frame(frame))
    for _ in range(data.draw(st.integers(1, 4))):
        k = data.draw(st.integers(0, len(buf) - 1))
        buf[k] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(buf)))
    with contextlib.suppress(MocapDecodeError):
        decode_frame(bytes(buf[:cut]))


def _one(conv: WireConvention | None = None) -> bytes:
    conv = conv or WireConvention()
    q = (math.cos(0.3), 0.0, math.sin(0.3), 0.0)
    return encode_frame(MocapFrame(7, 1000, 20, (RigidBodyPose(1, "bar", (1.0, 2.0, 3.0), q),), conv))


def _reason(data: bytes) -> DecodeErrorReason:
    with pytest.raises(MocapDecodeError) as ei:
        decode_frame(data)
    return ei.value.reason


def test_rejections_name_the_reason() -> None:
    good = bytearray(_one())
    assert _reason(bytes(good[:10])) is DecodeErrorReason.TOO_SHORT
    assert _reason(b"XXXX" + bytes(good[4:])) is DecodeErrorReason.BAD_MAGIC
    bad = bytearray(good)
    struct.pack_into("<H", bad, 4, 2)
    assert _reason(bytes(bad)) is DecodeErrorReason.BAD_VERSION
    bad = bytearray(good)
    struct.pack_into("<H", bad, 6, 0x4)
    assert _reason(bytes(bad)) is DecodeErrorReason.BAD_FLAGS
    bad = bytearray(good)
    struct.pack_into("<H", bad, 24, MAX_BODIES + 1)
    assert _reason(bytes(bad)) is DecodeErrorReason.TOO_MANY_BODIES
    assert _reason(bytes(good) + b"\x00") is DecodeErrorReason.BAD_LENGTH
    bad = bytearray(good)
    struct.pack_into("<d", bad, HEADER_SIZE + 24, float("nan"))
    assert _reason(bytes(bad)) is DecodeErrorReason.NON_FINITE
    bad = bytearray(good)
    struct.pack_into("<d", bad, HEADER_SIZE + 48, 0.5)  # quaternion w
    assert _reason(bytes(bad)) is DecodeErrorReason.BAD_QUATERNION
    bad = bytearray(good)
    bad[HEADER_SIZE + 4 : HEADER_SIZE + 8] = b"b\xffr\x00"
    assert _reason(bytes(bad)) is DecodeErrorReason.BAD_NAME
    two = encode_frame(
        MocapFrame(0, 0, 0, (RigidBodyPose(3, "a", (0, 0, 0), (1, 0, 0, 0)),) * 2)
    )
    assert _reason(two) is DecodeErrorReason.DUPLICATE_ID


def test_encode_rejects_what_cannot_be_sent() -> None:
    body = RigidBodyPose(1, "x", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(MocapEncodeError):
        encode_frame(MocapFrame(0, 0, 0, tuple(RigidBodyPose(k, "x", body.position, body.quaternion) for k in range(MAX_BODIES + 1))))
    with pytest.raises(MocapEncodeError):
        encode_frame(MocapFrame(0, 0, 0, (RigidBodyPose(1, "é", body.position, body.quaternion),)))
    with pytest.raises(MocapEncodeError):
        encode_frame(MocapFrame(0, 0, 0, (RigidBodyPose(1, "x", (math.inf, 0, 0), body.quaternion),)))


def test_y_up_millimetre_layout_on_the_wire() -> None:
    """(x, y, z)_yup = (x, z, -y)_zup in mm; orientation R_yup = C R_zup."""
    data = _one(WireConvention(UpAxis.Y, LengthUnit.MM))
    (flags,) = struct.unpack_from("<H", data, 6)
    assert flags == 0x3
    pos = struct.unpack_from("<3d", data, HEADER_SIZE + 24)
    np.testing.assert_allclose(pos, (1000.0, 3000.0, -2000.0))
    q_wire = np.array(struct.unpack_from("<4d", data, HEADER_SIZE + 48))
    C = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    R_zup = quat_to_rot(np.array((math.cos(0.3), 0.0, math.sin(0.3), 0.0)))
    np.testing.assert_allclose(quat_to_rot(q_wire), C @ R_zup, atol=1e-12)
    out = decode_frame(data)
    np.testing.assert_allclose(out.bodies[0].position, (1.0, 2.0, 3.0), atol=1e-12)
