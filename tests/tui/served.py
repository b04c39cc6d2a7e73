"""A flight's control socket without a flight: the real ControlServer and CommandInbox, serving a
synthetic snapshot the test changes as it goes (the dashboard's side is then the real thing)."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import tempfile
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from flightapp.clock import WallClock
from flightapp.runtime.ipc import ControlServer
from flightapp.runtime.operator import CommandInbox, OperatorCommand
from flightapp.runtime.snapshot import FlightSnapshot, LinkView, VehicleSnapshot

# the link figures of a lockstep hover (tests/sitl/test_link_log.py): astec on UDP (no capacity
# given), tarot on a 57600-baud line at mocap.rate_hz 25 (docs/links.md: 78 % of 5760 B/s)
LINKS = {
    "astec": LinkView(True, 8400.0, 5600.0, 100.0, None, None, None, 0.8, 0, 0.0, 0, 0.0, 0),
    "tarot": LinkView(True, 4521.0, 3400.0, 25.0, 5760.0, 0.785, 0.59, 0.8, 0, 0.0, 2, 0.0, 0),
}


def vehicle(vid: str, x: float, armed: bool = True) -> VehicleSnapshot:
    return VehicleSnapshot(
        vehicle_id=vid,
        backend="pymavlink",
        flavour="ardupilot",
        connected=True,
        heartbeat_age_s=0.21,
        mode="GUIDED_NOGPS",
        armed=armed,
        in_attitude_mode=True,
        battery_pct=87,
        battery_v=16.4,
        mocap_age_s=0.004,
        position=(x, 0.02, 2.35),
        position_error_m=0.012,
        thrust=0.412,
        thrust_n=31.7,
        thrust_saturated=False,
        tilt_deg=3.2,
        tilt_limited=False,
        xi=0.0123,
        yaw_offset_deg=0.0,
        link=LINKS.get(vid),
    )


def synthetic_snapshot(**changes: Any) -> FlightSnapshot:
    snap = FlightSnapshot(
        t=42.5,
        mission="hover",
        phase="plan",
        plan_t=12.25,
        holding=False,
        safety_state="WARN",
        safety_reason="tarot: tilt limited",
        step="goto (0, 0, 1) yaw 0 in 20 s",
        next_step="land",
        bar_position=(0.01, -0.02, 1.003),
        reference_position=(0.0, 0.0, 1.0),
        bar_yaw_deg=1.5,
        reference_yaw_deg=0.0,
        bar_pitch_deg=-0.4,
        position_error_m=0.023,
        yaw_error_deg=1.5,
        tensions_n=(7.6, 27.9),
        tension_limits_n=(2.2, 25.0),
        bar_mass_config_kg=1.48,
        bar_mass_estimate_kg=1.512,
        latency_ms_p50=1.8,
        latency_ms_max=6.4,
        mocap_rate_hz=100.0,
        vehicles=(vehicle("astec", 1.0), vehicle("tarot", -1.0)),
        events=(
            (30.2, "phase", "plan: plan started"),
            (12.0, "safe", "both vehicles armed"),
            (10.5, "command", "take-off confirmed by the operator"),
        ),
        done=False,
        awaiting_confirmation=False,
        armed_any=True,
        state="flying",
    )
    return dataclasses.replace(snap, **changes)


@dataclasses.dataclass
class ServedFlight:
    path: Path
    inbox: CommandInbox
    snap: FlightSnapshot
    server: ControlServer | None = None

    def set(self, **changes: Any) -> None:
        self.snap = dataclasses.replace(self.snap, **changes)

    async def next_command(self, within: float = 5.0) -> OperatorCommand:
        """The next command the flight received through its socket."""
        async with asyncio.timeout(within):
            return await self.inbox.get()


@contextlib.asynccontextmanager
async def served_flight(**changes: Any) -> AsyncIterator[ServedFlight]:
    # Unix socket paths are limited to ~108 bytes: pytest's tmp paths can be longer
    path = Path(tempfile.mkdtemp(prefix="fa-tui-")) / "ctl.sock"
    flight = ServedFlight(path, CommandInbox(), synthetic_snapshot(**changes))
    server = ControlServer(path, lambda: flight.snap, flight.inbox, WallClock(), rate_hz=20.0)
    flight.server = server
    task = asyncio.create_task(server.serve())
    for _ in range(200):
        if path.exists():
            break
        await asyncio.sleep(0.01)
    try:
        yield flight
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        with contextlib.suppress(OSError):
            path.parent.rmdir()


def screen_text(svg: str) -> str:
    """The characters of a Textual SVG screenshot, one line per terminal row."""
    import html
    import re

    rows: dict[float, list[tuple[float, str]]] = {}
    for m in re.finditer(r'<text[^>]*\bx="([\d.]+)"[^>]*\by="([\d.]+)"[^>]*>(.*?)</text>', svg):
        x, y, body = float(m.group(1)), float(m.group(2)), m.group(3)
        rows.setdefault(y, []).append(
            (x, html.unescape(re.sub(r"<[^>]+>", "", body)).replace("\xa0", " "))
        )
    return "\n".join("".join(t for _, t in sorted(r)) for _, r in sorted(rows.items()))
