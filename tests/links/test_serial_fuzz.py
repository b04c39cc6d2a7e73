"""Fuzzed bytes on the serial path, both ends: a byte stream has no datagram boundaries, so garbage,
truncated and mutated frames stay in the parser's buffer across reads. Whatever came before, the
next valid frame (split anywhere across reads) must be taken, and nothing else: the app's link
changes no status for garbage; the mock autopilot arms for nothing but a valid command."""

from __future__ import annotations

import asyncio
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from flightapp.clock import ManualClock, WallClock
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.mavlink.modes import Flavour
from flightapp.sim.autopilot import AutopilotConfig, LinkConfig, MockAutopilot
from flightapp.sim.autopilot.stream_transport import PtySerialLink
from flightapp.sim.free_vehicle import FreeVehicle
from tests.fuzz.common import FED, apply, random_mutations, seeded
from tests.fuzz.mav import HEADER_LAYOUT, TELEMETRY, encoder, pack

pytestmark = pytest.mark.timeout(90)

HEARTBEAT_ARMED = 128 | 1  # base_mode: SAFETY_ARMED | CUSTOM_MODE_ENABLED


def _chunks(rnd: random.Random, data: bytes) -> list[bytes]:
    """`data` cut at random places (a UART read returns what has arrived)."""
    out, i = [], 0
    while i < len(data):
        n = rnd.randint(1, 64)
        out.append(data[i : i + n])
        i += n
    return out


def _garbage(rnd: random.Random) -> bytes:
    """Random bytes, mutated and truncated frames of the telemetry the link handles (never an
    armed HEARTBEAT from the autopilot: the oracle is that the link never believes it armed)."""
    parts = []
    ap, other = encoder(1, 1), encoder(7, 1)
    for _ in range(rnd.randint(1, 6)):
        roll = rnd.random()
        if roll < 0.3:
            parts.append(rnd.randbytes(rnd.randrange(300)))
            continue
        name = rnd.choice([n for n in TELEMETRY if n != "HEARTBEAT"])
        enc = ap if roll < 0.8 else other
        frame = pack(enc, TELEMETRY[name](enc, rnd))
        if roll < 0.6:
            for m in random_mutations(rnd, rnd.randint(1, 3)):
                frame = apply(frame, HEADER_LAYOUT, m)
        if rnd.random() < 0.3:
            frame = frame[: rnd.randrange(max(1, len(frame)))]  # cut: the rest never comes
        parts.append(frame)
    return b"".join(parts)


def _serial_link() -> PymavlinkLink:
    s = LinkSettings("v1", Backend.PYMAVLINK, Flavour.PX4, "serial:///dev/ttyFUZZ:57600", 1)
    return PymavlinkLink(s, ManualClock())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rnd=seeded())
def test_app_link_takes_the_next_valid_frame_after_garbage(rnd: random.Random) -> None:
    link = _serial_link()
    ap = encoder(1, 1)
    # a frame cut short (or a stray start byte) takes what follows as the rest of its payload, up
    # to its declared length (280 bytes at the most), and the parser resynchronizes at the next
    # start byte after that: of the autopilot's next 20 HEARTBEATs (21 bytes each, 420 bytes) the
    # last ones are taken
    valid = b"".join(
        pack(ap, ap.heartbeat_encode(2, 12, HEARTBEAT_ARMED, 6 << 16, 4)) for _ in range(20)
    )
    junk = _garbage(rnd)
    for c in _chunks(rnd, junk):
        link._on_datagram(c, ("serial", 0))
        assert not link._tracker.status.armed  # only the valid frames say armed
    for c in _chunks(rnd, valid):
        link._on_datagram(c, ("serial", 0))
    FED["serial_app"] = FED.get("serial_app", 0) + len(junk)
    st = link._tracker.status
    assert st.armed
    assert st.custom_mode == 6 << 16


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rnd=seeded())
def test_mock_autopilot_arms_only_for_a_valid_command(rnd: random.Random) -> None:
    # offline links: the line is never opened (the path never created), the bytes are fed here
    cfg = AutopilotConfig(
        "px4",
        links=[LinkConfig("api", 0, transport="pty", device_path="/nonexistent/tty")],
        params={"COM_ARM_WO_GPS": 1.0},
    )
    ap = MockAutopilot(cfg, FreeVehicle(), ManualClock())
    ap.attach_offline_links()
    gcs = encoder(245, 190)
    junk = bytearray()
    for _ in range(rnd.randint(1, 5)):
        junk += rnd.randbytes(rnd.randrange(200))
        arm = pack(gcs, gcs.command_long_encode(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0))
        # an arm command that must not arm: mutated in its header (CRC then fails) or cut
        bad = arm[:-1] + bytes([arm[-1] ^ 0xFF]) if rnd.random() < 0.5 else arm[: rnd.randrange(len(arm))]
        junk += bad
    for c in _chunks(rnd, bytes(junk) + bytes(280)):
        ap.handle_datagram("api", c, ("serial", 0))
        assert not ap.armed
    good = pack(gcs, gcs.command_long_encode(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0))
    for c in _chunks(rnd, good):
        ap.handle_datagram("api", c, ("serial", 0))
    assert ap.armed
    assert ap.counters.handler_errors == 0
    FED["serial_mock"] = FED.get("serial_mock", 0) + len(junk)


@pytest.mark.asyncio
async def test_garbage_on_a_live_pty_leaves_the_link_working(tmp_path: Path) -> None:
    """Through the kernel's tty layer: random bytes into the line while the autopilot talks."""
    dev = tmp_path / "tty"
    cfg = AutopilotConfig("px4", links=[LinkConfig("api", 0, transport="pty", device_path=str(dev))])
    clock = WallClock()
    rnd = random.Random(19)
    async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
        line = ap.endpoint.links["api"].link
        link = PymavlinkLink(
            LinkSettings("v1", Backend.PYMAVLINK, Flavour.PX4, f"serial://{dev}:921600", 1), clock
        )
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(link.run())
            await link.wait_connected(5.0)
            assert isinstance(line, PtySerialLink)
            for _ in range(200):
                line.line_noise(_garbage(rnd)[:256])
                await asyncio.sleep(0.002)
            await asyncio.sleep(0.3)
            assert link.counters.rx_bad > 0  # the garbage was seen
            assert not link.status().armed
            assert await link.read_param("COM_OF_LOSS_T") is not None  # still talking
            assert link.status().connected
            task.cancel()
