"""The dashboard against a real flight: the hover mission in SITL on lockstep time, served over its
control socket, the dashboard (Pilot) its operator. The end banner must show the outcome, the reason
and the final event before the socket closes: received in the flight's "ended" message."""

from __future__ import annotations

import asyncio
import math
import tempfile
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.launch import LaunchOptions, run_flight
from flightapp.runtime.operator import CommandInbox
from flightapp.tui.app import MIN_SIZE, DashboardApp
from flightapp.tui.source import ENDED_TEXT, SocketSource
from tests.sitl.flights import MISSIONS
from tests.tui.conftest import FAST_TIMING
from tests.tui.test_dashboard import until


def _options(sock: Path, log_dir: Path) -> LaunchOptions:
    return LaunchOptions(
        sim=True,
        speed=math.inf,
        auto_ports=True,
        log_dir=log_dir,
        runtime=RuntimeOptions(max_duration_s=90.0, control_socket=sock, confirm_via_inbox=True),
        timing=FAST_TIMING,
        install_signal_handlers=False,
    )


def test_the_end_banner_of_a_real_flight_arrives_before_the_socket_closes(
    tmp_path: Path,
) -> None:
    mission = load_mission(
        MISSIONS / "hover.yaml",
        [
            "vehicles[0].link.backend=pymavlink",
            "plan.steps[0].goto.duration=2.0",
            "safety.geofence.min=[-10.0, -10.0, -1.0]",
            "safety.geofence.max=[10.0, 10.0, 10.0]",
        ],
    )
    # Unix socket paths are limited to ~108 bytes: pytest's tmp paths can be longer
    sock = Path(tempfile.mkdtemp(prefix="fa-e2e-")) / "ctl.sock"
    inbox = CommandInbox()

    async def main() -> tuple[FlightSummary, DashboardApp, list[str], str]:
        # the flight on its own lockstep loop (a thread); the dashboard on this one, as a
        # separate process would be: only the socket between them
        flight = asyncio.ensure_future(
            asyncio.to_thread(run_flight, mission, _options(sock, tmp_path), inbox)
        )
        app = DashboardApp(SocketSource(sock, "operator"))
        seen_states: list[str] = []
        async with app.run_test(size=MIN_SIZE) as pilot:
            await until(
                pilot,
                lambda: app.snapshot is not None and app.snapshot.awaiting_confirmation,
                "the flight never waited for the take-off confirmation",
                within=60.0,
            )
            await pilot.press("c", "y")  # the operator's two-step confirm starts it
            while not app.ended:
                if app.snapshot is not None and app.snapshot.state not in seen_states:
                    seen_states.append(app.snapshot.state)
                await pilot.pause(0.05)
                if flight.done() and not app.ended:
                    await until(pilot, lambda: app.ended, "the flight ended, the socket did not")
            await pilot.pause(0.3)
            strips = app.screen._compositor.render_strips()
            screen = "\n".join(s.text for s in strips)
        summary = await asyncio.wait_for(flight, 30.0)
        return summary, app, seen_states, screen

    summary, app, states, screen = asyncio.run(main())
    assert summary.completed, summary.abort_reason
    final = app.snapshot
    assert final is not None
    assert final.outcome == "COMPLETED"
    assert app.status_text == ENDED_TEXT  # the final state came before the close
    # the last events: the disarm, then the wait until everything is at rest (issue 13, section 2)
    assert final.events[0][2].startswith("at rest:"), final.events[0]
    assert "both vehicles disarmed" in [e[2] for e in final.events[:3]]
    assert not final.armed_any
    assert "flying" in states
    flat = " ".join(screen.replace("│", " ").split())
    assert "FLIGHT OVER: COMPLETED" in flat
    assert "both vehicles disarmed" in flat
    assert "plan flown to its end" in flat


def test_the_server_sends_the_final_snapshot_last_then_closes_also_to_a_late_client() -> None:
    import json

    from tests.tui.served import served_flight

    async def read_all(path: Path) -> list[dict[str, object]]:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 22)
        writer.write(b'{"hello": "monitor", "version": 1}\n')
        out = []
        async with asyncio.timeout(5.0):
            while line := await reader.readline():
                out.append(json.loads(line))
        writer.close()
        return out

    async def main() -> tuple[list[dict[str, object]], list[dict[str, object]]]:
        async with served_flight() as flight:
            early = asyncio.ensure_future(read_all(flight.path))
            await asyncio.sleep(0.3)  # a few periodic snapshots
            flight.set(outcome="COMPLETED", end_reason="plan flown to its end; both landed")
            assert flight.server is not None
            await flight.server.finish()
            late = await read_all(flight.path)
            return await early, late

    early, late = asyncio.run(main())
    assert len(early) >= 2
    assert all("snapshot" in m for m in early[:-1])
    assert "ended" in early[-1]
    assert early[-1]["ended"]["outcome"] == "COMPLETED"  # type: ignore[index]
    assert [list(m) for m in late] == [["ended"]]


def test_the_plain_monitor_prints_the_flights_end_and_exits(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from flightapp.cli import main as cli_main
    from tests.tui.served import served_flight

    async def main() -> int:
        async with served_flight() as flight:
            mon = asyncio.ensure_future(
                asyncio.to_thread(cli_main, ["monitor", "--plain", "--socket", str(flight.path)])
            )
            await asyncio.sleep(0.5)
            flight.set(outcome="ABORTED", end_reason="operator abort (from ipc abort)")
            assert flight.server is not None
            await flight.server.finish()
            return await asyncio.wait_for(mon, 10.0)

    assert asyncio.run(main()) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == "flight over: ABORTED: operator abort (from ipc abort)"
    assert len(lines) >= 2  # the periodic lines before it
