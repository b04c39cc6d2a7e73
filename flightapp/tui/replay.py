"""A recorded flight as a stream of FlightSnapshots: `flightapp replay LOG.mcap`.

The log's /control records (one per control cycle) give, through the same `cycle_view` as the live
snapshot's cycle fields (flightapp.runtime.snapshot), the bar, the reference, the errors, the
tensions, each vehicle's position and setpoint (thrust, saturation, tilt) and the integral terms; the
/event records (or the /summary's list, complete where the log's tail is not) give the events and,
from their texts, the states the runtime announced (armed, holding, land requested, aborted,
awaiting the take-off confirmation). The safety state is derived from those the way
FlightRuntime.safety_state() does it. The /flight start record gives the vehicle ids, backends,
flavours, tension limits and the configured bar mass. The /link records (1 Hz) give each vehicle's
link figures, the newest at or before the replayed time.

What the log does not record stays None (or empty): the plan step labels, heartbeat ages, autopilot
modes, batteries, mocap ages of the vehicles, each vehicle's own position error, the bar-mass
estimate. A log without a /flight record (older flights) has no tension limits or configured bar
mass either: they are NaN, and the dashboard shows the gauges without limits.
"""

from __future__ import annotations

import asyncio
import bisect
import math
from pathlib import Path
from typing import Any

from flightapp.log.flightlog import mission_name, read_log
from flightapp.log.records import (
    ControlRecord,
    EventRecord,
    FlightRecord,
    LinkRecord,
    SummaryRecord,
)
from flightapp.runtime.snapshot import (
    FlightSnapshot,
    VehicleSnapshot,
    cycle_view,
    link_view,
    outcome_of,
)
from flightapp.tui.source import SnapshotSink, StatusSink

_LANDING_PHASES = frozenset({"lower", "release", "descend", "landed"})
_LATENCY_WINDOW = 250  # cycles, as the runtime's
_RATE_WINDOW = 100


def _mission_name(path: Path) -> str:
    name = mission_name(path)
    if name is not None:
        return name
    stem = path.stem  # <date>-<time>-<mission>.mcap, as the runtime names its logs
    parts = stem.split("-", 2)
    return parts[2] if len(parts) == 3 and parts[0].isdigit() else stem


def _event(e: EventRecord) -> tuple[float, str, str]:
    return (e.t, e.kind.value, e.text)


class ReplayLog:
    """A flight log loaded in memory, queried by flight time."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.mission = _mission_name(self.path)
        self.times: list[float] = []
        self.control: list[ControlRecord] = []
        self.events: list[tuple[float, str, str]] = []
        self.summary: SummaryRecord | None = None
        self._summary_t: float | None = None
        self.flight: FlightRecord | None = None  # the /flight start record
        self._link_times: list[float] = []
        self._links: list[LinkRecord] = []  # /link, 1 Hz (logs before it have none)
        for rec in read_log(self.path):
            d = rec.data
            if isinstance(d, ControlRecord):
                self.times.append(rec.t)
                self.control.append(d)
            elif isinstance(d, EventRecord):
                self.events.append(_event(d))
            elif isinstance(d, SummaryRecord):
                self.summary = d
                self._summary_t = rec.t
            elif isinstance(d, FlightRecord):  # the start-of-flight record (older logs have none)
                self.flight = d
            elif isinstance(d, LinkRecord):
                self._link_times.append(rec.t)
                self._links.append(d)
        if self.summary is not None and self.summary.events:
            # the summary lists every event of the flight; the log's last /event records can be
            # missing (written after the logger stopped), so it is the authority when present
            self.events = [_event(e) for e in self.summary.events]
        if not self.times and not self.events:
            raise ValueError(f"{self.path}: no /control or /event records in this log")
        self._event_times = [e[0] for e in self.events]
        ids: tuple[str, ...] = ()
        if self.flight is not None:
            ids = self.flight.vehicle_ids
        elif self.summary is not None:
            ids = self.summary.vehicle_ids
        self.vehicle_ids = (ids[0], ids[1]) if len(ids) == 2 else ("vehicle 1", "vehicle 2")
        ends = [*self.times[-1:], *self._event_times[-1:]]
        if self._summary_t is not None:
            ends.append(self._summary_t)
        starts = [*self.times[:1], *self._event_times[:1]]
        self.t_start = min(starts)
        self.t_end = max(ends)

    def snapshot_at(self, t: float) -> FlightSnapshot:
        i = bisect.bisect_right(self.times, t) - 1
        cv = cycle_view(self.control[i], self.vehicle_ids) if i >= 0 else None
        k = bisect.bisect_right(self._event_times, t)
        evs = self.events[:k]
        armed = holding = land_requested = awaiting = False
        aborted: str | None = None
        phase_from_events = "connect"
        for _te, kind, text in evs:
            if text == "both vehicles armed":
                armed = True
            elif text in ("both vehicles disarmed", "KILL: both vehicles force-disarmed"):
                armed = False
            elif kind == "command" and text.startswith("hold ("):
                holding = True
            elif kind == "command" and text.startswith("resume ("):
                holding = False
            elif kind == "command" and text.startswith("land ("):
                land_requested = True
            elif kind == "fault" and text.startswith("abort: ") and aborted is None:
                aborted = text.removeprefix("abort: ")
            elif text.startswith("preflight passed: waiting"):
                awaiting = True
            elif text.startswith("take-off confirmed"):
                awaiting = False
            if kind == "phase":
                phase_from_events = text.split(":", 1)[0].strip()
        phase = phase_from_events if cv is None else cv.phase
        if aborted is not None:
            safety, reason = "ABORT", aborted
        elif land_requested:
            safety, reason = "LANDING", "land requested"
        elif phase in _LANDING_PHASES:
            safety, reason = "LANDING", "plan complete"
        elif holding:
            safety, reason = "HOLD", "operator hold"
        elif cv is not None and cv.warnings:
            safety, reason = "WARN", "; ".join(cv.warnings)
        else:
            safety, reason = "OK", ""
        lat = sorted(
            r.latency_s
            for r in self.control[max(0, i - _LATENCY_WINDOW + 1) : i + 1]
            if r.latency_s is not None
        )
        rate = None
        if i >= 2:
            j = max(0, i - _RATE_WINDOW)
            dt = self.times[i] - self.times[j]
            if dt > 0:
                rate = (self.control[i].frame - self.control[j].frame) / dt
        end = reason_end = ""
        if self.summary is not None and t >= self.t_end:  # the log's end: the flight's outcome
            sm = self.summary
            armed_ever = any(text == "both vehicles armed" for _te, _k, text in evs)
            end, reason_end = outcome_of(sm.completed, sm.aborted, armed_ever, sm.abort_reason)
        fl = self.flight
        k = bisect.bisect_right(self._link_times, t) - 1
        links = self._links[k] if k >= 0 else None
        vehicles = []
        for j in (0, 1):
            vc = None if cv is None else cv.vehicles[j]
            vehicles.append(
                VehicleSnapshot(
                    vehicle_id=self.vehicle_ids[j],
                    backend="" if fl is None else fl.backends[j],
                    flavour="" if fl is None else fl.flavours[j],
                    connected=True,
                    heartbeat_age_s=None,
                    mode="",
                    armed=armed,
                    in_attitude_mode=False,
                    battery_pct=None,
                    battery_v=None,
                    mocap_age_s=None,
                    position=None if vc is None else vc.position,
                    position_error_m=None,
                    thrust=None if vc is None else vc.thrust,
                    thrust_n=None if vc is None else vc.thrust_n,
                    thrust_saturated=vc is not None and vc.thrust_saturated,
                    tilt_deg=None if vc is None else vc.tilt_deg,
                    tilt_limited=vc is not None and vc.tilt_limited,
                    xi=None if vc is None else vc.xi,
                    yaw_offset_deg=0.0,
                    link=None if links is None else link_view(links.links[j]),
                )
            )
        return FlightSnapshot(
            t=t,
            mission=self.mission,
            phase=phase,
            plan_t=None if cv is None else cv.plan_t,
            holding=holding,
            safety_state=safety,
            safety_reason=reason,
            step="",
            next_step="",
            bar_position=None if cv is None else cv.bar_position,
            reference_position=None if cv is None else cv.reference_position,
            bar_yaw_deg=None if cv is None else cv.bar_yaw_deg,
            reference_yaw_deg=None if cv is None else cv.reference_yaw_deg,
            bar_pitch_deg=None if cv is None else cv.bar_pitch_deg,
            position_error_m=None if cv is None else cv.position_error_m,
            yaw_error_deg=None if cv is None else cv.yaw_error_deg,
            tensions_n=None if cv is None else cv.tensions_n,
            tension_limits_n=(math.nan, math.nan) if fl is None else fl.tension_limits_n,
            bar_mass_config_kg=math.nan if fl is None else fl.bar_mass_config_kg,
            bar_mass_estimate_kg=None,
            latency_ms_p50=None if not lat else 1e3 * lat[len(lat) // 2],
            latency_ms_max=None if not lat else 1e3 * lat[-1],
            mocap_rate_hz=rate,
            vehicles=(vehicles[0], vehicles[1]),
            events=tuple(reversed(evs[-50:])),
            done=t >= self.t_end,
            awaiting_confirmation=awaiting,
            armed_any=armed,
            outcome=end,
            end_reason=reason_end,
        )


class ReplaySource:
    """Plays a ReplayLog on the wall clock at `speed` x real time; pause, speed, seek."""

    role = "replay"
    SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)

    def __init__(self, log: ReplayLog, speed: float = 1.0, rate_hz: float = 15.0) -> None:
        self.log = log
        self.t = log.t_start
        self.speed = speed
        self.paused = False
        self._period = 1.0 / rate_hz
        self._sink: SnapshotSink | None = None

    async def run(self, sink: SnapshotSink, status: StatusSink) -> None:
        self._sink = sink
        status(f"replay of {self.log.path.name}: {self.log.t_end - self.log.t_start:.1f} s")
        loop = asyncio.get_running_loop()
        last = loop.time()
        while True:
            sink(self.log.snapshot_at(self.t))
            await asyncio.sleep(self._period)
            now = loop.time()
            if not self.paused:
                self.t = min(self.log.t_end, self.t + self.speed * (now - last))
            last = now

    def _push(self) -> None:
        if self._sink is not None:
            self._sink(self.log.snapshot_at(self.t))

    def toggle_pause(self) -> None:
        self.paused = not self.paused

    def faster(self) -> None:
        self.speed = next((s for s in self.SPEEDS if s > self.speed), self.SPEEDS[-1])

    def slower(self) -> None:
        self.speed = next((s for s in reversed(self.SPEEDS) if s < self.speed), self.SPEEDS[0])

    def seek(self, dt: float) -> None:
        self.t = max(self.log.t_start, min(self.log.t_end, self.t + dt))
        self._push()

    async def command(self, name: str) -> dict[str, Any]:
        return {"ack": name, "accepted": False, "why": "a replay cannot command a flight"}
