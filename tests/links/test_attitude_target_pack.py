"""PymavlinkLink packs SET_ATTITUDE_TARGET itself (the control cycle's hot path): the bytes must be
exactly what pymavlink's encoder makes for the same MAVLink object, signed or not, and the signed
packets must verify with the key (and advance the signing timestamp as pymavlink does)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import ManualClock
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import ATTITUDE_TARGET_IGNORE_BODY_RATES, PymavlinkLink
from flightapp.mavlink.modes import Flavour
from flightapp.mavlink.udp import EndpointStats

KEY = bytes(range(32))


def _link(signed: bool, clock: ManualClock) -> PymavlinkLink:
    settings = LinkSettings(
        "v1",
        Backend.PYMAVLINK,
        Flavour.PX4,
        "udpin://127.0.0.1:0",
        target_system=7,
        target_component=1,
        signing_key=KEY if signed else None,
    )
    return PymavlinkLink(settings, clock, unix_time=lambda: 1_700_000_000.0)


def _setpoint(q: list[float], thrust: float) -> AttitudeThrustSetpoint:
    return AttitudeThrustSetpoint(np.array(q), 0.0, 0.0, 0.0, thrust, 0.0, 0.0, False, False)


class _Capture:
    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.stats = EndpointStats()  # the link reads its drop count around each setpoint

    def send(self, data: bytes) -> bool:
        self.sent.append(bytes(data))
        return True


@pytest.mark.parametrize("signed", [False, True])
def test_packed_bytes_are_pymavlinks(signed: bool) -> None:
    clock = ManualClock()
    link = _link(signed, clock)
    cap = _Capture()
    link._ep = cap  # type: ignore[assignment]
    ref = mavlink.MAVLink(None, srcSystem=link.settings.own_system, srcComponent=190)
    if signed:
        ref.signing.secret_key = KEY
        ref.signing.sign_outgoing = True
        ref.signing.link_id = 0
        ref.signing.timestamp = link._mav.signing.timestamp
    rnd = random.Random(5)
    for k in range(300):
        clock.advance(rnd.uniform(0.0, 0.05))
        q = [rnd.uniform(-1, 1) for _ in range(4)]
        n = math.sqrt(sum(x * x for x in q))
        q = [x / n for x in q]
        if k % 50 == 0:
            q = [1.0, 0.0, 0.0, 0.0]
        if k % 70 == 1:
            q = [0.0, 0.0, 0.0, 0.0]
        thrust = 0.0 if k % 40 == 0 else rnd.uniform(0, 1)
        boot = int((clock.now() - link._t0) * 1000) & 0xFFFFFFFF
        link.send_attitude_target(_setpoint(q, thrust))
        msg = ref.set_attitude_target_encode(
            boot, 7, 1, ATTITUDE_TARGET_IGNORE_BODY_RATES, q, 0.0, 0.0, 0.0, thrust
        )
        assert cap.sent[-1] == bytes(msg.pack(ref)), k
        ref.seq = (ref.seq + 1) % 256  # as MAVLink.send() does
    assert link.counters.tx_setpoints == 300
    if signed:
        assert link._mav.signing.timestamp == ref.signing.timestamp


def test_signed_packets_verify_and_decode() -> None:
    link = _link(True, ManualClock())
    cap = _Capture()
    link._ep = cap  # type: ignore[assignment]
    link.send_attitude_target(_setpoint([0.5, 0.5, 0.5, 0.5], 0.42))
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = None
    (msg,) = rx.parse_buffer(cap.sent[0])
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert msg._signed
    assert msg.target_system == 7
    assert abs(msg.thrust - 0.42) < 1e-6
    assert list(msg.q) == [0.5, 0.5, 0.5, 0.5]


def test_every_packet_advances_the_sequence_number() -> None:
    """Receivers (PX4, ArduPilot, QGroundControl) count lost packets from gaps in the MAVLink seq:
    setpoints and every other message share one counter that wraps at 256."""
    link = _link(False, ManualClock())
    cap = _Capture()
    link._ep = cap  # type: ignore[assignment]
    for k in range(300):
        if k % 3 == 0:
            link.send_vision(np.zeros(3), (0.0, 0.0, 0.0))
        else:
            link.send_attitude_target(_setpoint([1.0, 0.0, 0.0, 0.0], 0.5))
    seqs = [p[4] for p in cap.sent]  # MAVLink 2 header: STX, len, incompat, compat, seq
    assert seqs == [k % 256 for k in range(300)]
