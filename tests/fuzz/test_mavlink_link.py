"""The app's MAVLink receive path (PymavlinkLink._on_datagram / _on_message) under fuzz: random
bytes, valid and mutated MAVLink 2 frames of the telemetry it handles (HEARTBEAT, ATTITUDE,
COMMAND_ACK, PARAM_VALUE, SYS_STATUS, STATUSTEXT, ...), frames from other systems or components,
several frames per datagram, and with a signing key: unsigned, wrongly signed, tampered and replayed
frames. Nothing raises; the status (armed, mode, heartbeat time, ...), the reply address, pending
command acks and parameter reads change only when a valid frame of the configured autopilot (signed,
if a key is set) was in the datagram; wrong-source frames are dropped and counted (rx_foreign); and
a valid HEARTBEAT after all that is still taken.

Volume: >= 10,000 datagrams over the two modes (asserted)."""

from __future__ import annotations

import asyncio
import random
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flightapp.clock import ManualClock
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.mavlink.modes import Flavour
from tests.fuzz.common import FED, MIN_VOLUME, SeededRandom, apply, random_mutations, seeded
from tests.fuzz.mav import (
    HEADER_LAYOUT,
    KEY,
    TELEMETRY,
    UNIX_TIME,
    WRONG_KEY,
    Oracle,
    encoder,
    pack,
)

pytestmark = pytest.mark.timeout(90)  # the fuzz runs in seconds; a slow shared host gets slack

TARGET = (1, 1)
AP_ADDR = ("127.0.0.1", 14580)
EVIL_ADDR = ("10.6.6.6", 14580)
PER_EXAMPLE = 25
EXAMPLES = 210  # x 25 datagrams x 2 modes


def make_link(signed: bool, flavour: Flavour) -> PymavlinkLink:
    settings = LinkSettings(
        "v1",
        Backend.PYMAVLINK,
        flavour,
        "udpin://127.0.0.1:0",
        target_system=TARGET[0],
        target_component=TARGET[1],
        signing_key=KEY if signed else None,
    )
    return PymavlinkLink(settings, ManualClock(), unix_time=lambda: UNIX_TIME)


class Sources:
    def __init__(self, signed: bool) -> None:
        key = KEY if signed else None
        self.target = encoder(*TARGET, key)
        self.foreign = [
            encoder(2, 1, key),
            encoder(1, 154, key),
            encoder(255, 190, key),
            encoder(0, 0, key),
        ]
        self.unsigned_target = encoder(*TARGET)
        self.wrong_key = encoder(*TARGET, WRONG_KEY, link_id=3)


def datagrams(
    rnd: random.Random, src: Sources, signed: bool, past: list[bytes]
) -> Iterator[tuple[str, bytes]]:
    """(kind, datagram): a mix of everything a hostile or broken network could deliver."""
    types = list(TELEMETRY)
    for _ in range(PER_EXAMPLE):
        roll = rnd.random()
        mk = TELEMETRY[rnd.choice(types)]
        if roll < 0.15:
            yield "random", rnd.randbytes(rnd.randrange(300))
        elif roll < 0.35:
            data = pack(src.target, mk(src.target, rnd))
            past.append(data)
            yield "target", data
        elif roll < 0.6:
            data = pack(src.target, mk(src.target, rnd))
            for m in random_mutations(rnd, rnd.randint(1, 3)):
                data = apply(data, HEADER_LAYOUT, m)
            yield "mutated", data
        elif roll < 0.75:
            enc = rnd.choice(src.foreign)
            yield "foreign", pack(enc, mk(enc, rnd))
        elif roll < 0.85:
            parts = [
                pack(rnd.choice(src.foreign), mk(src.target, rnd)),
                rnd.randbytes(rnd.randrange(20)),
            ]
            parts.append(pack(src.target, mk(src.target, rnd)))
            rnd.shuffle(parts)
            yield "mixed", b"".join(parts)
        elif signed and roll < 0.9:
            yield "unsigned", pack(src.unsigned_target, mk(src.unsigned_target, rnd))
        elif signed and roll < 0.95:
            yield "wrong_key", pack(src.wrong_key, mk(src.wrong_key, rnd))
        elif signed and past:
            yield "replay", rnd.choice(past)
        else:
            yield "target", pack(src.target, mk(src.target, rnd))


def _snapshot(link: PymavlinkLink) -> tuple[Any, ...]:
    return (
        link._tracker.status,
        link._connected.is_set(),
        link._ep.peer,
        link.counters.rx_packets,
        tuple(f.done() for f in link._acks.values()),
        tuple(f.done() for f in link._params.values()),
    )


def run(
    seed_rnd: random.Random, signed: bool, flavour: Flavour, loop: asyncio.AbstractEventLoop
) -> int:
    link = make_link(signed, flavour)
    src = Sources(signed)
    oracle = Oracle(KEY if signed else None)
    link._acks[400] = loop.create_future()
    link._params["COM_OF_LOSS_T"] = loop.create_future()
    past: list[bytes] = []
    fed = 0
    for kind, data in datagrams(seed_rnd, src, signed, past):
        fed += 1
        msgs = oracle.parse(data)
        good = Oracle.good(msgs, *TARGET, signed)
        before = _snapshot(link)
        foreign_before, bad_before = link.counters.rx_foreign, link.counters.rx_bad
        addr = AP_ADDR if kind == "target" else EVIL_ADDR
        link._on_datagram(data, addr)  # must not raise
        after = _snapshot(link)
        if not good:
            assert after[0] is before[0], (kind, data.hex())  # the very same status object
            assert after[1:] == before[1:], (kind, data.hex())
        else:
            assert link.counters.rx_packets - before[3] <= len(good)
        n_foreign = sum(
            1
            for m in msgs
            if m.get_type() != "BAD_DATA"
            and (m.get_srcSystem(), m.get_srcComponent()) != TARGET
            and (not signed or getattr(m, "_signed", False))
        )
        if not signed:  # exact: nothing stateful in the unsigned path
            assert link.counters.rx_foreign - foreign_before == n_foreign
            n_bad = sum(1 for m in msgs if m.get_type() == "BAD_DATA")
            assert link.counters.rx_bad - bad_before == n_bad
        if kind == "foreign":
            assert link.counters.rx_foreign == foreign_before + 1
            assert link.counters.rx_bad == bad_before
        if kind in ("unsigned", "wrong_key", "replay"):
            assert link.counters.rx_bad == bad_before + 1
            assert link.counters.rx_foreign == foreign_before
    # still works: a valid HEARTBEAT from the autopilot is taken, from where it came
    link._clock.advance(1.0)  # type: ignore[attr-defined]
    hb = pack(src.target, src.target.heartbeat_encode(2, 12, 129, 6 << 16, 4))
    link._on_datagram(hb, ("127.0.0.1", 40000))
    st_ = link._tracker.status
    assert st_.last_heartbeat == link._clock.now()
    assert (st_.armed, st_.custom_mode) == (True, 6 << 16)
    assert link._ep.peer == ("127.0.0.1", 40000)
    return fed + 1


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_link_receive_fuzz(signed: bool) -> None:
    key = f"link_{'signed' if signed else 'unsigned'}"
    FED[key] = 0
    loop = asyncio.new_event_loop()
    try:

        @settings(
            max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow]
        )
        @given(seeded(), st.sampled_from(Flavour))
        @example(SeededRandom(114), Flavour.PX4)  # found the forged-timestamp lock-out (signed)
        def fuzz(rnd: random.Random, flavour: Flavour) -> None:
            FED[key] += run(rnd, signed, flavour, loop)

        fuzz()
    finally:
        loop.close()
    assert FED[key] >= EXAMPLES * (PER_EXAMPLE + 1)


def test_link_fuzz_volume() -> None:
    total = FED["link_signed"] + FED["link_unsigned"]
    if total == 0:
        pytest.skip("run with the link fuzz tests")
    assert total >= MIN_VOLUME


def test_a_truncated_datagram_does_not_swallow_the_next_valid_one() -> None:
    """Found by this fuzzer: the parser kept a truncated frame's bytes across datagrams, so the
    next datagram's valid HEARTBEAT was read as the truncated frame's tail and lost (BAD_DATA).
    Fixed in PymavlinkLink._on_datagram: each datagram starts with a clean parser."""
    link = make_link(False, Flavour.PX4)
    enc = encoder(*TARGET)
    hb = pack(enc, enc.heartbeat_encode(2, 12, 129, 6 << 16, 4))
    link._on_datagram(hb[:7], AP_ADDR)
    link._on_datagram(hb, AP_ADDR)
    assert link.counters.rx_packets == 1
    assert link._tracker.status.armed


def test_wrong_source_frames_are_counted_not_taken() -> None:
    link = make_link(True, Flavour.PX4)
    for sysid, compid in ((2, 1), (1, 2), (255, 190)):
        enc = encoder(sysid, compid, KEY)
        link._on_datagram(pack(enc, enc.heartbeat_encode(2, 12, 129, 6 << 16, 4)), EVIL_ADDR)
    unsigned = encoder(*TARGET)
    link._on_datagram(pack(unsigned, unsigned.heartbeat_encode(2, 12, 129, 6 << 16, 4)), EVIL_ADDR)
    assert (link.counters.rx_foreign, link.counters.rx_bad, link.counters.rx_packets) == (3, 1, 0)
    assert link._tracker.status.last_heartbeat is None
    assert link._ep.peer is None


def test_a_forged_frame_cannot_lock_the_autopilot_stream_out() -> None:
    """Found by this fuzzer (signed mode): pymavlink records a stream's signing timestamp before it
    checks the signature, so one forged frame (no key: any signature) claiming the autopilot's
    stream with a far-future timestamp made every genuine frame after it a "replay": the link was
    lost for good. Fixed by PymavlinkLink's check_signature_first (signature first)."""
    link = make_link(True, Flavour.PX4)
    enc = encoder(*TARGET, KEY)
    forged = bytearray(pack(enc, enc.heartbeat_encode(2, 12, 129, 6 << 16, 4)))
    forged[-12:-6] = b"\xff" * 6  # timestamp 2^48 - 1, signature now wrong
    link._on_datagram(bytes(forged), EVIL_ADDR)
    assert link.counters.rx_bad == 1
    link._on_datagram(pack(enc, enc.heartbeat_encode(2, 12, 129, 6 << 16, 4)), AP_ADDR)
    assert link.counters.rx_packets == 1
    assert link._tracker.status.armed
    # and replays of a genuine frame are still refused
    replay = pack(enc, enc.heartbeat_encode(2, 12, 0, 6 << 16, 4))
    link._on_datagram(replay, AP_ADDR)
    link._on_datagram(replay, AP_ADDR)
    assert (link.counters.rx_packets, link.counters.rx_bad) == (2, 2)
