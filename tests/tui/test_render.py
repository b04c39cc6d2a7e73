"""The dashboard's pure pieces: sparklines, gauges, the top-down sketch, the safety banner."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightapp.runtime.snapshot import LinkView
from flightapp.tui import render as R
from tests.tui.served import synthetic_snapshot


def test_sparkline_scales_from_zero_to_the_maximum() -> None:
    assert R.sparkline([0.0, 1.0, 2.0, 4.0], 10) == "▁▃▅█"
    assert R.sparkline([1.0, 2.0, 3.0], 2) == "▆█"  # only the last `width` values
    assert R.sparkline([math.nan, 3.0], 5) == " █"  # a missing sample is a gap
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


def _rendered(renderable: object, width: int) -> tuple[list[str], set[str]]:
    """The lines of a Rich renderable at `width` columns, and the styles it drew with."""
    from rich.console import Console

    console = Console(width=width, record=True, color_system="truecolor")
    segments = list(console.render(renderable))  # type: ignore[arg-type]
    text = "".join(seg.text for seg in segments)
    styles = {str(seg.style) for seg in segments if seg.style is not None}
    return [ln.rstrip() for ln in text.splitlines()], styles


def test_safety_banner_is_three_lines_on_the_states_colour_with_its_reason_wrapped() -> None:
    reason = "operator abort (from ipc operator): both autopilots commanded to LAND"
    lines, styles = _rendered(R.safety_banner("ABORT", reason), width=42)
    assert len(lines) == 3  # the reason wraps beside the block, never below it
    assert lines[1].strip().startswith("ABORT")
    words = " ".join(ln[15:].strip() for ln in lines)
    assert words.split() == reason.split()
    assert any("on red3" in st for st in styles), styles


def test_state_colours_are_the_ones_docs_dashboard_md_names() -> None:
    """docs/dashboard.md lists each safety state's and outcome's colour: the code draws those."""
    import re
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "dashboard.md").read_text()
    # 256-colour entries: Textual's theme re-maps the 16 ANSI colours (its "blue" drew purple)
    colour = {"green": "green3", "yellow": "gold1", "blue": "dodger_blue2",
              "orange": "dark_orange", "red": "red3", "magenta": "magenta3"}  # fmt: skip
    seen = 0
    for table, names in ((R.STATE_STYLE, "states"), (R.OUTCOME_STYLE, "outcomes")):
        line = next(ln for ln in doc.splitlines() if f"colour of the {names}:" in ln)
        line = line.split(f"colour of the {names}:")[1].split(".")[0]
        pairs = re.findall(r"([A-Z][A-Z ]*[A-Z]) (green|yellow|blue|orange|red|magenta)", line)
        assert {name for name, _ in pairs} == set(table), (names, pairs)
        for name, c in pairs:
            assert table[name].endswith(f"on {colour[c]}"), (name, table[name], c)
            seen += 1
    assert seen == len(R.STATE_STYLE) + len(R.OUTCOME_STYLE)


def test_numbers_and_clocks() -> None:
    assert R.num(None) == R.NONE
    assert R.num(math.nan) == R.NONE
    assert R.num(1.234, ".1f", "ms") == "1.2 ms"
    assert R.clock(125.25) == "02:05.2"
    assert R.age(0.0042) == "4 ms"
    assert R.age(2.5) == "2.5 s"


def test_the_top_view_holds_still_while_the_bodies_only_jitter() -> None:
    """Mocap noise of a few millimetres at rest: the same frame every time, so the sketch does not
    jump; a real move out of the frame gets a new one, on a round scale."""
    import random

    rng = random.Random(3)
    # centred half-way between two of the grid's centres: rounding alone would flip between them
    base = [(0.125, 0.0), (1.325, 0.01), (-1.075, -0.01)]
    noisy = [
        [(x + rng.gauss(0, 0.003), y + rng.gauss(0, 0.003)) for x, y in base] for _ in range(200)
    ]
    assert len({R.fit_view(pts, 36, 5) for pts in noisy}) > 1  # without the held frame
    views: set[R.View] = set()
    for pts in noisy:
        views.add(R.fit_view(pts, 36, 5, prev=next(iter(views)) if views else None))
    assert len(views) == 1
    (v,) = views
    assert v.across in (4.0, 5.0)
    moved = R.fit_view([(x + 3.0, y) for x, y in base], 36, 5, prev=v)
    assert moved != v
    assert moved.cx == pytest.approx(3.0, abs=0.25)


def test_the_link_line_fits_a_panel_and_colours_what_is_wrong() -> None:
    ok = LinkView(True, 4521.0, 3400.0, 25.0, 5760.0, 0.785, 0.59, 0.8, 0, 0.0, 0, 0.0, 0)
    line = R.link_line(ok, "pymavlink")
    assert line.plain == "↑4.5 kB/s 78 %  ↓3.4 kB/s  lost 0  queue 0 B"
    assert len(line.plain) <= 46  # a vehicle panel's width at 100x30

    def red(lv: LinkView) -> list[str]:
        t = R.link_line(lv, "pymavlink")
        return [t.plain[s.start : s.end] for s in t.spans if "red" in str(s.style)]

    assert red(ok) == []
    assert red(dataclasses.replace(ok, tx_share=0.93)) == ["↑4.5 kB/s", " 93 %"]  # over 80 %
    assert red(dataclasses.replace(ok, rx_lost=3, rx_lost_per_s=3.0)) == ["  lost 3"]
    assert red(dataclasses.replace(ok, rx_lost=3)) == []  # lost earlier, not in the last second
    mavsdk = LinkView(False, None, None, 100.0, None, None, None, 0.8, None, None, None, None, None)
    assert R.link_line(mavsdk, "mavsdk").plain == "— (mavsdk: not measured)  setpoints 100/s"
    assert R.link_line(None, "pymavlink").plain == "— (no sample yet)"
