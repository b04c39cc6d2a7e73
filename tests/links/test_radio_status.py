"""A telemetry radio's RADIO_STATUS on the pymavlink link: kept as the link's radio report (not the
autopilot's traffic), taken unsigned on a signed link as ArduPilot takes it, nothing else unsigned."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import ManualClock
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.mavlink.modes import Flavour

KEY = bytes(range(32))


def _link(clock: ManualClock, key: bytes | None) -> PymavlinkLink:
    st = LinkSettings(
        "v1", Backend.PYMAVLINK, Flavour.PX4, "udpin://127.0.0.1:0", target_system=1,
        signing_key=key,
    )  # fmt: skip
    return PymavlinkLink(st, clock)


def _radio_frame(rxerrors: int) -> bytes:
    radio = mavlink.MAVLink(None, srcSystem=51, srcComponent=68)
    return bytes(radio.radio_status_encode(200, 190, 87, 40, 42, rxerrors, 3).pack(radio))


def test_the_newest_report_with_its_age_and_not_as_autopilot_traffic() -> None:
    clock = ManualClock(100.0)
    link = _link(clock, None)
    assert link.traffic().radio is None  # no radio: none
    link._on_datagram(_radio_frame(5), ("127.0.0.1", 1))
    clock.advance(0.4)
    link._on_datagram(_radio_frame(9), ("127.0.0.1", 1))
    clock.advance(0.25)
    r = link.traffic().radio
    assert r is not None
    assert (r.rssi, r.remrssi, r.txbuf, r.noise, r.remnoise, r.rxerrors, r.fixed) == (
        200, 190, 87, 40, 42, 9, 3,
    )  # fmt: skip
    assert r.age_s == 0.25
    c = link.counters
    assert (c.rx_packets, c.rx_foreign, c.rx_bad, c.rx_lost) == (0, 0, 0, 0)


def test_on_a_signed_link_only_radio_status_may_come_unsigned() -> None:
    link = _link(ManualClock(), KEY)
    link._on_datagram(_radio_frame(1), ("127.0.0.1", 1))
    assert link.traffic().radio is not None
    assert link.counters.rx_bad == 0
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # the autopilot, unsigned
    link._on_datagram(bytes(ap.heartbeat_encode(2, 12, 0, 0, 4).pack(ap)), ("127.0.0.1", 1))
    assert link.counters.rx_bad == 1
    assert link.counters.rx_packets == 0
