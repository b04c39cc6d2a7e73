"""Issue 19 §2: the flight log's /link channel from a real (lockstep) flight: a record per second of
the flight's clock and one at the end, with figures that agree with what the flight did (the
control rate, the frames of the budget, the summary's counts), and the report's links table."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from flightapp.log.flightlog import read_channel
from flightapp.log.records import LINK
from flightapp.report.markdown import write_report
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

# vehicle 1 on an emulated 921600-baud line: a capacity (92160 B/s) to take the share of
OVER = [
    "vehicles[0].link.backend=pymavlink",
    "vehicles[1].link.backend=pymavlink",
    "vehicles[1].link.url=serial:///dev/ttyACM0:921600",
    "plan.steps[0].goto.duration=2.0",
]


@pytest.mark.timeout(300)
def test_the_log_has_the_links_at_one_hertz(tmp_path: Path) -> None:
    s = fly_sitl("hover.yaml", tmp_path, OVER, speed=math.inf)
    assert s.completed, s.abort_reason
    assert s.log is not None
    recs = [r for _t, r in read_channel(Path(s.log), LINK)]
    times = [r.t for r in recs]
    assert len(recs) >= 0.9 * s.duration_s
    gaps = [b - a for a, b in itertools.pairwise(times)]
    # 1 Hz on the flight's clock (the logger wakes every 0.1 s), the last one at the end
    assert all(0.99 <= g <= 1.15 for g in gaps[:-1]), gaps
    assert 0.0 <= gaps[-1] <= 1.15
    rate = 100.0  # the mission's mocap.rate_hz: one setpoint per control cycle
    sp = [r.links[k].setpoints_per_s for r in recs[:-1] for k in (0, 1)]
    busy = [x for x in sp if x is not None and x > 0.5 * rate]
    assert len(busy) >= 2 * 10  # most of the flight streams setpoints
    assert sorted(busy)[len(busy) // 2] == pytest.approx(rate, rel=0.05)
    for r in recs:
        udp, serial = r.links
        assert udp.capacity_bytes_per_s is None
        assert udp.tx_share is None
        assert serial.capacity_bytes_per_s == pytest.approx(92160.0)
        for f in (udp, serial):
            assert f.rx_lost == 0
            assert f.tx_dropped_queue == 0
            assert f.queue_bytes is not None
            assert f.queue_bytes < 1000
            # at least a 51-byte frame per setpoint, and less than the whole mission's need
            if f.setpoints_per_s and f.setpoints_per_s > 0.5 * rate and f.tx_bytes_per_s:
                assert 51 * f.setpoints_per_s <= f.tx_bytes_per_s * 1.02
                assert f.tx_bytes_per_s < 12000.0
    # the last record holds the summary's counts
    # each autopilot's mode as reported (the Foxglove layout's mode panel): the attitude mode of
    # its flavour while the setpoints streamed, and disarmed at the end
    flying = [r for r in recs if (r.links[0].setpoints_per_s or 0.0) > 50.0 and r.links[0].armed]
    assert flying
    assert {r.links[0].mode for r in flying} & {"OFFBOARD", "GUIDED_NOGPS"}
    assert recs[-1].links[0].armed is False
    assert recs[-1].links[1].armed is False
    last = recs[-1]
    for f, lt in zip(last.links, s.links, strict=True):
        assert f.tx_setpoints == lt.tx_setpoints
        assert f.tx_bytes == lt.tx_bytes
    md = write_report(Path(s.log), tmp_path / "report.md").read_text()
    assert "## Links" in md
    row = next(line for line in md.splitlines() if line.startswith(f"| {last.links[1].vehicle} |"))
    assert "% of 92160" in row
