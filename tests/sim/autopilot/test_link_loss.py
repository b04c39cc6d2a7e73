"""The mock autopilot's uplink gap count per sender (as PX4's MavlinkReceiver keeps it) and the
links' seeded frame loss (faults.LoseFrames, sim.faults link_loss), without sockets."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import ManualClock
from flightapp.sim.autopilot import AutopilotConfig, LoseFrames, MockAutopilot, fault_from_dict
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.free_vehicle import FreeVehicle
from flightapp.sim.truth import SenderGaps


def _ap() -> tuple[MockAutopilot, ManualClock]:
    clock = ManualClock()
    ap = MockAutopilot(AutopilotConfig("px4", links=links_for_tests()), FreeVehicle(), clock)
    ap.attach_offline_links()
    return ap, clock


def _frame(mav: mavlink.MAVLink, seq: int) -> bytes:
    mav.seq = seq
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))


def _deliver(ap: MockAutopilot, link: str, data: bytes) -> None:
    """Through the link (where the loss is) and the receive queue to the endpoint."""
    ap.endpoint.links[link].link.on_datagram(data, ("127.0.0.1", 5))
    while not ap.endpoint.rx_queue.empty():
        dg = ap.endpoint.rx_queue.get_nowait()
        ap.handle_datagram(dg.link, dg.data, dg.addr)


def test_gaps_are_counted_per_sender_and_link_across_the_wrap() -> None:
    ap, _ = _ap()
    a = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    b = mavlink.MAVLink(None, srcSystem=246, srcComponent=190)
    for seq in (250, 251, 253, 255, 0, 4):  # lost: 252, 254, 1, 2, 3
        _deliver(ap, "api", _frame(a, seq))
    for seq in (7, 8, 9):  # another sender, interleaved: its own sequence
        _deliver(ap, "api", _frame(b, seq))
        _deliver(ap, "gcs", _frame(a, seq))  # the same ids on another link: counted apart
    assert ap.uplink_gaps() == (
        SenderGaps("api", 245, 190, 6, 5),
        SenderGaps("api", 246, 190, 3, 0),
        SenderGaps("gcs", 245, 190, 3, 0),
    )


def test_loss_both_ways_is_seeded_counted_and_ends_with_its_duration() -> None:
    def run(seed: int) -> tuple[int, int, int, int]:
        ap, clock = _ap()
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        # a frame lost before the first one received is no gap: the sequence starts clean
        _deliver(ap, "api", _frame(mav, 0))
        ap.inject(LoseFrames(0.3, "both", duration_s=10.0, seed=seed))
        link = ap.endpoint.links["api"].link
        down = 0  # offline links send nothing: each transport's send() asks the link this first
        for k in range(1, 200):
            _deliver(ap, "api", _frame(mav, k % 256))
            down += link.lost_down_now()
        clock.advance(10.0)  # the loss is over
        for k in range(200, 220):
            _deliver(ap, "api", _frame(mav, k % 256))
            down += link.lost_down_now()
        assert down == link.lost_down
        (gaps,) = [g for g in ap.uplink_gaps() if g.link == "api"]
        # every frame the link lost towards the autopilot is a gap in the sender's sequence
        assert gaps.lost == link.lost_up
        assert gaps.received + gaps.lost == 220
        assert ap.line_truth().lost_up == link.lost_up
        return link.lost_up, link.lost_down, gaps.received, ap.line_truth().lost_down

    first = run(7)
    assert first == run(7)  # seeded: the same frames lost
    assert first != run(8)
    lost_up, lost_down, _, _ = first
    assert 30 < lost_up < 90  # about 30 % of the first 200
    assert 30 < lost_down < 90


def test_link_loss_from_a_scenario_dict() -> None:
    f = fault_from_dict({"type": "link_loss", "probability": 0.1, "direction": "in"})
    assert f == LoseFrames(0.1, "in")
    with pytest.raises(ValueError, match="direction"):
        fault_from_dict({"type": "link_loss", "probability": 0.1, "direction": "up"})
    with pytest.raises(ValueError, match="probability"):
        LoseFrames(1.5)
