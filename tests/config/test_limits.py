"""The supervisor's and preflight's limits come from the mission (flightapp/config/limits.py): each
mission-given limit follows its `safety:` field, the tension limits follow the system, and nothing
else moves when one of them changes."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from flightapp.config import load_mission
from flightapp.config.limits import limits_from_mission
from flightapp.core.model import tension_at_equilibrium
from flightapp.safety.preflight import PreflightLimits
from flightapp.safety.supervisor import Limits
from tests.config.helpers import HOVER_MISSION

# --set override -> {"supervisor.<field>" or "preflight.<field>": the value it must derive}
CASES: list[tuple[list[str], dict[str, Any]]] = [
    (["safety.mocap_lost_s=0.4"], {"supervisor.mocap_lost_s": 0.4}),
    (
        ["safety.link_lost_s=2.0"],
        {"supervisor.link_lost_s": 2.0, "preflight.max_heartbeat_age_s": 2.0},
    ),
    (["safety.tension_min_n=3.0"], {"supervisor.tension_min_n": 3.0}),
    (["safety.tension_max_n=90.0"], {"supervisor.tension_max_n": 90.0}),
    (
        ["safety.geofence={min: [-1.0, -2.0, 0.0], max: [1.0, 2.0, 3.0]}"],
        {"supervisor.geofence_min": (-1.0, -2.0, 0.0), "supervisor.geofence_max": (1.0, 2.0, 3.0)},
    ),
    (["safety.max_bar_tilt_deg=20.0"], {"supervisor.max_bar_tilt_deg": 20.0}),
    (["safety.max_position_error_m=0.5"], {"supervisor.max_position_error_m": 0.5}),
    (["safety.land_position_error_m=1.0"], {"supervisor.land_position_error_m": 1.0}),
    (["safety.battery_land_pct=20"], {"supervisor.battery_land_pct": 20}),
    (["safety.battery_arm_pct=55"], {"preflight.battery_arm_pct": 55}),
    (["safety.max_hover_thrust_fraction=0.7"], {"preflight.max_hover_thrust_fraction": 0.7}),
    (["safety.min_mocap_rate_fraction=0.8"], {"preflight.min_mocap_rate_fraction": 0.8}),
    (["safety.preflight_geometry_tol_m=0.2"], {"preflight.geometry_tol_m": 0.2}),
    (["safety.preflight_ground_height_m=0.6"], {"preflight.ground_height_m": 0.6}),
    (["safety.preflight_attitude_tol_deg=7.0"], {"preflight.attitude_tol_deg": 7.0}),
    (["safety.preflight_heading_tol_deg=12.0"], {"preflight.heading_tol_deg": 12.0}),
]


def _flat(overrides: list[str]) -> dict[str, Any]:
    lim = limits_from_mission(load_mission(HOVER_MISSION, ["safety=null", *overrides]))
    return {
        f"{part}.{k}": v
        for part, obj in (("supervisor", lim.supervisor), ("preflight", lim.preflight))
        for k, v in dataclasses.asdict(obj).items()
    }


def _mission_fields(cls: type[Any]) -> set[str]:
    return {
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }


def test_the_default_limits_are_the_documented_safety_defaults() -> None:
    m = load_mission(HOVER_MISSION, ["safety=null"])
    lim = limits_from_mission(m)
    t = tension_at_equilibrium(m.system_params())
    assert lim.supervisor == Limits(
        mocap_lost_s=0.25,
        link_lost_s=1.5,
        tension_min_n=0.3 * min(t),
        tension_max_n=2.5 * max(t),
        geofence_min=None,
        geofence_max=None,
        max_bar_tilt_deg=25.0,
        max_position_error_m=0.75,
        land_position_error_m=1.5,
        battery_land_pct=15,
    )
    assert lim.preflight == PreflightLimits(
        max_heartbeat_age_s=1.5,
        min_mocap_rate_fraction=0.9,
        geometry_tol_m=0.1,
        ground_height_m=0.5,
        attitude_tol_deg=5.0,
        heading_tol_deg=10.0,
        battery_arm_pct=40,
        max_hover_thrust_fraction=0.85,
    )


@pytest.mark.parametrize(("overrides", "expected"), CASES, ids=[c[0][0].split("=")[0] for c in CASES])
def test_a_changed_safety_value_changes_the_derived_limits(
    overrides: list[str], expected: dict[str, Any]
) -> None:
    base, changed = _flat([]), _flat(overrides)
    for key, value in expected.items():
        assert changed[key] == pytest.approx(value), key
        assert base[key] != changed[key], key
    assert {k: v for k, v in changed.items() if k not in expected} == {
        k: v for k, v in base.items() if k not in expected
    }


def test_every_mission_given_limit_is_derived_and_tested() -> None:
    """A limit without a default of its own must come from the mission: a new one needs a case here."""
    covered = {k for _, exp in CASES for k in exp}
    assert covered == {f"supervisor.{n}" for n in _mission_fields(Limits)} | {
        f"preflight.{n}" for n in _mission_fields(PreflightLimits)
    }


def test_the_tension_limits_follow_the_system() -> None:
    light = limits_from_mission(load_mission(HOVER_MISSION)).supervisor
    m = load_mission(HOVER_MISSION, ["bar.mass=2.0", "bar.geometry.rod_mass=0.8"])
    heavy = limits_from_mission(m).supervisor
    t = tension_at_equilibrium(m.system_params())
    assert (heavy.tension_min_n, heavy.tension_max_n) == pytest.approx((0.3 * min(t), 2.5 * max(t)))
    assert heavy.tension_max_n > light.tension_max_n
