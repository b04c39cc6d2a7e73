"""A recorded flight as a stream of FlightSnapshots: `flightapp replay LOG.mcap`.

The log's /control records (one per control cycle) give the bar, the reference, the errors, the
tensions, each vehicle's position and setpoint (thrust, saturation, tilt) and the integral terms; the
/event records (or the /summary's list, complete where the log's tail is not) give the events and,
from their texts, the states the runtime announced (armed,
holding, land requested, aborted, awaiting the take-off confirmation). The safety state is derived
from those the way FlightRuntime.safety_state() does it.

What the log does not record stays None (or empty): the plan step labels, heartbeat ages, autopilot
modes, batteries, mocap ages of the vehicles, each vehicle's own position error, the bar-mass
estimate. The tension limits and the configured bar mass are not in the log either: they are NaN,
and the dashboard shows the gauges without limits.
"""

from __future__ import annotations

import asyncio
import bisect
import math
from pathlib import Path
from typing import Any

from flightapp.log.flightlog import read_log
from flightapp.runtime.snapshot import FlightSnapshot, VehicleSnapshot
from flightapp.tui.source import SnapshotSink, StatusSink

_LANDING_PHASES = frozenset({"lower", "release", "descend", "landed"})
_LATENCY_WINDOW = 250  # cycles, as the runtime's
_RATE_WINDOW = 100


def _t3(v: Any) -> tuple[float, float, float] | None:
    if not isinstance(v, list) or len(v) != 3 or any(x is None for x in v):
        return None
    return (float(v[0]), float(v[1]), float(v[2]))


def _deg(x: Any) -> float | None:
    return None if x is None else math.degrees(float(x))


def _mission_name(path: Path) -> str:
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as fh:
            for md in make_reader(fh).iter_metadata():
                if md.name == "flightapp" and "mission" in md.metadata:
                    return str(md.metadata["mission"])
    except Exception:  # a truncated log has no summary section: fall back to the file name
        pass
    stem = path.stem
    parts = stem.split("-", 2)
    return parts[2] if len(parts) == 3 and parts[0].isdigit() else stem


class ReplayLog:
    """A flight log loaded in memory, queried by flight time."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.mission = _mission_name(self.path)
        self.times: list[float] = []
        self.control: list[dict[str, Any]] = []
        self.events: list[tuple[float, str, str]] = []
        self.summary: dict[str, Any] | None = None
        self._summary_t: float | None = None
        self.flight: dict[str, Any] | None = None  # the /flight start record
        for rec in read_log(self.path):
            if rec.topic == "/control":
                self.times.append(rec.t)
                self.control.append(rec.data)
            elif rec.topic == "/event":
                d = rec.data
                self.events.append((float(d.get("t", rec.t)), str(d["kind"]), str(d["text"])))
            elif rec.topic == "/summary":
                self.summary = rec.data
                self._summary_t = rec.t
            elif rec.topic == "/flight":  # the start-of-flight record (older logs have none)
                self.flight = rec.data
        if self.summary is not None and self.summary.get("events"):
            # the summary lists every event of the flight; the log's last /event records can be
            # missing (written after the logger stopped), so it is the authority when present
            self.events = [
                (float(e["t"]), str(e["kind"]), str(e["text"])) for e in self.summary["events"]
            ]
        if not self.times and not self.events:
            raise ValueError(f"{self.path}: no /control or /event records in this log")
        self._event_times = [e[0] for e in self.events]
        ids: list[str] = list((self.flight or {}).get("vehicle_ids") or [])
        if not ids and self.summary is not None:
            ids = list((self.summary.get("tension_min_N") or {}).keys())
        self.vehicle_ids = (ids[0], ids[1]) if len(ids) == 2 else ("vehicle 1", "vehicle 2")
        ends = [*self.times[-1:], *self._event_times[-1:]]
        if self._summary_t is not None:
            ends.append(self._summary_t)
        starts = [*self.times[:1], *self._event_times[:1]]
        self.t_start = min(starts)
        self.t_end = max(ends)

    def _tension_limits(self) -> tuple[float, float]:
        lim = (self.flight or {}).get("tension_limits_n")
        return (float(lim[0]), float(lim[1])) if lim else (math.nan, math.nan)

    def snapshot_at(self, t: float) -> FlightSnapshot:
        i = bisect.bisect_right(self.times, t) - 1
        d: dict[str, Any] = self.control[i] if i >= 0 else {}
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
        phase = str(d.get("phase", phase_from_events))
        sps = d.get("setpoints") or [{}, {}]
        sats = d.get("saturation") or []
        warn = [
            f"{self.vehicle_ids[j]}: {what}"
            for j in (0, 1)
            for what, on in (
                ("tilt limited", bool(sps[j].get("tilt_limited"))),
                ("thrust saturated", bool(sps[j].get("thrust_saturated"))),
                ("law saturated", j < len(sats) and any(bool(x) for x in sats[j].values())),
            )
            if on
        ]
        if aborted is not None:
            safety, reason = "ABORT", aborted
        elif land_requested:
            safety, reason = "LANDING", "land requested"
        elif phase in _LANDING_PHASES:
            safety, reason = "LANDING", "plan complete"
        elif holding:
            safety, reason = "HOLD", "operator hold"
        elif warn:
            safety, reason = "WARN", "; ".join(warn)
        else:
            safety, reason = "OK", ""
        bar = d.get("bar") or {}
        n = _t3(bar.get("n"))
        ref = d.get("ref")
        err = d.get("err")
        tens = d.get("tensions")
        xi = d.get("xi")
        lat = sorted(
            float(r["latency_s"])
            for r in self.control[max(0, i - _LATENCY_WINDOW + 1) : i + 1]
            if r.get("latency_s") is not None
        )
        rate = None
        if i >= 2:
            j = max(0, i - _RATE_WINDOW)
            dt = self.times[i] - self.times[j]
            f0, f1 = self.control[j].get("frame"), self.control[i].get("frame")
            if dt > 0 and isinstance(f0, int) and isinstance(f1, int):
                rate = (f1 - f0) / dt
        vehicles = []
        for j in (0, 1):
            vd = (d.get("vehicles") or [{}, {}])[j]
            sp = sps[j]
            vehicles.append(
                VehicleSnapshot(
                    vehicle_id=self.vehicle_ids[j],
                    backend=str(((self.flight or {}).get("backends") or ["", ""])[j]),
                    flavour=str(((self.flight or {}).get("flavours") or ["", ""])[j]),
                    connected=True,
                    heartbeat_age_s=None,
                    mode="",
                    armed=armed,
                    in_attitude_mode=False,
                    battery_pct=None,
                    battery_v=None,
                    mocap_age_s=None,
                    position=_t3(vd.get("p")),
                    position_error_m=None,
                    thrust=sp.get("thrust"),
                    thrust_n=sp.get("thrust_n"),
                    thrust_saturated=bool(sp.get("thrust_saturated")),
                    tilt_deg=_deg(sp.get("tilt")),
                    tilt_limited=bool(sp.get("tilt_limited")),
                    xi=None if xi is None else float(xi[j]),
                    yaw_offset_deg=0.0,
                )
            )
        return FlightSnapshot(
            t=t,
            mission=self.mission,
            phase=phase,
            plan_t=d.get("plan_t"),
            holding=holding,
            safety_state=safety,
            safety_reason=reason,
            step="",
            next_step="",
            bar_position=_t3(bar.get("p")),
            reference_position=None if ref is None else _t3(ref.get("p")),
            bar_yaw_deg=None if n is None else math.degrees(math.atan2(n[1], n[0])),
            reference_yaw_deg=None if ref is None else _deg(ref.get("yaw")),
            bar_pitch_deg=None if n is None else math.degrees(math.asin(max(-1.0, min(1.0, n[2])))),
            position_error_m=None
            if err is None
            else math.sqrt(sum(float(c) ** 2 for c in err["p"])),
            yaw_error_deg=None if err is None else _deg(err.get("yaw")),
            tensions_n=None if tens is None else (float(tens[0]), float(tens[1])),
            tension_limits_n=self._tension_limits(),
            bar_mass_config_kg=float((self.flight or {}).get("bar_mass_config_kg", math.nan)),
            bar_mass_estimate_kg=None,
            latency_ms_p50=None if not lat else 1e3 * lat[len(lat) // 2],
            latency_ms_max=None if not lat else 1e3 * lat[-1],
            mocap_rate_hz=rate,
            vehicles=(vehicles[0], vehicles[1]),
            events=tuple(reversed(evs[-50:])),
            done=t >= self.t_end,
            awaiting_confirmation=awaiting,
            armed_any=armed,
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
