"""Issue 19: a vehicle's serial device vanishes in flight (USB re-enumeration, a radio unplugged)
and comes back; judged by the world's truth, as the fault suite judges (tests/sitl/test_faults.py),
on pymavlink (lockstep) and on mavsdk (real time: MAVSDK does not reopen the device itself; the
link watches the path and re-adds the connection, flightapp.links.mavsdk_link._keep_serial).

0.5 s is shorter than the link's heartbeat timeout and PX4's COM_OF_LOSS_T: the link reopens the
device and the mission rides through. 3 s is a lost link: the supervisor's rule for it acts (the
same as for a lost UDP link), and everything ends disarmed on the ground."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.sitl.faults import (
    PYM,
    SAFE_IMPACT_MPS,
    SHORT_PLAN,
    FaultCase,
    Outcome,
    measure,
    outcome_of,
)
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

SERIAL = "vehicles[0].link.url=serial:///dev/ttyACM0:921600"  # astec (PX4) on a serial line


def _vanish(duration_s: float) -> str:
    return f"sim={{faults: [{{kind: link_vanish, target: astec, at: 5.0, duration: {duration_s}}}]}}"


CASES = [
    FaultCase("serial_vanish_500ms", "serial: astec's device gone for 0.5 s",
              (SERIAL, _vanish(0.5)), Outcome.COMPLETED),
    FaultCase("serial_vanish_3s", "serial: astec's device gone for 3 s",
              (SERIAL, _vanish(3.0)), Outcome.AUTOLAND, detect_within_s=1.6),
]  # fmt: skip


@pytest.mark.timeout(300)
@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_serial_device_vanishes_in_flight(case: FaultCase, tmp_path: Path) -> None:
    assert case.overrides[0] not in PYM
    s = fly_sitl(case.mission, tmp_path, list(case.faults_set()))
    texts = [e.text for e in s.events]
    row = measure(case, s)
    assert outcome_of(s) is case.expected, texts
    assert s.sim is not None
    assert s.sim.safe, (s.sim.as_json(), texts)
    assert s.sim.faults  # the device did vanish
    assert row.bar_impact_mps < SAFE_IMPACT_MPS, row
    if case.expected is Outcome.COMPLETED:
        assert s.completed
    else:
        assert row.detected_s is not None, texts
        assert row.detected_s <= case.detect_within_s, row
        assert row.safe_s is not None, row
        assert row.safe_s <= case.safe_within_s, row
    assert SHORT_PLAN in case.faults_set()


@pytest.mark.realtime
@pytest.mark.timeout(200)
def test_mavsdk_rides_through_a_half_second_serial_gap(tmp_path: Path) -> None:
    over = [
        "vehicles[0].link.backend=mavsdk",
        "vehicles[1].link.backend=mavsdk",
        SERIAL,
        "plan={steps: [{goto: {position: [0.0, 0.0, 1.0], yaw_deg: 0.0, duration: 4.0}}, land]}",
        "sim={faults: [{kind: link_vanish, target: astec, at: 2.0, duration: 0.5}]}",
    ]
    s = fly_sitl("hover.yaml", tmp_path, over, speed=1.0, max_duration_s=120.0)
    texts = [e.text for e in s.events]
    assert s.completed, texts
    assert s.sim is not None
    assert s.sim.safe, (s.sim.as_json(), texts)
    assert s.sim.faults  # the device did vanish
    serial = s.links[0]
    assert (serial.connects, serial.disconnects) == (2, 1)  # found gone once, reopened once
    assert s.sim.max_touchdown_speed("bar") < SAFE_IMPACT_MPS
    # what the autopilot missed of the app's frames while the device was gone (its uplink count)
    (gaps,) = [g for g in s.sim.vehicles[0].uplink if g.link == "api"]
    assert 0 < gaps.lost < 200, gaps  # 0.5 s of 100 Hz setpoints and 30 Hz vision, or less
