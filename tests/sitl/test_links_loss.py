"""Issue 19 §2: drops in both directions. A lockstep hover through links that lose frames at random
(sim.faults link_loss, seeded) both ways: the app's downlink gap count (`rx_lost`) and the mock
autopilot's uplink gap count (per sender, as PX4's receiver keeps it) are judged against what the
links themselves lost (the world's truth); the serial line acts as a SiK radio, and the /link
record carries its RADIO_STATUS figures.

A gap is only seen between two frames received: the loss starts at 2 s of the world's clock (the
links have carried frames both ways by then; the preflight runs at about 2 s) and stops at 20 s,
well before the flight ends, so that no frame lost before the first one received or after the
last one is in the truth but in no gap count."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightapp.log.flightlog import read_channel
from flightapp.log.records import LINK
from flightapp.sim.truth import SenderGaps
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

LOSS = 0.03
OVER = [
    "vehicles[0].link.backend=pymavlink",  # astec (PX4 mock) on UDP
    "vehicles[1].link.backend=pymavlink",
    "vehicles[1].link.url=serial:///dev/ttyACM0:921600",  # tarot (ArduPilot mock), a radio
    "plan.steps[0].goto.duration=2.0",
    # one lost 1 Hz HEARTBEAT must not be a lost link: three in a row are (the default 1.5 s
    # is one; on a lossy radio the mission says so, docs/links.md)
    "safety.link_lost_s=3.5",
    "sim={radios: [tarot], faults: ["
    f"{{kind: link_loss, target: astec, clock: world, at: 2.0, duration: 18.0, probability: {LOSS}}},"
    f"{{kind: link_loss, target: tarot, clock: world, at: 2.0, duration: 18.0, probability: {LOSS}}}"
    "]}",
]


def _app_sender(gaps: tuple[SenderGaps, ...]) -> SenderGaps:
    """The app's sequence on the API link (the ground station's ids, the only sender there)."""
    api = [g for g in gaps if g.link == "api"]
    assert len(api) == 1, gaps
    return api[0]


@pytest.mark.timeout(300)
def test_losses_both_ways_are_counted_by_both_ends(tmp_path: Path) -> None:
    s = fly_sitl("hover.yaml", tmp_path, OVER, speed=math.inf)
    assert s.completed, s.abort_reason
    assert s.sim is not None
    assert s.sim.safe, s.sim.as_json()
    for lt, v in zip(s.links, s.sim.vehicles, strict=True):
        line = v.api_link
        sender = _app_sender(v.uplink)
        # the loss did happen, both ways (3 % of some thousands of frames each way)
        assert line.lost_down > 20, (lt.vehicle_id, line)
        assert line.lost_up > 20, (lt.vehicle_id, line)
        # downlink: every frame the line lost towards the app is a gap in the autopilot's sequence
        # as the app received it (a full emulated buffer would drop frames too: counted apart)
        assert lt.rx_lost == line.lost_down + line.overflow_down, (lt.vehicle_id, line)
        # uplink: the autopilot's count of the app's gaps is the frames the line lost, plus those
        # the app numbered but dropped at its own queue bound (never sent)
        assert lt.tx_dropped_queue is not None
        assert sender.lost == line.lost_up + lt.tx_dropped_queue, (lt.vehicle_id, line, sender)
        assert sender.received > 1000
    astec, tarot = s.sim.vehicles
    assert astec.api_link.radio_status == 0  # UDP: no radio
    assert tarot.api_link.radio_status >= 0.9 * s.duration_s  # one a second
    assert tarot.api_link.overflow_down == 0  # 921600 baud carries the mission with room
    # the /link records: the radio's report on the serial link only, about 1 s old at the most
    recs = [r for _t, r in read_channel(Path(s.log or ""), LINK)]
    assert all(r.links[0].radio is None for r in recs)
    radios = [r.links[1].radio for r in recs if r.links[1].radio is not None]
    assert len(radios) >= 0.8 * len(recs)
    for radio in radios:
        assert radio.age_s is not None
        assert 0.0 <= radio.age_s <= 1.2
        # a 92 kB/s line with 9 kB/s offered: what waits is the last 5 ms step's frames at most
        assert radio.txbuf >= 75
        assert (radio.rssi, radio.remrssi) == (200, 195)
    # the radio's rxerrors are what it lost towards the app: all of it, once the loss stopped
    last = radios[-1]
    assert last.rxerrors == tarot.api_link.lost_down
    assert s.links[1].radio is not None
    assert s.links[1].radio.rxerrors == tarot.api_link.lost_down
