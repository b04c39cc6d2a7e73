"""flightapp.mavlink.frames: whole MAVLink frames out of a byte stream, noise passed untouched."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.mavlink.frames import FrameSplitter, frame_length


def _frames(signed: bool = False, v1: bool = False) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
    out = []
    for i in range(3):
        msg = mav.heartbeat_encode(6, 8, 0, 0, 4) if i != 1 else mav.statustext_encode(6, b"hi")
        out.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_whole_frames_come_out_whatever_the_chunks() -> None:
    for kind in ({}, {"signed": True}, {"v1": True}):
        frames = _frames(**kind)
        stream = b"".join(frames)
        for step in (1, 3, 7, len(stream)):
            sp = FrameSplitter()
            out = []
            for k in range(0, len(stream), step):
                out += sp.feed(stream[k : k + step])
            assert out == [(f, True) for f in frames], (kind, step)
            assert frame_length(frames[0]) == len(frames[0])


def test_noise_passes_as_it_came() -> None:
    f = _frames()
    out = FrameSplitter().feed(b"\x00\x11" + f[0] + b"zz" + f[1])
    assert out == [(b"\x00\x11", False), (f[0], True), (b"zz", False), (f[1], True)]
    assert b"".join(c for c, _ in out) == b"\x00\x11" + f[0] + b"zz" + f[1]


def test_a_frame_cut_short_waits() -> None:
    f = _frames()[0]
    sp = FrameSplitter()
    assert sp.feed(f[:5]) == []
    assert sp.feed(f[5:]) == [(f, True)]
