"""Where MAVLink frames begin and end in a byte stream, without decoding them: for an emulated line
that loses whole frames (as a SiK radio does with its MAVLink framing on: it packs whole frames into
its air packets, so an air packet lost is whole frames lost, never half of one).

Pure: bytes in, chunks out. What is not a frame (noise before a start byte) passes as it came, so a
parser downstream sees the same bytes as without the splitter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

STX_V1 = 0xFE
STX_V2 = 0xFD
_V1_OVERHEAD = 8  # STX, len, seq, sysid, compid, msgid, 2 CRC
_V2_OVERHEAD = 12  # STX, len, incompat, compat, seq, sysid, compid, 3 msgid, 2 CRC
_V2_SIGNATURE = 13
_IFLAG_SIGNED = 0x01


def frame_length(head: bytes | bytearray) -> int | None:
    """The whole frame's length from its first bytes (None: too few of them to tell yet);
    `head[0]` must be a start byte."""
    if len(head) < 2:
        return None
    if head[0] == STX_V1:
        return _V1_OVERHEAD + head[1]
    if len(head) < 3:
        return None
    signed = head[2] & _IFLAG_SIGNED
    return _V2_OVERHEAD + head[1] + (_V2_SIGNATURE if signed else 0)


@dataclass(slots=True)
class FrameSplitter:
    """Feed chunks of a stream; get back (chunk, is_frame) in order. A frame cut across chunks is
    held until it is whole (at most 280 bytes)."""

    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[tuple[bytes, bool]]:
        self._buf += data
        out: list[tuple[bytes, bool]] = []
        buf = self._buf
        while buf:
            if buf[0] not in (STX_V1, STX_V2):
                # noise up to the next start byte: passed on untouched
                nxt = [i for i in (buf.find(STX_V1), buf.find(STX_V2)) if i > 0]
                cut = min(nxt) if nxt else len(buf)
                out.append((bytes(buf[:cut]), False))
                del buf[:cut]
                continue
            n = frame_length(buf)
            if n is None or len(buf) < n:
                break  # the rest of this frame is still on its way
            out.append((bytes(buf[:n]), True))
            del buf[:n]
        return out
