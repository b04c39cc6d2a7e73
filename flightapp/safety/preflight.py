"""Preflight checks, pure: measured values in, judged results out (no I/O, no asyncio, no clock).

The runtime (`flightapp.runtime.app`, `_preflight`) gathers what it measured before anything arms -
the links' status, the mocap frame counts, the state estimate of the bar and both vehicles on the
ground, the autopilots' attitude and battery - and hands it to these functions. Each returns one
`CheckResult` per judged quantity: its name, what it is about (a vehicle id, `bar`, `mocap`), the
measured value and the limit, and a message that names all three. Arming is refused when any fails;
the runtime logs every result (docs/safety.md, "Preflight").

Frames: world ENU with FLU bodies (mocap, `flightapp.frames`); the autopilots' ATTITUDE is roll,
pitch, yaw of the FRD body in NED. Preflight runs with the bar on the ground and the cables slack,
so the geometry checks are inequalities (a vehicle within its cable's reach of its attachment
point), not the taut-cable equalities of flight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp import frames
from flightapp.core.params import SystemParams
from flightapp.flight.estimator import StateEstimate

FloatArray = NDArray[np.floating]

MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_STATE_STANDBY = 3  # HEARTBEAT.system_status: disarmed, ready to arm
MAV_STATE_NAMES = {
    0: "UNINIT",
    1: "BOOT",
    2: "CALIBRATING",
    3: "STANDBY",
    4: "ACTIVE",
    5: "CRITICAL",
    6: "EMERGENCY",
    7: "POWEROFF",
    8: "FLIGHT_TERMINATION",
}


@dataclass(frozen=True, slots=True, kw_only=True)
class PreflightLimits:
    """The limits preflight judges against: the mission's `safety:` section, derived by
    flightapp.config.limits.limits_from_mission (the defaults are the config's, docs/config.md)."""

    max_heartbeat_age_s: float  # safety.link_lost_s
    min_mocap_rate_fraction: float  # of the configured mocap rate, per body
    geometry_tol_m: float  # cable reach, bar level, floor
    ground_height_m: float  # body origins on the ground read at most this height
    attitude_tol_deg: float  # roll and pitch, autopilot vs mocap
    heading_tol_deg: float  # heading offset autopilot - mocap
    battery_arm_pct: int
    max_hover_thrust_fraction: float


@dataclass(frozen=True, slots=True)
class CheckResult:
    """One judged quantity. value/limit are None where nothing could be measured."""

    check: str  # link, armed, landed, armable, mocap_rate, bar_level, on_ground, cable_reach,
    #             attitude, heading, battery, thrust_headroom
    subject: str  # a vehicle id, "bar" or a mocap body name
    passed: bool
    value: float | None
    limit: float | None
    unit: str
    message: str

    def __str__(self) -> str:
        return self.message


def failures(results: Sequence[CheckResult]) -> list[CheckResult]:
    return [r for r in results if not r.passed]


def _result(
    check: str,
    subject: str,
    passed: bool,
    value: float | None,
    limit: float | None,
    unit: str,
    message: str,
) -> CheckResult:
    return CheckResult(check, subject, passed, value, limit, unit, message)


# ---------------------------------------------------------------------------------- the links


def check_link(
    vid: str, connected: bool, heartbeat_age_s: float, limits: PreflightLimits
) -> CheckResult:
    """The link is up and its last HEARTBEAT fresh (age <= max_heartbeat_age_s)."""
    lim = limits.max_heartbeat_age_s
    if not math.isfinite(heartbeat_age_s):
        return _result("link", vid, False, None, lim, "s", f"{vid}: no HEARTBEAT received")
    ok = connected and heartbeat_age_s <= lim
    if ok:
        msg = f"{vid}: link up, last HEARTBEAT {heartbeat_age_s:.2f} s ago (limit {lim:g} s)"
    else:
        msg = f"{vid}: link down: last HEARTBEAT {heartbeat_age_s:.2f} s ago (limit {lim:g} s)"
    return _result("link", vid, ok, heartbeat_age_s, lim, "s", msg)


def check_ground_state(
    vid: str, armed: bool, landed_state: int, system_status: int
) -> list[CheckResult]:
    """Disarmed, landed (or the landed state undefined: not every autopilot sends it), and in
    MAV_STATE_STANDBY (ready to arm: not booting, calibrating or in a failsafe)."""
    out = [
        _result(
            "armed",
            vid,
            not armed,
            float(armed),
            0.0,
            "",
            f"{vid}: already armed" if armed else f"{vid}: disarmed",
        )
    ]
    landed = landed_state in (MAV_LANDED_STATE_UNDEFINED, MAV_LANDED_STATE_ON_GROUND)
    out.append(
        _result(
            "landed",
            vid,
            landed,
            float(landed_state),
            float(MAV_LANDED_STATE_ON_GROUND),
            "",
            f"{vid}: landed (landed_state {landed_state})"
            if landed
            else f"{vid}: not landed (landed_state {landed_state})",
        )
    )
    name = MAV_STATE_NAMES.get(system_status, "?")
    ready = system_status == MAV_STATE_STANDBY
    out.append(
        _result(
            "armable",
            vid,
            ready,
            float(system_status),
            float(MAV_STATE_STANDBY),
            "",
            f"{vid}: ready to arm (system status {system_status} {name})"
            if ready
            else f"{vid}: not ready to arm: system status {system_status} ({name}), expected "
            f"{MAV_STATE_STANDBY} (STANDBY)",
        )
    )
    return out


# ---------------------------------------------------------------------------------- mocap


def check_mocap_rate(
    body: str, frames_seen: int, window_s: float, rate_hz: float, limits: PreflightLimits
) -> CheckResult:
    """The body tracked in frames_seen frames over window_s: rate >= fraction * configured rate."""
    measured = frames_seen / window_s
    need = limits.min_mocap_rate_fraction * rate_hz
    pct = 100 * limits.min_mocap_rate_fraction
    ok = measured >= need * (1.0 - 1e-12)  # frame counts are integers: a rounded product passes
    rel = ">=" if ok else "<"
    msg = (
        f"mocap: {body} tracked at {measured:.1f} Hz {rel} {need:.1f} Hz "
        f"({pct:.0f}% of the configured {rate_hz:g} Hz, {frames_seen} frames in {window_s:g} s)"
    )
    return _result("mocap_rate", body, ok, measured, need, "Hz", msg)


# ---------------------------------------------------------------------------------- geometry


def check_geometry(
    est: StateEstimate,
    params: SystemParams,
    vehicle_ids: tuple[str, str],
    limits: PreflightLimits,
) -> list[CheckResult]:
    """The measured poses against the configured geometry, with the bar on the ground.

    - bar level: its attachment points at heights within geometry_tol_m of each other;
    - bar and vehicles on the ground: body origin heights in [-geometry_tol_m, ground_height_m];
    - each vehicle within its cable's reach: |p_i - (p + d_i n)| <= l_i + geometry_tol_m (slack
      cables: an inequality). The vehicles' separation <= l1 + l2 + |d1 - d2| follows from these.

    Not measurable from one rigid-body pose per body: the bar's length and where the cables are
    really attached (a bar body reports its origin and axes, not its markers' span).
    """
    tol = limits.geometry_tol_m
    top = limits.ground_height_m
    p = np.asarray(est.bar.position, dtype=float)
    n = np.asarray(est.n, dtype=float)
    n = n / math.sqrt(float(n @ n))
    d = (params.d1, params.d2)
    out: list[CheckResult] = []
    dh = abs((d[0] - d[1]) * float(n[2]))
    ok = dh <= tol
    out.append(
        _result(
            "bar_level",
            "bar",
            ok,
            dh,
            tol,
            "m",
            f"bar: attachment points {dh:.3f} m apart in height (limit {tol:g} m)"
            if ok
            else f"bar: not level: its attachment points are {dh:.3f} m apart in height (limit "
            f"{tol:g} m): bar not on the floor, or the mocap axes wrong",
        )
    )
    names = ("bar", *vehicle_ids)
    heights = (float(p[2]), *(float(est.vehicles[i].position[2]) for i in (0, 1)))
    for name, z in zip(names, heights, strict=True):
        ok = -tol <= z <= top
        out.append(
            _result(
                "on_ground",
                name,
                ok,
                z,
                top if z > 0 else -tol,
                "m",
                f"{name}: on the ground at z = {z:+.3f} m (limit {-tol:g} .. {top:g} m)"
                if ok
                else f"{name}: not on the ground: z = {z:+.3f} m outside {-tol:g} .. {top:g} m "
                "(preflight needs the bar and the vehicles on the floor: mocap origin or axes wrong?)",
            )
        )
    for i, vid in enumerate(vehicle_ids):
        vp = params.vehicles[i]
        attach = p + vp.d * n
        dist = float(np.linalg.norm(np.asarray(est.vehicles[i].position, dtype=float) - attach))
        reach = vp.cable_length + tol
        ok = dist <= reach
        out.append(
            _result(
                "cable_reach",
                vid,
                ok,
                dist,
                reach,
                "m",
                f"{vid}: {dist:.3f} m from its attachment point (limit: cable {vp.cable_length:g} m "
                f"+ {tol:g} m)"
                if ok
                else f"{vid}: {dist:.3f} m from its attachment point (d = {vp.d:g} m), beyond its "
                f"cable {vp.cable_length:g} m + {tol:g} m: cable length, attachment point or vehicle "
                "order in the config wrong, or the bar body's +x reversed",
            )
        )
    return out


# ---------------------------------------------------------------------------------- attitude


def mocap_attitude_ned(r_enu_flu: FloatArray) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] of a mocap body (FLU in ENU) as its FRD body in NED, as ATTITUDE."""
    return frames.euler_zyx_from_rot(frames.rot_enu_flu_to_ned_frd(np.asarray(r_enu_flu)))


def heading_offset(attitude_ned: tuple[float, float, float], r_enu_flu: FloatArray) -> float:
    """The autopilot's heading minus mocap's, in the world frame (ENU) [rad], wrapped to [-pi, pi).
    The runtime adds it to the setpoints' yaw (an autopilot's heading may differ a little)."""
    R = np.asarray(r_enu_flu, dtype=float)
    yaw_mocap = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return frames.wrap_pi(frames.yaw_ned_to_enu(attitude_ned[2]) - yaw_mocap)


def check_attitude(
    vid: str,
    attitude_ned: tuple[float, float, float] | None,
    r_enu_flu: FloatArray,
    limits: PreflightLimits,
) -> list[CheckResult]:
    """The autopilot's roll and pitch (from its IMU) against mocap's, and the heading offset.

    Roll and pitch must agree within attitude_tol_deg: a y-up mocap read as z-up, or an axis
    remap / ENU-NED mix-up, tilts mocap's attitude of a level vehicle. The heading offset must be
    within heading_tol_deg (a PX4 fusing vision yaw agrees with mocap; a larger offset is a frame
    mistake, e.g. the room's x axis taken for East when it points North).
    """
    if attitude_ned is None:
        return [
            _result(
                "attitude",
                vid,
                False,
                None,
                limits.attitude_tol_deg,
                "deg",
                f"{vid}: no ATTITUDE from the autopilot: cannot compare its attitude with mocap",
            )
        ]
    ra, pa, _ = attitude_ned
    rm, pm, _ = mocap_attitude_ned(r_enu_flu)
    d_roll = math.degrees(abs(frames.wrap_pi(ra - rm)))
    d_pitch = math.degrees(abs(pa - pm))
    err = max(d_roll, d_pitch)
    tol = limits.attitude_tol_deg
    ok = err <= tol
    shown = (
        f"autopilot roll {math.degrees(ra):+.1f} pitch {math.degrees(pa):+.1f} deg, "
        f"mocap roll {math.degrees(rm):+.1f} pitch {math.degrees(pm):+.1f} deg"
    )
    att = _result(
        "attitude",
        vid,
        ok,
        err,
        tol,
        "deg",
        f"{vid}: attitude agrees with mocap within {err:.1f} deg (limit {tol:g} deg: {shown})"
        if ok
        else f"{vid}: attitude differs from mocap by {err:.1f} deg > {tol:g} deg ({shown}): "
        "mocap up axis or axes wrong (mocap.axes)?",
    )
    off = math.degrees(heading_offset(attitude_ned, r_enu_flu))
    htol = limits.heading_tol_deg
    hok = abs(off) <= htol
    head = _result(
        "heading",
        vid,
        hok,
        off,
        htol,
        "deg",
        f"{vid}: heading offset autopilot - mocap {off:+.1f} deg (limit {htol:g} deg)"
        if hok
        else f"{vid}: heading offset autopilot - mocap {off:+.1f} deg exceeds {htol:g} deg: mocap "
        "axes (mocap.axes), an ENU/NED mix-up or the autopilot's heading source wrong",
    )
    return [att, head]


# ---------------------------------------------------------------------------------- power


def check_battery(vid: str, remaining_pct: int | None, limits: PreflightLimits) -> CheckResult:
    """SYS_STATUS battery_remaining >= battery_arm_pct. Unknown (not reported, or -1) fails: the
    in-flight battery rule would be blind too."""
    lim = limits.battery_arm_pct
    if remaining_pct is None or remaining_pct < 0:
        return _result(
            "battery",
            vid,
            False,
            None,
            float(lim),
            "%",
            f"{vid}: battery level unknown (SYS_STATUS battery_remaining not reported): need "
            f">= {lim}% (configure the autopilot's battery monitor)",
        )
    ok = remaining_pct >= lim
    return _result(
        "battery",
        vid,
        ok,
        float(remaining_pct),
        float(lim),
        "%",
        f"{vid}: battery {remaining_pct}% (limit >= {lim}%)"
        if ok
        else f"{vid}: battery {remaining_pct}% below {lim}% (safety.battery_arm_pct)",
    )


def check_thrust_headroom(
    vid: str, hover_thrust_n: float, max_thrust_n: float, limits: PreflightLimits
) -> CheckResult:
    """The vehicle's hover share (its weight + its static cable tension) <= the configured fraction
    of its maximum thrust, leaving the rest for control."""
    frac = hover_thrust_n / max_thrust_n
    lim = limits.max_hover_thrust_fraction
    ok = frac <= lim
    return _result(
        "thrust_headroom",
        vid,
        ok,
        frac,
        lim,
        "",
        f"{vid}: hover needs {100 * frac:.0f}% of max thrust (limit {100 * lim:.0f}%)",
    )
