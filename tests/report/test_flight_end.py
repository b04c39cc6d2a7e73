"""A flight aborted mid-plan is logged until everything is at rest: the bar's descent to the ground
is in /monitor, the summary measures its end, the report says so first, the plot marks it."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from flightapp.log.flightlog import read_log
from flightapp.log.records import EventRecord, MonitorRecord, SummaryRecord
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.ipc import send_command
from flightapp.sim.lockstep import LoopClock
from tests.sitl.test_operator import _run, _until_phase

pytestmark = pytest.mark.sitl


def _abort_mid_plan(tmp: Path) -> tuple[FlightSummary, Path]:
    async def client(sock: Path) -> dict[str, object]:
        await _until_phase(sock, "plan")
        await LoopClock().sleep(2.0)
        return await send_command(sock, "abort")

    s, res = _run(client, tmp=tmp)
    assert isinstance(res, dict)
    assert res["accepted"] is True
    assert s.aborted
    assert s.log is not None
    return s, Path(s.log)


@pytest.fixture(scope="module")
def aborted(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlightSummary, Path]:
    return _abort_mid_plan(tmp_path_factory.mktemp("abort"))


@pytest.fixture(scope="module")
def aborted_log(aborted: tuple[FlightSummary, Path]) -> Path:
    return aborted[1]


def test_the_log_holds_the_bars_descent_until_at_rest(
    aborted: tuple[FlightSummary, Path],
) -> None:
    truth, aborted_log = aborted[0].sim, aborted[1]
    recs = list(read_log(aborted_log))
    mon = [r.data for r in recs if isinstance(r.data, MonitorRecord)]
    events = [r.data for r in recs if isinstance(r.data, EventRecord)]
    summary = next(r.data for r in recs if isinstance(r.data, SummaryRecord))
    assert mon, "no /monitor records after the abort"
    z = np.array([m.bar.p[2] for m in mon], dtype=float)
    vz = np.array([m.bar.v[2] for m in mon], dtype=float)
    # the bar was carried at 1 m at the abort and ends on the ground
    assert z[0] > 0.5
    assert z[-1] < 0.1
    assert -vz.min() > 0.2  # it came down, as measured
    assert mon[0].autopilots[0].armed
    assert not mon[-1].autopilots[0].armed
    assert not mon[-1].autopilots[1].armed
    texts = [e.text for e in events]
    assert texts[-1].startswith("at rest: both disarmed")
    i_disarmed = texts.index("both vehicles disarmed")
    t_disarmed = events[i_disarmed].t
    assert max(r.t for r in recs if isinstance(r.data, MonitorRecord)) > t_disarmed
    end = summary.end
    assert end is not None
    assert end.at_rest
    # the touchdown speed measured from the mocap estimate against the SITL world's truth
    assert truth is not None
    t_abort = next(e.t for e in events if e.text.startswith("abort:"))
    assert end.bar_touchdown_mps is not None
    assert end.bar_touchdown_mps == pytest.approx(
        truth.max_touchdown_speed("bar", after=t_abort), rel=0.15
    )
    assert end.bar_p is not None
    assert end.bar_p[2] is not None
    assert end.bar_p[2] < 0.1
    assert end.bar_err_m is not None
    assert end.bar_err_m > 0.5


def test_the_report_of_an_aborted_flight_starts_with_the_abort(
    aborted_log: Path, tmp_path: Path
) -> None:
    from flightapp.report.markdown import write_report

    out = write_report(aborted_log, tmp_path / "r.md")
    head = out.read_text().splitlines()[:6]
    text = "\n".join(head)
    assert "ABORTED" in text
    assert "operator abort (from ipc operator)" in text
    assert "m/s" in text  # the bar's touchdown speed
    assert (tmp_path / "r.png").stat().st_size > 10_000


def test_the_plot_marks_the_phases_and_events_on_the_events_clock(
    aborted_log: Path, tmp_path: Path
) -> None:
    from flightapp.report.plot import event_marks, load_series, phase_spans, plot_flight

    s = load_series(aborted_log)
    spans = phase_spans(s)
    names = [name for _, _, name in spans]
    assert names[:2] == ["takeoff", "lift"]
    assert names[-2:] == ["plan", "aborting in flight"]
    assert all(t0 <= t1 for t0, t1, _ in spans)
    assert all(a[1] <= b[0] for a, b in itertools.pairwise(spans))
    labels = {label: t for t, label, _ in event_marks(s)}  # long texts cut at 40 characters
    t_abort = next(t for label, t in labels.items() if label.startswith("abort: operator abort"))
    assert t_abort == next(e.t for e in s.events if e.text.startswith("abort:"))
    # the same clock as the events: the plan span ends at the abort, the monitor span after it
    assert spans[-2][1] == pytest.approx(t_abort, abs=0.02)
    assert spans[-1][0] == pytest.approx(t_abort, abs=0.02)
    assert "both autopilots commanded to LAND" in labels
    assert any(label.startswith("at rest") for label in labels)
    assert spans[-1][1] == pytest.approx(max(s.m_t))
    out = plot_flight(aborted_log, tmp_path / "f.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
