"""The /link record: the derived rates over the window since the previous sample, the shares of
the budget's capacity, what an unmeasuring backend (MAVSDK) leaves null, and the record's round
trip through the log's encoder and its channel's decoder (synthetic clock: times are arguments)."""

from __future__ import annotations

import pytest

from flightapp.links.base import LinkTraffic
from flightapp.log.records import CHANNELS, LINK, LinkRecord, encode_record, json_schema
from flightapp.mavlink.budget import mission_flows
from flightapp.runtime.linkstats import LinkMeter
from flightapp.runtime.snapshot import link_view
from flightapp.safety.bandwidth import LinkBudget


def _traffic(vid: str, setpoints: int, tx: int, rx: int, lost: int, dropped: int) -> LinkTraffic:
    return LinkTraffic(vid, f"serial:///dev/{vid}:57600", 10 * setpoints, 1, lost, setpoints,
                       tx, rx, dropped, 40, 1, 0)  # fmt: skip


def _mavsdk(vid: str, setpoints: int) -> LinkTraffic:
    return LinkTraffic(vid, "udp://:14540", 0, 0, None, setpoints, None, None, None, None,
                       None, None)  # fmt: skip


def _budget(vid: str, capacity: float | None) -> LinkBudget:
    return LinkBudget(vid, "u", capacity, "test", 0.8, mission_flows(100.0, False))


def test_rates_are_over_the_window_since_the_previous_sample() -> None:
    meter = LinkMeter([_budget("a", 5760.0), _budget("b", None)], t_start=0.0)
    assert not meter.due(0.95)
    assert meter.due(1.0)
    first = meter.sample(1.0, (_traffic("a", 100, 9000, 3500, 0, 0), _mavsdk("b", 98)))
    a, b = first.links
    # from zero at the start (the links count from when they were made)
    assert first.window_s == pytest.approx(1.0)
    assert a.setpoints_per_s == pytest.approx(100.0)
    assert a.tx_bytes_per_s == pytest.approx(9000.0)
    assert a.tx_share == pytest.approx(9000.0 / 5760.0)
    assert a.rx_share == pytest.approx(3500.0 / 5760.0)
    assert a.capacity_bytes_per_s == 5760.0
    assert b.setpoints_per_s == pytest.approx(98.0)
    # MAVSDK owns its transport: nothing measured is invented
    for unknown in (b.tx_bytes_per_s, b.rx_bytes_per_s, b.rx_lost_per_s, b.tx_dropped_per_s,
                    b.tx_share, b.capacity_bytes_per_s, b.rx_lost, b.queue_bytes):  # fmt: skip
        assert unknown is None
    # a second window of 0.5 s: the differences over 0.5 s
    second = meter.sample(1.5, (_traffic("a", 150, 11000, 4500, 3, 2), _mavsdk("b", 148)))
    a2 = second.links[0]
    assert second.window_s == pytest.approx(0.5)
    assert a2.setpoints_per_s == pytest.approx(100.0)
    assert a2.tx_bytes_per_s == pytest.approx(4000.0)
    assert a2.rx_bytes_per_s == pytest.approx(2000.0)
    assert a2.rx_lost_per_s == pytest.approx(6.0)
    assert a2.tx_dropped_per_s == pytest.approx(4.0)
    assert a2.rx_lost == 3
    assert a2.tx_dropped_queue == 2
    assert meter.latest is second
    assert not meter.due(2.4)
    assert meter.due(2.5)


def test_the_dashboard_view_flags_over_budget_and_dropping() -> None:
    meter = LinkMeter([_budget("a", 5760.0), _budget("b", 20000.0)])
    rec = meter.sample(
        1.0, (_traffic("a", 100, 9000, 100, 0, 0), _traffic("b", 100, 900, 100, 0, 0))
    )
    over, fine = link_view(rec.links[0]), link_view(rec.links[1])
    assert over.over_budget
    assert not over.dropping
    assert not fine.over_budget
    assert not fine.dropping
    rec = meter.sample(
        2.0, (_traffic("a", 200, 9000, 100, 0, 0), _traffic("b", 200, 1800, 200, 1, 0))
    )
    assert link_view(rec.links[1]).dropping  # one sequence gap in the last second
    rec = meter.sample(
        3.0, (_traffic("a", 300, 9000, 100, 0, 0), _traffic("b", 300, 2700, 300, 1, 0))
    )
    assert not link_view(rec.links[1]).dropping  # nothing new lost: no longer flagged


def test_a_link_record_round_trips_through_its_channel() -> None:
    assert CHANNELS["/link"] is LINK
    meter = LinkMeter([_budget("a", 5760.0)])
    rec = meter.sample(1.0, (_traffic("a", 100, 9000, 3500, 1, 0), _mavsdk("b", 100)))
    back = LINK.decoder().decode(encode_record(rec))
    assert isinstance(back, LinkRecord)
    assert back == rec
    schema = json_schema(LINK)
    assert schema["$id"].startswith("flightapp.LinkRecord/")
    assert "links" in schema["required"]
