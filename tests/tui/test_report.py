"""`flightapp report`: the Markdown report of a flight log, its Fig. 5 PNG beside it."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from flightapp.cli import EXIT_INVALID, EXIT_OK, main
from flightapp.log.flightlog import FlightLogWriter
from flightapp.log.records import EventRecord
from flightapp.report.markdown import write_report
from flightapp.runtime.events import EventKind


def test_report_of_a_sitl_flight(
    sitl_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "reports" / "hover.md"
    assert main(["report", str(sitl_log), "-o", str(out)]) == EXIT_OK
    assert capsys.readouterr().out.strip() == str(out)
    md = out.read_text()
    assert md.startswith("# Flight report: hover\n")
    assert "| outcome | **COMPLETED** |" in md
    assert re.search(r"\| bar position error, RMS over the plan \| \d+\.\d\d cm \|", md)
    assert re.search(r"\| tension astec, min / max over the plan \| \d+\.\d / \d+\.\d N \|", md)
    # the links table: one row per vehicle, from the last /link record
    assert "## Links" in md
    assert re.search(r"\| astec \| \d+ \| \d+ \| \d+ \| \d+\.\d \| 0 \| 0 \| 0 \|", md)
    # every event, in order, up to the last one (from the summary: complete)
    rows = [ln for ln in md.splitlines() if re.match(r"\| +\d+\.\d\d \|", ln)]
    assert "| phase | connect |" in rows[0]
    assert rows[-2].endswith("| safe | both vehicles disarmed |")
    assert "| safe | at rest: both disarmed" in rows[-1]
    # the figure: a PNG beside the report, linked by a relative path
    link = re.search(r"!\[Fig\. 5 panels\]\(([^)]+)\)", md)
    assert link is not None
    assert link.group(1) == "hover.png"
    png = out.parent / link.group(1)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.path.getsize(png) > 20_000


def test_report_of_a_log_that_never_flew(tmp_path: Path) -> None:
    log = tmp_path / "crashed.mcap"
    w = FlightLogWriter(log)
    w.write("/event", 0.0, EventRecord(t=0.0, kind=EventKind.PHASE, text="connect"))
    w.write("/event", 1.5, EventRecord(t=1.5, kind=EventKind.FAULT, text="abort: mocap | lost"))
    w.close()
    out = write_report(log, tmp_path / "r.md")
    md = out.read_text()
    assert "No `/summary` record" in md
    assert "| 1.50 | fault | abort: mocap \\| lost |" in md  # table cells escaped
    assert "No figure:" in md
    assert "no control cycles" in md
    assert not (tmp_path / "r.png").exists()


def test_report_refuses_what_is_not_a_flight_log(tmp_path: Path) -> None:
    assert main(["report", str(tmp_path / "missing.mcap")]) == EXIT_INVALID
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert main(["report", str(junk)]) == EXIT_INVALID
