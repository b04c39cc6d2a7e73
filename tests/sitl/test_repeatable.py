"""Two lockstep SITL flights of one mission log the same /control records, bit for bit
(docs/sitl.md): the same frames at the same virtual times, the same estimates, the same commands."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.log.flightlog import read_channel
from flightapp.log.records import CONTROL
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

# the hover with a short hold: take-off (the bar lifts, the cables tauten), the plan, the landing
SHORT = ["vehicles[0].link.backend=pymavlink", "plan.steps[0].goto.duration=2.0"]


def _control(tmp: Path) -> list[bytes]:
    s = fly_sitl("hover.yaml", tmp, SHORT)
    assert s.completed, s.abort_reason
    assert s.log is not None
    # every field but latency_s, which is the probe's wall-clock view of the cycle
    return [repr((t, d.phase, d.frame, d.bar, d.vehicles, d.setpoints, d.u, d.xi, d.err)).encode()
            for t, d in read_channel(Path(s.log), CONTROL)]  # fmt: skip


@pytest.mark.timeout(300)
def test_two_lockstep_flights_log_the_same_control_records(tmp_path: Path) -> None:
    a, b = _control(tmp_path / "a"), _control(tmp_path / "b")
    assert len(a) > 3000  # the whole flight, ~100 cycles a second
    first = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    assert first is None, (first, a[first] if first is not None else None)
    assert len(a) == len(b)
