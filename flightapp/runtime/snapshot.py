"""What an observer sees of a flight: a typed snapshot, built on demand (dashboard at 10-20 Hz,
`flightapp monitor` over the control socket). Building one reads state; it never changes it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from flightapp.frames import axis_pitch_deg

if TYPE_CHECKING:
    from flightapp.log.records import ControlRecord, F, LinkFigures


@dataclass(frozen=True, slots=True)
class LinkView:
    """What a vehicle panel shows of its link, from the newest /link record (the same for a
    replay): rates over the record's window [B/s, 1/s], counts since the start, None: not known
    (MAVSDK owns its transport)."""

    measured: bool  # False: the backend cannot know bytes, losses, queueing
    tx_bytes_per_s: float | None
    rx_bytes_per_s: float | None
    setpoints_per_s: float | None
    capacity_bytes_per_s: float | None
    tx_share: float | None  # of the capacity, per direction
    rx_share: float | None
    max_share: float  # the budget's allowed share (link.max_link_share)
    rx_lost: int | None  # gaps in the autopilot's sequence since the start
    rx_lost_per_s: float | None
    tx_dropped: int | None  # frames dropped at the outgoing queue's bound since the start
    tx_dropped_per_s: float | None
    queue_bytes: int | None

    @property
    def over_budget(self) -> bool:
        return any(s is not None and s > self.max_share for s in (self.tx_share, self.rx_share))

    @property
    def dropping(self) -> bool:
        """Losing frames in the last window, either way."""
        return any(r is not None and r > 0.0 for r in (self.rx_lost_per_s, self.tx_dropped_per_s))


def link_view(f: LinkFigures) -> LinkView:
    return LinkView(
        measured=f.tx_bytes is not None,
        tx_bytes_per_s=f.tx_bytes_per_s,
        rx_bytes_per_s=f.rx_bytes_per_s,
        setpoints_per_s=f.setpoints_per_s,
        capacity_bytes_per_s=f.capacity_bytes_per_s,
        tx_share=f.tx_share,
        rx_share=f.rx_share,
        max_share=f.max_share,
        rx_lost=f.rx_lost,
        rx_lost_per_s=f.rx_lost_per_s,
        tx_dropped=f.tx_dropped_queue,
        tx_dropped_per_s=f.tx_dropped_per_s,
        queue_bytes=f.queue_bytes,
    )


@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    vehicle_id: str
    backend: str
    flavour: str
    connected: bool
    heartbeat_age_s: float | None
    mode: str
    armed: bool
    in_attitude_mode: bool
    battery_pct: int | None
    battery_v: float | None
    mocap_age_s: float | None
    position: tuple[float, float, float] | None  # world ENU [m]
    position_error_m: float | None  # from its current target
    thrust: float | None  # normalized command
    thrust_n: float | None
    thrust_saturated: bool
    tilt_deg: float | None
    tilt_limited: bool
    xi: float | None
    yaw_offset_deg: float
    link: LinkView | None = None  # the newest /link figures (None: no sample yet)


@dataclass(frozen=True, slots=True)
class FlightSnapshot:
    t: float  # flight time [s]
    mission: str
    phase: str
    plan_t: float | None
    holding: bool
    safety_state: str  # OK, WARN, HOLD, LANDING, ABORT
    safety_reason: str
    step: str  # the plan step in force
    next_step: str
    bar_position: tuple[float, float, float] | None
    reference_position: tuple[float, float, float] | None
    bar_yaw_deg: float | None
    reference_yaw_deg: float | None
    bar_pitch_deg: float | None
    position_error_m: float | None
    yaw_error_deg: float | None
    tensions_n: tuple[float, float] | None
    tension_limits_n: tuple[float, float]
    bar_mass_config_kg: float
    bar_mass_estimate_kg: float | None  # eq. 15 turned around, from the integrators
    latency_ms_p50: float | None  # mocap frame -> setpoints sent, recent cycles
    latency_ms_max: float | None
    mocap_rate_hz: float | None
    vehicles: tuple[VehicleSnapshot, VehicleSnapshot]
    events: tuple[tuple[float, str, str], ...]  # newest first: (t, kind, text)
    done: bool
    awaiting_confirmation: bool = False  # preflight passed; CONFIRM starts the flight
    armed_any: bool = False  # at least one vehicle armed (quitting the dashboard is refused)
    state: str = ""  # the sequencer's state (runtime.sequencer.FlightState), "" in a replay
    # "" while the control loop flies the profile; otherwise why the fields that only it computes
    # (setpoint, errors, tensions, thrust, tilt, xi, plan clock, latency) have no live source:
    # those are then None, never the last value (e.g. "no control after abort")
    no_control: str = ""
    # once the flight is over (the sequencer's safe end is done; the control socket's "ended"
    # message carries this snapshot): COMPLETED | LANDED EARLY | ABORTED | NOT FLOWN, and why
    outcome: str = ""
    end_reason: str = ""

    def as_json(self) -> dict[str, Any]:
        from flightapp.log.flightlog import to_jsonable

        out: dict[str, Any] = to_jsonable(self)
        return out


def outcome_of(
    completed: bool, aborted: bool, armed_ever: bool, reason: str | None
) -> tuple[str, str]:
    """A finished flight's outcome for FlightSnapshot.outcome and why (the live flight's and a
    replayed log's): NOT FLOWN is an abort before anything armed (a preflight refusal, no
    autopilot); an early land is safe, not complete."""
    if aborted:
        return ("ABORTED" if armed_ever else "NOT FLOWN"), reason or ""
    if completed:
        return "COMPLETED", "plan flown to its end; both landed"
    return "LANDED EARLY", reason or "landed before the plan's end (land requested)"


def snapshot_from_json(d: dict[str, Any]) -> FlightSnapshot:
    """Inverse of as_json (the monitor's side of the control socket)."""

    def tup(x: Any) -> Any:
        return tuple(x) if isinstance(x, list) else x

    def vehicle(vd: dict[str, Any]) -> VehicleSnapshot:
        link = vd.get("link")
        rest = {k: tup(v) for k, v in vd.items() if k != "link"}
        return VehicleSnapshot(**rest, link=None if link is None else LinkView(**link))

    vs = tuple(vehicle(vd) for vd in d["vehicles"])
    fields = {k: tup(v) for k, v in d.items() if k not in ("vehicles", "events")}
    events = tuple((float(e[0]), str(e[1]), str(e[2])) for e in d["events"])
    return FlightSnapshot(**fields, vehicles=(vs[0], vs[1]), events=events)


@dataclass(frozen=True, slots=True)
class VehicleCycleView:
    """What a VehicleSnapshot shows of one control cycle."""

    position: tuple[float, float, float] | None
    thrust: float | None
    thrust_n: float | None
    thrust_saturated: bool
    tilt_deg: float | None
    tilt_limited: bool
    xi: float | None


@dataclass(frozen=True, slots=True)
class CycleView:
    """What a FlightSnapshot shows of one control cycle: the fields that come from its /control
    record (flightapp.log.records.ControlRecord), the same for a replay as for the flight."""

    phase: str
    plan_t: float | None
    bar_position: tuple[float, float, float] | None
    reference_position: tuple[float, float, float] | None
    bar_yaw_deg: float | None
    reference_yaw_deg: float | None
    bar_pitch_deg: float | None
    position_error_m: float | None
    yaw_error_deg: float | None
    tensions_n: tuple[float, float] | None
    vehicles: tuple[VehicleCycleView, VehicleCycleView]
    warnings: tuple[str, ...]  # "<vehicle id>: tilt limited" ...: the safety state's WARN reasons


def _t3(v: tuple[F, F, F]) -> tuple[float, float, float] | None:
    x, y, z = v
    return None if x is None or y is None or z is None else (x, y, z)


def _t2(v: tuple[F, F]) -> tuple[float, float] | None:
    a, b = v
    return None if a is None or b is None else (a, b)


def _deg(x: F) -> float | None:
    return None if x is None else math.degrees(x)


def cycle_view(rec: ControlRecord, vehicle_ids: tuple[str, str]) -> CycleView:
    """The snapshot's fields of one control cycle (bar axis n = (cos th cos psi, cos th sin psi,
    sin th): yaw psi and pitch th in degrees). A value the log holds as null (not finite) is None."""
    n = _t3(rec.bar.n)
    err, ref, tens, xi, sats = rec.err, rec.ref, rec.tensions, rec.xi, rec.saturation
    err_p = None if err is None else _t3(err.p)
    vehicles = []
    warnings = []
    for j in (0, 1):
        sp = rec.setpoints[j]
        law_saturated = sats is not None and any((sats[j].x, sats[j].y, sats[j].z, sats[j].i))
        for what, on in (
            ("tilt limited", sp.tilt_limited),
            ("thrust saturated", sp.thrust_saturated),
            ("law saturated", law_saturated),
        ):
            if on:
                warnings.append(f"{vehicle_ids[j]}: {what}")
        vehicles.append(
            VehicleCycleView(
                position=_t3(rec.vehicles[j].p),
                thrust=sp.thrust,
                thrust_n=sp.thrust_n,
                thrust_saturated=sp.thrust_saturated,
                tilt_deg=_deg(sp.tilt),
                tilt_limited=sp.tilt_limited,
                xi=None if xi is None else xi[j],
            )
        )
    return CycleView(
        phase=rec.phase.value,
        plan_t=rec.plan_t,
        bar_position=_t3(rec.bar.p),
        reference_position=None if ref is None else _t3(ref.p),
        bar_yaw_deg=None if n is None else math.degrees(math.atan2(n[1], n[0])),
        reference_yaw_deg=None if ref is None else _deg(ref.yaw),
        bar_pitch_deg=None if n is None else axis_pitch_deg(n[2]),
        position_error_m=None if err_p is None else math.sqrt(sum(c**2 for c in err_p)),
        yaw_error_deg=None if err is None else _deg(err.yaw),
        tensions_n=None if tens is None else _t2(tens),
        vehicles=(vehicles[0], vehicles[1]),
        warnings=tuple(warnings),
    )
