"""What observers see of a flight, built on demand from the runtime's parts (read, never changed):
the operator's safety state, the dashboard's snapshot (runtime/snapshot.py), the summary
(runtime/events.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from flightapp.core.control import bar_mass_from_xi
from flightapp.flight.profile import MotionProfile, Phase
from flightapp.mocap.receiver import MocapSummary
from flightapp.runtime.events import FlightEvent, FlightStats, FlightSummary
from flightapp.runtime.sequencer import FlightState, SequencedVehicle, Sequencer
from flightapp.runtime.snapshot import FlightSnapshot, VehicleSnapshot
from flightapp.runtime.supervision import bar_pitch_deg, t3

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
    res = rt.control.latest
    out = res.output if res is not None else None
    if out is not None:
        warn = [
            f"{v.vid}: {what}"
            for v, sp, sat in zip(rt.vehicles, out.setpoints, out.saturation, strict=True)
            for what, on in (
                ("tilt limited", sp.tilt_limited),
                ("thrust saturated", sp.thrust_saturated),
                ("law saturated", sat.any),
            )
            if on
        ]
        if warn:
            return "WARN", "; ".join(warn)
    return "OK", ""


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
    vs = []
    for i, v in enumerate(rt.vehicles):
        ls = v.link.status()
        sp = out.setpoints[i] if out is not None else None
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
                position=None if est is None else t3(est.vehicles[i].position),
                position_error_m=None if out is None else out.vehicle_errors[i],
                thrust=None if sp is None else sp.thrust,
                thrust_n=None if sp is None else sp.thrust_n,
                thrust_saturated=bool(sp is not None and sp.thrust_saturated),
                tilt_deg=None if sp is None else math.degrees(sp.tilt),
                tilt_limited=bool(sp is not None and sp.tilt_limited),
                xi=rt.controller.xi[i],
                yaw_offset_deg=math.degrees(offsets[i]),
            )
        )
    ref = profile.reference
    lat = sorted(rt.control.latencies)
    ft = rt.control.frame_times
    rate = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) > 2 and ft[-1] > ft[0] else None
    n = est.n if est is not None else None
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
        bar_position=None if est is None else t3(est.bar.position),
        reference_position=ref.position if flying else None,
        bar_yaw_deg=None if n is None else math.degrees(math.atan2(float(n[1]), float(n[0]))),
        reference_yaw_deg=math.degrees(ref.yaw) if flying else None,
        bar_pitch_deg=None if n is None else bar_pitch_deg(n),
        position_error_m=None if out is None else float(np.linalg.norm(out.position_error)),
        yaw_error_deg=None if out is None else math.degrees(out.yaw_error),
        tensions_n=None if out is None else (float(out.tensions[0]), float(out.tensions[1])),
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
    )
