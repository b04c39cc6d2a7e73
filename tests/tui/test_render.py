"""The dashboard's pure pieces: sparklines, gauges, the top-down sketch, the safety banner."""

from __future__ import annotations

import dataclasses
import math

from flightapp.tui import render as R
from tests.tui.served import synthetic_snapshot


def test_sparkline_scales_from_zero_to_the_maximum() -> None:
    assert R.sparkline([0.0, 1.0, 2.0, 4.0], 10) == "▁▃▅█"
    assert R.sparkline([1.0, 2.0, 3.0], 2) == "▆█"  # only the last `width` values
    assert R.sparkline([math.nan, 3.0], 5) == "█"
    assert R.sparkline([], 5) == ""
    assert R.sparkline([0.0, 0.0], 5) == "▁▁"


def test_gauge_is_red_outside_the_limits_and_marks_them() -> None:
    inside = R.gauge(10.0, 2.0, 20.0, width=25)
    assert "10.0 N" in inside.plain
    assert "[2.0, 20.0]" in inside.plain
    assert inside.plain[:25].count("|") == 2
    assert {str(s.style) for s in inside.spans} >= {"green"}
    over = R.gauge(24.0, 2.0, 20.0, width=25)
    assert "bold red" in {str(s.style) for s in over.spans}
    under = R.gauge(1.0, 2.0, 20.0, width=25)
    assert "bold red" in {str(s.style) for s in under.spans}
    # a replayed log has no limits: the value alone, never red
    nolim = R.gauge(7.0, math.nan, math.nan, width=25)
    assert "[" not in nolim.plain
    assert "bold red" not in {str(s.style) for s in nolim.spans}
    assert R.NONE in R.gauge(None, 2.0, 20.0).plain


def test_sketch_puts_the_bodies_where_they_are() -> None:
    snap = synthetic_snapshot()
    rows = R.sketch(snap, width=31, height=9).plain.splitlines()[:9]
    (r1, c1) = next((r, ln.index("1")) for r, ln in enumerate(rows) if "1" in ln)
    (r2, c2) = next((r, ln.index("2")) for r, ln in enumerate(rows) if "2" in ln)
    (ro, co) = next((r, ln.index("o")) for r, ln in enumerate(rows) if "o" in ln)
    assert c2 < co < c1  # vehicle 1 at x = +1, vehicle 2 at x = -1, the bar between
    assert r1 == r2 == ro
    # move vehicle 1 north (+y): it is drawn on a higher row
    v1 = dataclasses.replace(snap.vehicles[0], position=(1.0, 1.0, 2.3))
    drawn = R.sketch(dataclasses.replace(snap, vehicles=(v1, snap.vehicles[1])), 31, 9).plain
    lines = drawn.splitlines()[:9]
    assert next(r for r, ln in enumerate(lines) if "1" in ln) < next(
        r for r, ln in enumerate(lines) if "2" in ln
    )
    empty = dataclasses.replace(
        snap,
        bar_position=None,
        reference_position=None,
        vehicles=tuple(dataclasses.replace(v, position=None) for v in snap.vehicles),  # type: ignore[arg-type]
    )
    assert "no pose yet" in R.sketch(empty).plain


def test_safety_banner_is_three_lines_on_the_states_colour() -> None:
    t = R.safety_banner("ABORT", "operator abort (from ipc operator)")
    lines = t.plain.splitlines()
    assert len(lines) == 3
    assert lines[1].strip().startswith("ABORT")
    assert "operator abort" in lines[1]
    assert any(str(s.style) == R.STATE_STYLE["ABORT"] for s in t.spans)
    assert R.STATE_STYLE["ABORT"].endswith("on red")
    assert R.STATE_STYLE["OK"].endswith("on green")


def test_numbers_and_clocks() -> None:
    assert R.num(None) == R.NONE
    assert R.num(math.nan) == R.NONE
    assert R.num(1.234, ".1f", "ms") == "1.2 ms"
    assert R.clock(125.25) == "02:05.2"
    assert R.age(0.0042) == "4 ms"
    assert R.age(2.5) == "2.5 s"
