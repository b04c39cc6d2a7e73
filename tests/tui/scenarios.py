"""Scripted flights for the dashboard's snapshot tests: fixed sequences of snapshots (fixed times,
fixed values), fed through a fake SnapshotSource, so that the screens are the same on every run.
Each ends the way the runtime ends a flight (flightapp.runtime.projections.outcome): its final
snapshot, then the socket closed; "socket lost" closes it without the final state."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from collections.abc import Callable
from typing import Any

from flightapp.runtime.snapshot import FlightSnapshot
from flightapp.tui.source import ENDED_TEXT, LOST_TEXT, SnapshotSink, StatusSink
from tests.tui.served import synthetic_snapshot

Event = tuple[float, str, str]
START: tuple[Event, ...] = (
    (12.0, "safe", "both vehicles armed"),
    (10.5, "command", "take-off confirmed by the operator"),
    (3.1, "check", "stability certificate holds (slowest Re = -0.465 1/s)"),
)


class ScriptedSource:
    """A SnapshotSource that delivers `snaps` in order, then closes as SocketSource does: after
    the final state ("ended"), without it ("lost"), or stays connected ("open")."""

    role = "operator"

    def __init__(self, snaps: list[FlightSnapshot], ending: str = "ended") -> None:
        self.snaps = snaps
        self.ending = ending
        self.sent: list[str] = []

    async def run(self, sink: SnapshotSink, status: StatusSink) -> None:
        status("connected to the flight as operator")
        for s in self.snaps:
            sink(s)
        if self.ending == "open":
            await asyncio.Event().wait()
        status(ENDED_TEXT if self.ending == "ended" else LOST_TEXT)

    async def command(self, name: str) -> dict[str, Any]:
        self.sent.append(name)
        return {"ack": name, "accepted": True, "why": ""}


def _flying(n: int = 60, t0: float = 30.0) -> list[FlightSnapshot]:
    """n snapshots of the plan at 10 Hz, the errors a slow deterministic wave (the sparklines)."""
    out = []
    for k in range(n):
        t = t0 + 0.1 * k
        e = 0.01 + 0.008 * math.sin(0.3 * k)
        out.append(
            synthetic_snapshot(
                t=t,
                plan_t=t - 30.0,
                safety_state="OK",
                safety_reason="",
                position_error_m=e,
                yaw_error_deg=1.0 + 0.5 * math.cos(0.2 * k),
                events=((30.0, "phase", "plan: plan started"), *START),
            )
        )
    return out


def _disarmed(s: FlightSnapshot, **v: Any) -> tuple[Any, Any]:
    a, b = s.vehicles
    return (
        dataclasses.replace(a, armed=False, **v),
        dataclasses.replace(b, armed=False, **v),
    )


def _no_control(s: FlightSnapshot, why: str, **changes: Any) -> FlightSnapshot:
    """What the runtime's projection shows once the control loop no longer flies the profile."""
    vs = tuple(
        dataclasses.replace(v, thrust=None, thrust_n=None, tilt_deg=None, xi=None,
                            position_error_m=None)
        for v in s.vehicles
    )  # fmt: skip
    base: dict[str, Any] = dict(
        no_control=why,
        plan_t=None,
        step="",
        next_step="",
        reference_position=None,
        reference_yaw_deg=None,
        position_error_m=None,
        yaw_error_deg=None,
        tensions_n=None,
        latency_ms_p50=None,
        latency_ms_max=None,
        bar_mass_estimate_kg=None,
        holding=False,
        vehicles=vs,
    )
    base.update(changes)
    return dataclasses.replace(s, **base)


def _abort(reason: str, fault_events: tuple[Event, ...] = ()) -> list[FlightSnapshot]:
    fly = _flying()
    last = fly[-1]
    t = last.t
    evs = (
        (t + 0.1, "safe", "both autopilots commanded to LAND"),
        (t, "fault", f"abort: {reason}"),
        *fault_events,
        *last.events,
    )
    landing = _no_control(
        last,
        "no control after abort",
        t=t + 2.0,
        state="aborting in flight",
        safety_state="ABORT",
        safety_reason=reason,
        bar_position=(0.0, -0.01, 0.42),
        events=evs,
    )
    landing = dataclasses.replace(
        landing,
        vehicles=tuple(
            dataclasses.replace(v, mode="LAND", in_attitude_mode=False) for v in landing.vehicles
        ),  # type: ignore[arg-type]
    )
    end = dataclasses.replace(
        landing,
        t=t + 6.0,
        state="ended",
        bar_position=(0.0, -0.01, 0.0),
        vehicles=_disarmed(landing),
        armed_any=False,
        outcome="ABORTED",
        end_reason=reason,
        events=((t + 5.9, "safe", "both vehicles disarmed"), *evs),
    )
    return [*fly, landing, end]


def _landed(early: bool) -> list[FlightSnapshot]:
    fly = _flying()
    last = fly[-1]
    t = last.t
    why = "land requested" if early else "plan complete"
    evs = [
        (t + 9.0, "phase", "landed: handing over to the autopilots' landing"),
        (t + 4.0, "phase", "descend: bar released"),
        (t + 1.0, "phase", f"lower: {why}"),
    ]
    if early:
        evs.append((t, "command", "land (from ipc operator)"))
    end = _no_control(
        last,
        "flight over",
        t=t + 14.0,
        phase="landed",
        state="ended",
        safety_state="LANDING",
        safety_reason=why,
        bar_position=(0.0, 0.0, 0.0),
        armed_any=False,
        outcome="LANDED EARLY" if early else "COMPLETED",
        end_reason="landed before the plan's end (land requested)"
        if early
        else "plan flown to its end; both landed",
        events=((t + 13.9, "safe", "both vehicles disarmed"), *evs, *last.events),
    )
    end = dataclasses.replace(end, vehicles=_disarmed(end, mode="LAND", in_attitude_mode=False))
    return [*fly, end]


def _not_flown(reason: str, events: tuple[Event, ...]) -> list[FlightSnapshot]:
    s = synthetic_snapshot(
        t=3.5,
        phase="ground",
        safety_state="ABORT",
        safety_reason=reason,
        awaiting_confirmation=False,
        armed_any=False,
        mocap_rate_hz=100.0,
    )
    s = _no_control(
        s,
        "no control after abort",
        state="ended",
        outcome="NOT FLOWN",
        end_reason=reason,
        events=((3.5, "fault", f"abort: {reason}"), *events),
        bar_position=(0.0, 0.0, 0.0),
        bar_yaw_deg=0.0,
        bar_pitch_deg=0.0,
    )
    return [dataclasses.replace(s, vehicles=_disarmed(s, mode="STABILIZE", in_attitude_mode=False))]


def _no_autopilot() -> list[FlightSnapshot]:
    reason = "astec: no HEARTBEAT from system 1 on udpin://127.0.0.1:14540 within 15 s"
    [s] = _not_flown(reason, ((0.0, "phase", "connect"),))
    a, b = s.vehicles
    a = dataclasses.replace(a, connected=False, heartbeat_age_s=None, mode="", battery_pct=None,
                            battery_v=None)  # fmt: skip
    return [dataclasses.replace(s, t=15.0, vehicles=(a, b))]


def _link_lost() -> list[FlightSnapshot]:
    reason = "tarot: link lost (no HEARTBEAT)"
    snaps = _abort(reason)
    out = []
    for s in snaps[-2:]:
        a, b = s.vehicles
        # the link's last second: the autopilot's frames missing, what was sent still queued
        assert b.link is not None
        lv = dataclasses.replace(b.link, rx_bytes_per_s=0.0, rx_lost=37, rx_lost_per_s=12.0,
                                 queue_bytes=230)  # fmt: skip
        b = dataclasses.replace(
            b, connected=False, heartbeat_age_s=2.4, armed=True, mode="LAND", link=lv
        )
        if s.outcome:
            s = dataclasses.replace(
                s,
                outcome="ABORTED",
                end_reason=f"still armed after 30 s: tarot; {reason}",
                armed_any=True,
                events=(
                    (s.t, "fault", "tarot still armed, left in the autopilot's LAND mode"),
                    *s.events[1:],
                ),
            )
        out.append(dataclasses.replace(s, vehicles=(a, b)))
    return [*snaps[:-2], *out]


def _socket_lost() -> list[FlightSnapshot]:
    return _flying()


SCENARIOS: dict[str, Callable[[], list[FlightSnapshot]]] = {
    "completed": lambda: _landed(early=False),
    "operator-land": lambda: _landed(early=True),
    "operator-abort": lambda: _abort("operator abort (from ipc operator)"),
    "operator-abort-landing": lambda: _abort("operator abort (from ipc operator)")[:-1],
    "external-abort": lambda: _abort("operator abort (from ipc abort)"),
    "preflight-refusal": lambda: _not_flown(
        "preflight failed: stability: certificate fails (slowest Re = +0.031 1/s)",
        ((3.4, "check", "FAILED stability: certificate fails (slowest Re = +0.031 1/s)"),),
    ),
    "no-autopilot": _no_autopilot,
    "link-lost-in-flight": _link_lost,
    "socket-lost": _socket_lost,
}
# how each scenario's socket closes (ScriptedSource.ending)
ENDING = {name: "ended" for name in SCENARIOS} | {
    "operator-abort-landing": "open",
    "socket-lost": "lost",
}
