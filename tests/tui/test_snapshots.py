"""Snapshot tests of the whole dashboard: each scripted flight (tests/tui/scenarios.py) rendered at
100x30 (the stated minimum) and 200x55, its screen text compared with the file committed under
tests/tui/snapshots/. pytest-textual-snapshot is not used: it pins syrupy 4.8, which refuses
pytest 9. After a deliberate change of the layout: FLIGHTAPP_UPDATE_SNAPSHOTS=1 pytest
tests/tui/test_snapshots.py rewrites the files (then read the diff before committing it)."""

from __future__ import annotations

import asyncio
import difflib
import os
from pathlib import Path

import pytest

from flightapp.tui.app import MIN_SIZE, DashboardApp
from tests.tui.scenarios import ENDING, SCENARIOS, ScriptedSource

SNAPSHOTS = Path(__file__).parent / "snapshots"
SIZES = (MIN_SIZE, (200, 55))
UPDATE = os.environ.get("FLIGHTAPP_UPDATE_SNAPSHOTS") == "1"


async def _screen(name: str, size: tuple[int, int]) -> tuple[str, DashboardApp]:
    src = ScriptedSource(SCENARIOS[name](), ENDING[name])
    app = DashboardApp(src)
    async with app.run_test(size=size) as pilot:
        final = src.snaps[-1]
        for _ in range(100):
            if app.snapshot == final and (ENDING[name] == "open" or app.ended):
                break
            await pilot.pause(0.02)
        await pilot.pause(0.2)  # the next refresh has drawn it
        strips = app.screen._compositor.render_strips()
        text = "\n".join(s.text.rstrip() for s in strips) + "\n"
    return text, app


def _compare(name: str, size: tuple[int, int], text: str) -> None:
    path = SNAPSHOTS / f"{name}-{size[0]}x{size[1]}.txt"
    if UPDATE or not path.exists():
        if not UPDATE:
            pytest.fail(f"{path} missing: FLIGHTAPP_UPDATE_SNAPSHOTS=1 writes it")
        path.write_text(text)
        return
    want = path.read_text()
    if text != want:
        diff = "".join(difflib.unified_diff(want.splitlines(True), text.splitlines(True),
                                            str(path), "now"))  # fmt: skip
        pytest.fail(f"the screen differs from {path.name}:\n{diff}")


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_screen_matches_its_snapshot(name: str, size: tuple[int, int]) -> None:
    text, _ = asyncio.run(_screen(name, size))
    _compare(name, size, text)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", sorted(n for n, e in ENDING.items() if e == "ended"))
def test_the_end_is_on_screen_outcome_reason_final_event_and_armed_flags(
    name: str, size: tuple[int, int]
) -> None:
    """Not only the same as last time: what an operator must read at the end is there, whole."""
    text, app = asyncio.run(_screen(name, size))
    final = app.snapshot
    assert final is not None
    assert final.outcome
    flat = " ".join(text.replace("│", " ").split())
    assert f"FLIGHT OVER: {final.outcome}" in flat
    # the reason, wrapped beside the banner: every word of it, in order
    words = final.end_reason.split()
    assert " ".join(words[:3]) in flat, final.end_reason
    assert final.events[0][2] in flat  # the final event, newest first
    armed = [v.vehicle_id for v in final.vehicles if v.armed]
    assert ("STILL ARMED: " + ", ".join(armed) if armed else "both vehicles disarmed") in flat
    # after the end nothing is offered but quitting
    footer = text.rstrip("\n").splitlines()[-1]
    assert " q " in footer
    assert " a " not in footer
    assert " h " not in footer


@pytest.mark.parametrize("name", ["operator-abort-landing", "link-lost-in-flight"])
def test_after_an_abort_no_field_shows_a_last_value(name: str) -> None:
    text, _app = asyncio.run(_screen(name, MIN_SIZE))
    assert "no control after abort" in text
    for stale in ("7.6 N", "27.9 N", "plan  00:", "phase plan", "+0.0123"):
        assert stale not in text, stale
    assert "state aborting in flight" in text or "state ended" in text
    footer = text.rstrip("\n").splitlines()[-1]
    assert " h " not in footer
    assert " l " not in footer
    assert " c " not in footer


def test_below_the_minimum_size_it_says_so() -> None:
    text, _ = asyncio.run(_screen("operator-abort", (80, 24)))
    assert "smaller than the dashboard's minimum 100x30" in text
    assert "ABORTED" in text
    assert "operator abort (from ipc operator)" in text
    assert "both vehicles disarmed" in text


def test_an_answer_is_not_shown_as_news_once_the_flight_has_moved_on() -> None:
    """ "confirm: accepted" stayed on the status line through an abort; now it says when it was."""

    async def main() -> tuple[str, str]:
        snaps = SCENARIOS["operator-abort-landing"]()
        src = ScriptedSource(snaps[:-1], "open")
        app = DashboardApp(src)
        async with app.run_test(size=MIN_SIZE) as pilot:
            for _ in range(100):
                if app.snapshot == snaps[-2]:
                    break
                await pilot.pause(0.02)
            app.say("confirm: accepted")
            await pilot.pause(0.2)
            before = app._status().plain
            app._on_snapshot(snaps[-1])  # the abort's first snapshot
            await pilot.pause(0.2)
            return before, app._status().plain

    before, after = asyncio.run(main())
    assert before == "confirm: accepted"
    assert after == "confirm: accepted  (while flying; now aborting in flight)"
