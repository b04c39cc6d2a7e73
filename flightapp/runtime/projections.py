"""What observers see of a flight, built on demand from the runtime's parts (read, never changed):
the operator's safety state, the dashboard's snapshot (runtime/snapshot.py), the summary
(runtime/events.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from flightapp.core.control import bar_mass_from_xi
from flightapp.flight.profile import MotionProfile, Phase
from flightapp.mocap.receiver import MocapSummary
from flightapp.runtime.events import FlightEvent, FlightStats, FlightSummary
from flightapp.runtime.sequencer import FlightState, SequencedVehicle, Sequencer
from flightapp.runtime.snapshot import CycleView, FlightSnapshot, VehicleSnapshot, cycle_view

if TYPE_CHECKING:
    from flightapp.runtime.app import FlightRuntime


def safety_state(rt: FlightRuntime) -> tuple[str, str]:
    """(OK | WARN | HOLD | LANDING | ABORT, reason) for the operator."""
    seq, profile = rt.sequencer, rt.profile
    if seq.aborted:
        return "ABORT", seq.abort_reason or ""
    ph = profile.phase
    if profile.land_requested or ph in (Phase.LOWER, Phase.RELEASE, Phase.DESCEND, Phase.LANDED):
        if profile.land_requested:
            return "LANDING", "land requested"
        return "LANDING", "plan complete"
    if profile.holding:
        return "HOLD", "operator hold"
    view = _last_cycle_view(rt)
    if view is not None and view.warnings:
        return "WARN", "; ".join(view.warnings)
    return "OK", ""


def _last_cycle_view(rt: FlightRuntime) -> CycleView | None:
    """The newest cycle as a replay of the log would show it: the same record, the same view."""
    rec = rt.last_record
    if rec is None:
        return None
    return cycle_view(rec, (rt.vehicles[0].vid, rt.vehicles[1].vid))


def bar_mass_estimate(rt: FlightRuntime) -> float | None:
    """Eq. 15 turned around (core.control.bar_mass_from_xi), averaged over both vehicles;
    meaningful once the integrators have settled with the bar airborne: in the plan only."""
    if rt.profile.phase is not Phase.PLAN:
        return None
    xi = rt.controller.xi
    m = bar_mass_from_xi(rt.params, rt.ctrl_cfg.gains, rt.ctrl_cfg.m_hat, (xi[0], xi[1]))
    return 0.5 * (m[0] + m[1])


def snapshot(rt: FlightRuntime) -> FlightSnapshot:
    now = rt.clock.now()
    res = rt.control.latest
    est = res.est if res is not None else None
    out = res.output if res is not None else None
    seq, profile = rt.sequencer, rt.profile
    flying = seq.state.flying
    safety, reason = safety_state(rt)
    plan_t = profile.plan_time(now)
    step, nxt = profile.step_labels(plan_t)
    offsets = rt.control.yaw_offsets
    # the cycle's own fields as its /control record shows them (and so a replay of the log)
    view = _last_cycle_view(rt)
    vs = []
    for i, v in enumerate(rt.vehicles):
        ls = v.link.status()
        cv = None if view is None else view.vehicles[i]
        vs.append(
            VehicleSnapshot(
                vehicle_id=v.vid,
                backend=v.link.settings.backend.value,
                flavour=v.flavour.value,
                connected=ls.connected,
                heartbeat_age_s=None if ls.last_heartbeat is None else now - ls.last_heartbeat,
                mode=ls.mode_name,
                armed=ls.armed,
                in_attitude_mode=ls.in_attitude_mode,
                battery_pct=ls.battery_remaining,
                battery_v=ls.battery_voltage,
                mocap_age_s=None
                if est is None or not est.vehicles[i].seen
                else est.vehicles[i].age + (now - est.t),
                position=None if cv is None else cv.position,
                position_error_m=None if out is None else out.vehicle_errors[i],
                thrust=None if cv is None else cv.thrust,
                thrust_n=None if cv is None else cv.thrust_n,
                thrust_saturated=cv is not None and cv.thrust_saturated,
                tilt_deg=None if cv is None else cv.tilt_deg,
                tilt_limited=cv is not None and cv.tilt_limited,
                xi=rt.controller.xi[i] if cv is None or cv.xi is None else cv.xi,
                yaw_offset_deg=math.degrees(offsets[i]),
            )
        )
    ref = profile.reference
    lat = sorted(rt.control.latencies)
    ft = rt.control.frame_times
    rate = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) > 2 and ft[-1] > ft[0] else None
    return FlightSnapshot(
        t=now - rt.t0,
        mission=rt.mission.name,
        phase=profile.phase.value,
        plan_t=plan_t,
        holding=profile.holding,
        safety_state=safety,
        safety_reason=reason,
        step=step,
        next_step=nxt,
        bar_position=None if view is None else view.bar_position,
        reference_position=ref.position if flying else None,
        bar_yaw_deg=None if view is None else view.bar_yaw_deg,
        reference_yaw_deg=math.degrees(ref.yaw) if flying else None,
        bar_pitch_deg=None if view is None else view.bar_pitch_deg,
        position_error_m=None if view is None else view.position_error_m,
        yaw_error_deg=None if view is None else view.yaw_error_deg,
        tensions_n=None if view is None else view.tensions_n,
        tension_limits_n=rt.tension_limits,
        bar_mass_config_kg=rt.params.m,
        bar_mass_estimate_kg=bar_mass_estimate(rt),
        latency_ms_p50=None if not lat else 1e3 * lat[len(lat) // 2],
        latency_ms_max=None if not lat else 1e3 * lat[-1],
        mocap_rate_hz=rate,
        vehicles=(vs[0], vs[1]),
        events=tuple((e.t, e.kind.value, e.text) for e in reversed(rt.events[-50:])),
        done=seq.state is FlightState.DONE,
        awaiting_confirmation=seq.awaiting_confirmation,
        armed_any=any(v.link.status().armed for v in rt.vehicles),
    )


def summary(
    sequencer: Sequencer,
    profile: MotionProfile,
    stats: FlightStats,
    vehicles: Sequence[SequencedVehicle],
    events: Sequence[FlightEvent],
    duration_s: float,
    log: str | None,
    mocap: MocapSummary | None = None,
) -> FlightSummary:
    ids = [v.vid for v in vehicles]
    tmin = {ids[i]: (r.lo if math.isfinite(r.lo) else None) for i, r in enumerate(stats.tensions)}
    tmax = {ids[i]: (r.hi if math.isfinite(r.hi) else None) for i, r in enumerate(stats.tensions)}
    aborted = sequencer.aborted
    # completed: the plan ran to its end and both landed (an early land is safe, not complete)
    completed = (not aborted) and profile.phase is Phase.LANDED and profile.plan_done
    return FlightSummary(
        completed=completed,
        aborted=aborted,
        abort_reason=sequencer.abort_reason
        or (
            None
            if completed or profile.phase is not Phase.LANDED
            else "landed before the plan's end (land requested)"
        ),
        duration_s=duration_s,
        bar_pos_err_rms_m=stats.rms,
        bar_pos_err_final_m=stats.final_pos_err,
        bar_yaw_err_final_deg=stats.final_yaw_err_deg,
        tension_min_N=tmin,
        tension_max_N=tmax,
        events=tuple(events),
        log=log,
        mocap=mocap,
        links=tuple(v.link.traffic() for v in vehicles),
    )
