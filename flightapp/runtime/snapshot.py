"""What an observer sees of a flight: a typed snapshot, built on demand (dashboard at 10-20 Hz,
`flightapp monitor` over the control socket). Building one reads state; it never changes it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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

    def as_json(self) -> dict[str, Any]:
        from flightapp.log.flightlog import to_jsonable

        out: dict[str, Any] = to_jsonable(self)
        return out


def snapshot_from_json(d: dict[str, Any]) -> FlightSnapshot:
    """Inverse of as_json (the monitor's side of the control socket)."""

    def tup(x: Any) -> Any:
        return tuple(x) if isinstance(x, list) else x

    vs = tuple(VehicleSnapshot(**{k: tup(v) for k, v in vd.items()}) for vd in d["vehicles"])
    fields = {k: tup(v) for k, v in d.items() if k not in ("vehicles", "events")}
    events = tuple((float(e[0]), str(e[1]), str(e[2])) for e in d["events"])
    return FlightSnapshot(**fields, vehicles=(vs[0], vs[1]), events=events)
