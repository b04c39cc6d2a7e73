"""The supervisor's and preflight's limits, derived from a mission in one place.

The numbers have one home, the mission's `safety:` section (flightapp.config.safety.SafetyConfig,
its defaults in docs/config.md); `Limits` (flightapp.safety.supervisor) and `PreflightLimits`
(flightapp.safety.preflight) have no defaults of their own for them. Pure: a validated mission in,
the pure layer's dataclasses out.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightapp.config.loader import Mission
from flightapp.config.safety import SafetyConfig
from flightapp.core.model import tension_at_equilibrium
from flightapp.safety.preflight import PreflightLimits
from flightapp.safety.supervisor import Limits

TENSION_MIN_OF_STATIC = 0.3  # safety.tension_min_n default: 30% of the smaller static tension
TENSION_MAX_OF_STATIC = 2.5  # safety.tension_max_n default: 250% of the larger static tension


@dataclass(frozen=True, slots=True)
class MissionLimits:
    supervisor: Limits
    preflight: PreflightLimits


def supervisor_limits(safety: SafetyConfig, static_tensions_n: tuple[float, float]) -> Limits:
    """The supervisor's limits from a `safety:` section; the tension limits default to fractions
    of the static tensions (the cables' share of the bar's weight at hover, after eq. 9)."""
    lo, hi = safety.tension_min_n, safety.tension_max_n
    fence = safety.geofence
    return Limits(
        mocap_lost_s=safety.mocap_lost_s,
        link_lost_s=safety.link_lost_s,
        tension_min_n=lo if lo is not None else TENSION_MIN_OF_STATIC * min(static_tensions_n),
        tension_max_n=hi if hi is not None else TENSION_MAX_OF_STATIC * max(static_tensions_n),
        geofence_min=None if fence is None else fence.min,
        geofence_max=None if fence is None else fence.max,
        max_bar_tilt_deg=safety.max_bar_tilt_deg,
        max_position_error_m=safety.max_position_error_m,
        land_position_error_m=safety.land_position_error_m,
        battery_land_pct=safety.battery_land_pct,
    )


def preflight_limits(safety: SafetyConfig) -> PreflightLimits:
    """Preflight's limits from a `safety:` section (the HEARTBEAT age limit is link_lost_s)."""
    return PreflightLimits(
        max_heartbeat_age_s=safety.link_lost_s,
        min_mocap_rate_fraction=safety.min_mocap_rate_fraction,
        geometry_tol_m=safety.preflight_geometry_tol_m,
        ground_height_m=safety.preflight_ground_height_m,
        attitude_tol_deg=safety.preflight_attitude_tol_deg,
        heading_tol_deg=safety.preflight_heading_tol_deg,
        battery_arm_pct=safety.battery_arm_pct,
        max_hover_thrust_fraction=safety.max_hover_thrust_fraction,
    )


def limits_from_mission(mission: Mission) -> MissionLimits:
    """Both sets of limits of a mission: its `safety:` section (or its defaults, when omitted) and
    the static tensions of its system."""
    t = tension_at_equilibrium(mission.system_params())
    safety = mission.config.safety
    return MissionLimits(
        supervisor=supervisor_limits(safety, (float(t[0]), float(t[1]))),
        preflight=preflight_limits(safety),
    )
