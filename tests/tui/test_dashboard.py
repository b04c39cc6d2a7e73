"""The dashboard against a real control socket (ControlServer + CommandInbox, synthetic snapshots):
Pilot presses keys, the test checks what reached the flight."""

from __future__ import annotations

import asyncio
import dataclasses
import functools
from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from flightapp.runtime.operator import Command
from flightapp.tui import app as app_module
from flightapp.tui import render
from flightapp.tui.app import DashboardApp
from flightapp.tui.source import SocketSource
from tests.tui.served import ServedFlight, screen_text, served_flight, vehicle

SIZE = (130, 42)


def run_async(fn: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """Run the test coroutine on a fresh event loop (the Textual app and the socket server share
    it). tests/conftest.py's loop-factory hook rejects pytest-asyncio's unmarked tests."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        asyncio.run(fn(*args, **kwargs))

    return wrapper


async def until(
    pilot: object | None, cond: Callable[[], bool], what: str, within: float = 5.0
) -> None:
    """Poll `cond` (state changed by the socket and the app, no event to wait on) until true."""
    deadline = asyncio.get_running_loop().time() + within
    while not cond() and asyncio.get_running_loop().time() < deadline:  # noqa: ASYNC110
        await asyncio.sleep(0.02)
    assert cond(), what


def _seen(app: DashboardApp, **fields: object) -> Callable[[], bool]:
    """The dashboard has received a snapshot with these field values."""
    return lambda: (
        app.snapshot is not None and all(getattr(app.snapshot, k) == v for k, v in fields.items())
    )


async def _connected(app: DashboardApp, flight: ServedFlight) -> None:
    await until(None, lambda: app.snapshot is not None, "no snapshot reached the dashboard")


@run_async
async def test_hold_resume_land_abort_reach_the_flight() -> None:
    async with served_flight() as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("h")
            assert (await flight.next_command()).command is Command.HOLD
            flight.set(holding=True, safety_state="HOLD", safety_reason="operator hold")
            await until(pilot, _seen(app, holding=True), "holding not shown")
            await pilot.press("h")  # the same key resumes a held plan
            assert (await flight.next_command()).command is Command.RESUME
            await pilot.press("l")
            assert (await flight.next_command()).command is Command.LAND
            await pilot.press("a")
            cmd = await flight.next_command()
            assert cmd.command is Command.ABORT
            assert cmd.source == "ipc operator"
            assert flight.inbox.abort_requested is not None
            await until(pilot, lambda: len(app.acks) == 4, "four acks")
            assert [a["ack"] for a in app.acks] == ["hold", "resume", "land", "abort"]
            assert all(a["accepted"] for a in app.acks)
            await until(pilot, lambda: app.status_text == "abort: accepted", "ack shown")


@run_async
async def test_ctrl_c_aborts_as_in_a_headless_flight() -> None:
    async with served_flight() as flight:
        app = DashboardApp(SocketSource(flight.path, "monitor"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("ctrl+c")
            assert (await flight.next_command()).command is Command.ABORT
            assert app.is_running


@run_async
async def test_quit_is_refused_while_armed_and_allowed_once_disarmed() -> None:
    async with served_flight(armed_any=True) as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("q")
            await pilot.pause(0.2)
            assert app.is_running
            assert "cannot quit while a vehicle is armed" in app.status_text
            await pilot.press("ctrl+q")  # Textual's own quit key goes through the same check
            await pilot.pause(0.2)
            assert app.is_running
            flight.set(
                armed_any=False,
                vehicles=(vehicle("astec", 1.0, armed=False), vehicle("tarot", -1.0, armed=False)),
            )
            await until(pilot, _seen(app, armed_any=False), "disarmed not shown")
            await pilot.press("q")
            await until(pilot, lambda: not app.is_running, "did not quit", within=3.0)
        assert app.return_value == 0


@run_async
async def test_take_off_needs_two_steps_c_then_y() -> None:
    async with served_flight(
        phase="preflight", awaiting_confirmation=True, armed_any=False
    ) as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("y")  # y alone does nothing
            await pilot.pause(0.1)
            assert "press c first" in app.status_text
            await pilot.press("c", "n")  # the first step, then cancelled
            await pilot.pause(0.1)
            assert app.confirm_pending_until is None
            assert "cancelled" in app.status_text
            await pilot.press("c")
            await pilot.pause(0.1)
            text = screen_text(app.export_screenshot())
            assert "ARM BOTH VEHICLES AND TAKE OFF? press y to confirm" in text
            await pilot.press("y")
            assert (await flight.next_command()).command is Command.CONFIRM
            await pilot.press("a")  # nothing else was sent in between
            assert (await flight.next_command()).command is Command.ABORT


@run_async
async def test_confirm_refused_when_not_awaiting_and_after_the_window(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    async with served_flight(awaiting_confirmation=False) as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("c")
            await pilot.pause(0.1)
            assert app.confirm_pending_until is None
            assert "nothing to confirm" in app.status_text
            flight.set(awaiting_confirmation=True)
            await until(pilot, _seen(app, awaiting_confirmation=True), "awaiting not shown")
            monkeypatch.setattr(app_module, "CONFIRM_WINDOW_S", 0.05)
            await pilot.press("c")
            await pilot.pause(0.3)  # the operator waited too long for the second step
            await pilot.press("y")
            await pilot.press("l")
            assert (await flight.next_command()).command is Command.LAND  # no CONFIRM before it


@run_async
async def test_read_only_monitor_refuses_everything_but_abort() -> None:
    async with served_flight(awaiting_confirmation=True) as flight:
        app = DashboardApp(SocketSource(flight.path, "monitor"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.press("h")
            await pilot.pause(0.1)
            assert "read-only monitor: hold refused" in app.status_text
            await pilot.press("l", "c", "y")
            await pilot.press("a")
            cmd = await flight.next_command()
            assert cmd.command is Command.ABORT  # hold, land and confirm never reached the flight
            assert cmd.source == "ipc monitor"
            text = screen_text(app.export_screenshot())
            footer = text.splitlines()[-1]
            assert "ABORT" in footer
            assert "hold" not in footer
            assert "land" not in footer


@run_async
async def test_layout_shows_the_flight() -> None:
    """The whole screen once, as an SVG screenshot: the key texts are where an operator reads them."""
    async with served_flight() as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
            await pilot.pause(0.2)
            svg = app.export_screenshot()
    text = screen_text(svg)
    lines = text.splitlines()
    for expected in (
        "OPERATOR",
        "hover",
        "phase plan",
        "T+00:42.5",
        "plan  00:12.2",
        "step  goto (0, 0, 1) yaw 0 in 20 s",
        "next land",
        "WARN",
        "tarot: tilt limited",
        "latency p50 1.8 ms  max 6.4 ms",
        "+0.010 -0.020 +1.003 m",
        "pitch -0.40 °",
        "2.30 cm",
        "7.6 N  [2.2, 25.0]",
        "27.9 N  [2.2, 25.0]",
        "estimated 1.512 kg  configured 1.480 kg",
        "1: astec",
        "2: tarot",
        "GUIDED_NOGPS (attitude)",
        "ARMED",
        "87 % 16.40 V",
        "+0.0123 m s",
        "plan: plan started",
        " hold ",
    ):
        assert expected in text, expected
    # events newest first
    assert text.index("plan: plan started") < text.index("both vehicles armed")
    # the sketch: vehicle 1 (x = +1) right of the bar centre, vehicle 2 (x = -1) left of it
    row = next(ln for ln in lines if "o" in ln and "1" in ln and "2" in ln and "=" in ln)
    assert row.index("2") < row.index("o") < row.rindex("1")
    # the safety state's colour: WARN is drawn on yellow
    assert "WARN" in svg
    assert render.STATE_STYLE["WARN"].endswith("on gold1")


@run_async
async def test_dashboard_says_when_the_flight_goes_away() -> None:
    async with served_flight() as flight:
        app = DashboardApp(SocketSource(flight.path, "operator"))
        async with app.run_test(size=SIZE) as pilot:
            await _connected(app, flight)
        # the server is gone now: a new dashboard waits, then gives up
    app2 = DashboardApp(SocketSource(flight.path, "operator", connect_timeout_s=0.3))
    async with app2.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app2.ended, "the source did not end")
        assert "cannot connect" in app2.status_text
        await pilot.press("q")  # nothing armed that we know of: quitting is allowed
        await until(pilot, lambda: not app2.is_running, "did not quit")


def test_synthetic_snapshot_round_trips_through_json() -> None:
    """The test's snapshot is a valid FlightSnapshot for the wire (else the tests above lie)."""
    from flightapp.runtime.snapshot import snapshot_from_json
    from tests.tui.served import synthetic_snapshot

    s = synthetic_snapshot()
    assert snapshot_from_json(s.as_json()) == s
    assert dataclasses.replace(s, holding=True).holding
