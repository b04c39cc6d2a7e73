"""Decoding MAVLink with pymavlink, for the flight links and the SITL mock autopilots: one UDP
datagram (whole packets), or a chunk of a byte stream."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


def parse_datagram(mav: Any, data: bytes) -> list[Any]:
    """The messages of one datagram (BAD_DATA entries included, with robust parsing).

    UDP: a datagram holds whole packets. A truncated one must not leave bytes in the parser that
    swallow the next datagram's valid packet (found by fuzzing), so the parser starts clean each
    time. May raise what pymavlink raises (it should not with robust_parsing); callers count it."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    return mav.parse_buffer(data) or []


def parse_stream(mav: Any, data: bytes) -> list[Any]:
    """The messages completed by one chunk of a byte stream (TCP, serial): the parser keeps a
    partial packet for the next chunk, and robust parsing skips garbage to the next start byte."""
    out: list[Any] = []
    msgs = mav.parse_buffer(data)
    if msgs:
        out.extend(msgs)
    return out
