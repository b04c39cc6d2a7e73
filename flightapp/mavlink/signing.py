"""MAVLink 2 signing pieces that both the flight links and the SITL's mock autopilots use."""

from __future__ import annotations

import hashlib
import hmac
import struct
from typing import Any

_SIGN_TIMESTAMP = struct.Struct("<IH")  # 48-bit timestamp, 10 us units since 2015-01-01
_SIGNING_EPOCH_UNIX = 1420070400  # 2015-01-01T00:00:00Z


def signing_timestamp(unix_time: float) -> int:
    """The MAVLink 2 signing timestamp of a Unix time: 10 us units since 2015-01-01 (protocol
    data, not timing: the signing spec asks for wall-clock time)."""
    return int((unix_time - _SIGNING_EPOCH_UNIX) * 1e5)


def check_signature_first(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's MAVLink.check_signature with the order fixed: the signature is verified before
    the stream's timestamp is recorded. pymavlink records it first, so one forged frame (no key
    needed: any signature) claiming the autopilot's stream with a far-future timestamp made every
    genuine frame after it "old" and locked the link out for good (found by fuzzing)."""
    sg = mav.signing
    digest = hashlib.sha256(sg.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    tlow, thigh = _SIGN_TIMESTAMP.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    stream = (msgbuf[-13], src_system, src_component)
    last = sg.stream_timestamps.get(stream)
    if last is not None and timestamp <= last:
        return False  # a replay
    if last is None and timestamp + 6000 * 1000 < sg.timestamp:
        return False  # a new stream more than a minute behind our clock
    sg.stream_timestamps[stream] = timestamp
    sg.timestamp = max(sg.timestamp, timestamp)
    return True
