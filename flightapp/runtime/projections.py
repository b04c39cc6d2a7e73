"""What observers see of a flight, built on demand from the runtime's parts (read, never changed):
the operator's safety state, the dashboard's snapshot (runtime/snapshot.py), the summary
(runtime/events.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from flightapp.core.control import bar_mass_from_xi
from flightapp.flight.estimator import BodyEstimate, StateEstimate
from flightapp.flight.profile import MotionProfile, Phase
from flightapp.frames import axis_pitch_deg
from flightapp.mocap.receiver import MocapSummary
from flightapp.runtime.events import FlightEnd, FlightEvent, FlightStats, FlightSummary
from flightapp.runtime.sequencer import FlightState, SequencedVehicle, Sequencer
from flightapp.runtime.snapshot import (
    CycleView,
    FlightSnapshot,
    VehicleSnapshot,
    cycle_view,
    link_view,
    outcome_of,
)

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


MOCAP_STALE_S = 0.5  # a body's pose older than this is not shown as where it is


def no_control(state: FlightState, aborted: bool) -> str:
    """ "" while the control loop flies the profile (its fields are live); otherwise why they have
    no live source (the dashboard says so instead of showing the last value)."""
    if state.streams_profile:
        return ""
    if aborted:
        return "no control after abort"
    if state is FlightState.LANDING:
        return "handed over: the autopilots land"
    if state.over:
        return "flight over"
    return "not flying yet"


def completed(sequencer: Sequencer, profile: MotionProfile) -> bool:
    """The plan ran to its end and both landed (an early land is safe, not complete)."""
    return (not sequencer.aborted) and profile.phase is Phase.LANDED and profile.plan_done


def outcome(sequencer: Sequencer, profile: MotionProfile) -> tuple[str, str]:
    """("", "") until the safe end is over; then COMPLETED | LANDED EARLY | ABORTED | NOT FLOWN
    (aborted before anything armed: a preflight refusal, no autopilot) and why."""
    if not sequencer.state.over:
        return "", ""
    armed = any(st is FlightState.FLYING for _, st in sequencer.transitions)
    return outcome_of(
        completed(sequencer, profile), sequencer.aborted, armed, sequencer.abort_reason
    )


def _live_pose(
    est: StateEstimate | None, body: BodyEstimate | None, now: float
) -> tuple[float, float, float] | None:
    """A body's pose straight from the estimator (fed by every mocap frame, also when nothing is
    sent): None when not seen or too old to be where it is now."""
    if est is None or body is None or not body.seen or body.age + (now - est.t) > MOCAP_STALE_S:
        return None
    p = body.position
    return (float(p[0]), float(p[1]), float(p[2]))


def mocap_rate(source_times: Sequence[float]) -> float | None:
    """Frames per second of the source's own capture clock over the recent window: the arrival
    times bunch when the loop is busy (a 100 Hz stream then looked like 172 Hz)."""
    if len(source_times) < 3:
        return None
    span = source_times[-1] - source_times[0]
    return (len(source_times) - 1) / span if span > 0 else None


def snapshot(rt: FlightRuntime) -> FlightSnapshot:
    now = rt.clock.now()
    res = rt.control.latest
    est = res.est if res is not None else None
    out = res.output if res is not None else None
    seq, profile = rt.sequencer, rt.profile
    flying = seq.state.flying
    safety, reason = safety_state(rt)
    why_not = no_control(seq.state, seq.aborted)
    live = not why_not
    plan_t = profile.plan_time(now) if live else None
    step, nxt = profile.step_labels(plan_t) if live else ("", "")
    offsets = rt.control.yaw_offsets
    # the cycle's own fields as its /control record shows them (and so a replay of the log), while
    # the loop computes them; once it no longer does, only what the mocap still measures
    view = _last_cycle_view(rt) if live else None
    links = rt.link_meter.latest
    vs = []
    for i, v in enumerate(rt.vehicles):
        ls = v.link.status()
        cv = None if view is None else view.vehicles[i]
        vest = None if est is None else est.vehicles[i]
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
                if est is None or vest is None or not vest.seen
                else vest.age + (now - est.t),
                position=cv.position if cv is not None else _live_pose(est, vest, now),
                position_error_m=None if out is None or not live else out.vehicle_errors[i],
                thrust=None if cv is None else cv.thrust,
                thrust_n=None if cv is None else cv.thrust_n,
                thrust_saturated=cv is not None and cv.thrust_saturated,
                tilt_deg=None if cv is None else cv.tilt_deg,
                tilt_limited=cv is not None and cv.tilt_limited,
                xi=None
                if not live
                else (rt.controller.xi[i] if cv is None or cv.xi is None else cv.xi),
                yaw_offset_deg=math.degrees(offsets[i]),
                link=None if links is None else link_view(links.links[i]),
            )
        )
    ref = profile.reference
    lat = sorted(rt.control.latencies) if live else []
    bar_live = None if est is None else _live_pose(est, est.bar, now)
    bar_yaw = bar_pitch = None
    if view is not None:
        bar_yaw, bar_pitch = view.bar_yaw_deg, view.bar_pitch_deg
    elif est is not None and bar_live is not None:
        nx, ny, nz = (float(c) for c in est.n)
        bar_yaw, bar_pitch = math.degrees(math.atan2(ny, nx)), axis_pitch_deg(nz)
    end, end_reason = outcome(seq, profile)
    return FlightSnapshot(
        t=now - rt.t0,
        mission=rt.mission.name,
        phase=profile.phase.value,
        plan_t=plan_t,
        holding=profile.holding and live,
        safety_state=safety,
        safety_reason=reason,
        step=step,
        next_step=nxt,
        bar_position=view.bar_position if view is not None else bar_live,
        reference_position=ref.position if flying and live else None,
        bar_yaw_deg=bar_yaw,
        reference_yaw_deg=math.degrees(ref.yaw) if flying and live else None,
        bar_pitch_deg=bar_pitch,
        position_error_m=None if view is None else view.position_error_m,
        yaw_error_deg=None if view is None else view.yaw_error_deg,
        tensions_n=None if view is None else view.tensions_n,
        tension_limits_n=rt.tension_limits,
        bar_mass_config_kg=rt.params.m,
        bar_mass_estimate_kg=bar_mass_estimate(rt) if live else None,
        latency_ms_p50=None if not lat else 1e3 * lat[len(lat) // 2],
        latency_ms_max=None if not lat else 1e3 * lat[-1],
        mocap_rate_hz=mocap_rate(rt.control.frame_times),
        vehicles=(vs[0], vs[1]),
        events=tuple((e.t, e.kind.value, e.text) for e in reversed(rt.events[-50:])),
        done=seq.state is FlightState.DONE,
        awaiting_confirmation=seq.awaiting_confirmation,
        armed_any=any(v.link.status().armed for v in rt.vehicles),
        state=seq.state.value,
        no_control=why_not,
        outcome=end,
        end_reason=end_reason,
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
    end: FlightEnd | None = None,
) -> FlightSummary:
    ids = [v.vid for v in vehicles]
    tmin = {ids[i]: (r.lo if math.isfinite(r.lo) else None) for i, r in enumerate(stats.tensions)}
    tmax = {ids[i]: (r.hi if math.isfinite(r.hi) else None) for i, r in enumerate(stats.tensions)}
    aborted = sequencer.aborted
    done = completed(sequencer, profile)
    return FlightSummary(
        completed=done,
        aborted=aborted,
        abort_reason=sequencer.abort_reason
        or (
            None
            if done or profile.phase is not Phase.LANDED
            else "landed before the plan's end (land requested)"
        ),
        duration_s=duration_s,
        bar_pos_err_rms_m=stats.rms,
        plan_loop_gaps=stats.plan_gaps.summary(),
        bar_pos_err_final_m=stats.final_pos_err,
        bar_yaw_err_final_deg=stats.final_yaw_err_deg,
        tension_min_N=tmin,
        tension_max_N=tmax,
        events=tuple(events),
        log=log,
        mocap=mocap,
        end=end,
        links=tuple(v.link.traffic() for v in vehicles),
    )
