"""Where each mocap protocol's encoder puts its typed fields (for structure-aware mutations)."""

from __future__ import annotations

from flightapp.mocap import natnet, vicon, wire
from tests.fuzz.common import Layout


def wire_layout(n: int) -> Layout:
    lay = Layout()
    lay.add("u16", 4, 6, 24, 26)  # version, flags, body count, header size
    lay.add("u32", 8, 20, 28)  # frame number, latency, reserved
    lay.add("u64", 12)  # timestamp
    for k in range(n):
        base = wire.HEADER_SIZE + k * wire.BODY_SIZE
        lay.add("u16", base, base + 2)  # id, flags
        lay.add("f64", *(base + 24 + 8 * j for j in range(7)))  # position, quaternion
    return lay


def qtm_layout(n: int, residual: bool) -> Layout:
    lay = Layout()
    lay.add("u32", 0, 4, 16, 20, 24, 28, 32)  # size, type, frame, components, csize, ctype, count
    lay.add("i64", 8)  # timestamp
    lay.add("u16", 36, 38)
    size = 52 if residual else 48
    for k in range(n):
        lay.add("f32", *(40 + k * size + 4 * j for j in range(size // 4)))
    return lay


def natnet_frame_layout(version: tuple[int, int], n: int) -> Layout:
    """natnet.encode_frame's layout (rigid bodies only, the other sections empty)."""
    v41 = version >= (4, 1)
    lay = Layout()
    lay.add("u16", 0, 2)
    off = 4
    lay.add("i32", off)  # frame number
    off += 4

    def section(size: int) -> int:
        nonlocal off
        lay.add("i32", off)
        off += 4
        if v41:
            lay.add("i32", off)
            off += 4
        start = off
        off += size
        return start

    section(0)  # marker sets
    section(0)  # unlabeled markers
    rb = section(n * natnet.RIGID_BODY.size)
    for k in range(n):
        b = rb + k * natnet.RIGID_BODY.size
        lay.add("i32", b)
        lay.add("f32", *(b + 4 + 4 * j for j in range(8)))
        lay.add("i16", b + 36)
    section(0)  # skeletons
    if v41:
        section(0)  # assets
    for _ in range(3):  # labeled markers, force plates, devices
        section(0)
    lay.add("u32", off, off + 4)  # timecode
    lay.add("f64", off + 8)  # timestamp [s]
    lay.add("u64", off + 16, off + 24, off + 32)  # mid-exposure, received, transmit
    off += 40
    if v41:
        lay.add("u32", off, off + 4)
        off += 8
    lay.add("i16", off)
    return lay


NATNET_SERVER_INFO_LAYOUT = Layout({"u16": [0, 2], "u8": [264, 265, 266, 267, 278], "u64": [268]})
NATNET_MODELDEF_LAYOUT = Layout({"u16": [0, 2], "i32": [4, 8, 12]})


def vicon_layout(n: int) -> Layout:
    lay = Layout({"u32": [0], "u8": [4]})
    for k in range(n):
        b = vicon.PACKET_HEADER.size + k * (vicon.ITEM_HEADER.size + vicon.OBJECT.size)
        lay.add("u8", b)
        lay.add("u16", b + 1)
        lay.add("f64", *(b + 3 + vicon.NAME_LEN + 8 * j for j in range(6)))
    return lay
