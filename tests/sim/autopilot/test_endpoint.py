"""The mock autopilot's MAVLink endpoint (endpoint.py) without sockets."""

from __future__ import annotations

from flightapp.clock import ManualClock
from flightapp.sim.autopilot import AutopilotConfig, MockAutopilot
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.autopilot.transport import UdpLink
from flightapp.sim.free_vehicle import FreeVehicle


def test_a_full_receive_queue_drops_and_counts() -> None:
    ap = MockAutopilot(
        AutopilotConfig("px4", links=links_for_tests(), rx_queue_size=2),
        FreeVehicle(),
        ManualClock(),
    )
    ap.attach_offline_links()
    link = ap.endpoint.links["api"].link
    assert isinstance(link, UdpLink)
    for _ in range(5):
        link.on_datagram(b"\xfd", ("127.0.0.1", 5))
    assert ap.endpoint.rx_queue.qsize() == 2
    assert ap.counters.rx_dropped_queue_full == 3
    assert link.rx_dropped_queue_full == 3
