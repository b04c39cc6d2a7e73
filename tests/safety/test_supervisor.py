"""The supervisor fed synthetic time, transitions as a table (as PX4's failsafe tests do)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import pytest

from flightapp.config.limits import supervisor_limits
from flightapp.config.safety import Geofence, SafetyConfig
from flightapp.safety.supervisor import (
    RULES,
    Observations,
    Response,
    Supervisor,
    VehicleObs,
)

# the config's defaults, a 6 m box, and tension limits set outright (the static tensions unused)
LIM = supervisor_limits(
    SafetyConfig(
        geofence=Geofence(min=(-3.0, -3.0, 0.0), max=(3.0, 3.0, 3.0)),
        tension_min_n=1.0,
        tension_max_n=60.0,
    ),
    static_tensions_n=(7.3, 7.3),
)


def nominal(t: float) -> Observations:
    v = VehicleObs(
        link_age_s=0.2,
        armed=True,
        in_attitude_mode=True,
        attitude_mode_seen=True,
        mocap_age_s=0.01,
        cable_length_m=1.45,
        cable_nominal_m=1.45,
        tension_n=7.3,
        saturated=False,
        battery_pct=80,
        position=(1.0, 0.0, 1.85),
    )
    w = replace(v, cable_length_m=1.2, cable_nominal_m=1.2, position=(-1.0, 0.0, 1.6))
    return Observations(
        t=t,
        airborne=True,
        bar_loaded=True,
        bar_mocap_age_s=0.01,
        bar_position=(0.0, 0.0, 0.4),
        bar_tilt_deg=1.0,
        bar_rate=0.1,
        position_error_m=0.02,
        loop_gap_s=0.01,
        vehicles=(v, w),
        ids=("astec", "tarot"),
    )


def veh(i: int, **kw: object) -> Callable[[Observations], Observations]:
    def f(o: Observations) -> Observations:
        vs = list(o.vehicles)
        vs[i] = replace(vs[i], **kw)  # type: ignore[arg-type]
        return replace(o, vehicles=(vs[0], vs[1]))

    return f


def bar(**kw: object) -> Callable[[Observations], Observations]:
    return lambda o: replace(o, **kw)  # type: ignore[arg-type]


# fault, how long it lasts [s], the response expected at its end, the rule that must name it
TABLE = [
    ("nominal flight", lambda o: o, 10.0, Response.OK, ""),
    ("bar mocap 100 ms late", bar(bar_mocap_age_s=0.1), 0.1, Response.WARN, "mocap_late"),
    ("bar mocap lost", bar(bar_mocap_age_s=0.3), 0.05, Response.AUTOLAND, "mocap_lost"),
    ("one vehicle's mocap lost", veh(1, mocap_age_s=0.5), 0.05, Response.AUTOLAND, "mocap_lost"),
    ("link lost to the tarot", veh(1, link_age_s=2.0), 0.05, Response.AUTOLAND, "link_lost"),
    (
        "pilot takeover on the astec",
        veh(0, in_attitude_mode=False),
        0.05,
        Response.AUTOLAND,
        "left_attitude_mode",
    ),
    (
        "tarot disarmed in flight",
        veh(1, armed=False),
        0.05,
        Response.AUTOLAND,
        "disarmed_in_flight",
    ),
    ("control loop stalled", bar(loop_gap_s=0.3), 0.05, Response.AUTOLAND, "loop_stalled"),
    (
        "cable broke (astec drifts away)",
        veh(0, cable_length_m=1.8),
        0.5,
        Response.AUTOLAND,
        "cable_detached",
    ),
    (
        "cable slack (tarot below its reach)",
        veh(1, cable_length_m=0.9),
        0.5,
        Response.LAND,
        "cable_slack",
    ),
    ("overload 3 s", veh(0, tension_n=80.0), 3.0, Response.LAND, "overload"),
    ("overload 1 s", veh(0, tension_n=80.0), 1.0, Response.HOLD, "tension_high"),
    ("tension low", veh(1, tension_n=0.2), 0.5, Response.WARN, "tension_low"),
    ("bar outside the geofence", bar(bar_position=(3.2, 0.0, 0.4)), 1.0, Response.HOLD, "geofence"),
    (
        "vehicle far outside the geofence",
        veh(0, position=(4.0, 0.0, 1.8)),
        1.0,
        Response.LAND,
        "geofence_far",
    ),
    ("bar 1 m off its reference", bar(position_error_m=1.0), 1.0, Response.HOLD, "position_error"),
    (
        "bar 2 m off its reference",
        bar(position_error_m=2.0),
        1.0,
        Response.LAND,
        "position_error_large",
    ),
    ("bar tilted 40 deg", bar(bar_tilt_deg=40.0), 1.0, Response.HOLD, "bar_tilt"),
    ("bar swinging fast", bar(bar_rate=3.0), 1.0, Response.HOLD, "bar_swing"),
    ("battery low", veh(1, battery_pct=10), 1.5, Response.LAND, "battery_low"),
    ("saturated 3 s", veh(0, saturated=True), 3.0, Response.WARN, "saturated"),
    (
        "at the thrust limit 2.5 s",
        veh(1, saturated=True, thrust_limited=True),
        2.5,
        Response.LAND,
        "thrust_limit",
    ),
    (
        "at the thrust limit 1 s",
        veh(1, saturated=True, thrust_limited=True),
        1.0,
        Response.OK,
        "",
    ),
    ("control cycle 60 ms late", bar(loop_gap_s=0.06), 0.05, Response.WARN, "loop_late"),
    ("link drops 30 % of setpoints 1 s", veh(0, link_drop_fraction=0.3), 1.0, Response.AUTOLAND,
     "link_saturated"),
    ("link drops 5 % of setpoints 2 s", veh(0, link_drop_fraction=0.05), 2.0, Response.OK, ""),
]
_RULE = {r.name: r for r in RULES}
DEBOUNCED = [row for row in TABLE if row[4] and _RULE[row[4]].debounce_s(LIM) >= 0.05]


@pytest.mark.parametrize(
    ("what", "fault", "duration", "expected", "rule"), TABLE, ids=[r[0] for r in TABLE]
)
def test_transition_table(
    what: str,
    fault: Callable[[Observations], Observations],
    duration: float,
    expected: Response,
    rule: str,
) -> None:
    sup = Supervisor(LIM)
    dt = 0.01
    t = 0.0
    for _ in range(100):  # one second of nominal flight first
        assert sup.update(nominal(t)).response == Response.OK
        t += dt
    t_fault = t
    d = sup.update(fault(nominal(t)))
    while t < t_fault + duration:
        t += dt
        d = sup.update(fault(nominal(t)))
    assert d.response == expected, (what, d)
    assert d.rule == rule
    if rule:
        assert d.detected_at == pytest.approx(t_fault)  # detection is stamped at the first sample
        assert rule in d.active or expected == Response.WARN


@pytest.mark.parametrize(
    ("what", "fault", "duration", "expected", "rule"), DEBOUNCED, ids=[r[0] for r in DEBOUNCED]
)
def test_a_glitch_shorter_than_the_debounce_does_not_trigger_its_rule(
    what: str,
    fault: Callable[[Observations], Observations],
    duration: float,
    expected: Response,
    rule: str,
) -> None:
    deb = _RULE[rule].debounce_s(LIM)
    sup = Supervisor(LIM)
    for k in range(round(0.5 * deb / 0.01)):
        d = sup.update(fault(nominal(k * 0.01)))
        assert rule not in d.active
    # the glitch ends: at most a lesser rule with a shorter debounce may have acted
    assert sup.update(nominal(1.0)).response < expected


def test_responses_only_escalate_and_hold_needs_the_operator() -> None:
    sup = Supervisor(LIM)
    t = 0.0
    for _ in range(100):
        sup.update(bar(position_error_m=1.0)(nominal(t)))
        t += 0.01
    assert sup.response == Response.HOLD
    # the cause went away: the pair keeps holding until the operator resumes
    for _ in range(100):
        assert sup.update(nominal(t)).response == Response.HOLD
        t += 0.01
    assert sup.operator_resume()
    assert sup.update(nominal(t)).response == Response.OK
    # a worse fault escalates, and stays escalated
    for _ in range(5):
        sup.update(bar(bar_mocap_age_s=1.0)(nominal(t)))
        t += 0.01
    escalated: Response = sup.response  # (mypy narrowed sup.response to HOLD above)
    assert escalated == Response.AUTOLAND
    assert not sup.operator_resume()
    assert sup.update(nominal(t)).response == Response.AUTOLAND
    assert [d.rule for d in sup.history] == ["position_error", "mocap_lost"]


def test_on_the_ground_the_in_flight_rules_are_quiet() -> None:
    sup = Supervisor(LIM)
    o = replace(nominal(0.0), airborne=False, bar_loaded=False, bar_mocap_age_s=5.0, loop_gap_s=5.0)
    assert sup.update(o).response == Response.OK


def test_every_rule_is_exercised_by_the_table() -> None:
    assert {r.name for r in RULES} <= {row[4] for row in TABLE}


def test_an_unanswered_hold_becomes_a_controlled_landing() -> None:
    sup = Supervisor(replace(LIM, hold_timeout_s=30.0))
    t = 0.0
    while t < 1.0:
        sup.update(bar(position_error_m=1.0)(nominal(t)))
        t += 0.01
    assert sup.response == Response.HOLD
    while t < 30.0:
        assert sup.update(nominal(t)).response == Response.HOLD
        t += 0.01
    while t < 31.0:
        d = sup.update(nominal(t))
        t += 0.01
    assert d.response == Response.LAND
    assert d.rule == "hold_timeout"
    assert "without the operator" in d.cause


def test_docs_safety_table_is_generated_from_the_rules() -> None:
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    r = subprocess.run(
        [sys.executable, str(root / "tools" / "gen_safety_table.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr


def test_an_unchanged_decision_is_reused_and_every_change_gives_a_new_one() -> None:
    """update() hands back the last Decision while nothing in it changed (it runs every control
    cycle); a rule becoming active, the escalation itself, the update after it and an operator
    resume each give a new one with the right fields."""
    sup = Supervisor(LIM)
    first = sup.update(nominal(0.0))
    assert sup.update(nominal(0.01)) is first
    assert (first.response, first.rule, first.new, first.active) == (Response.OK, "", False, ())
    late = bar(loop_gap_s=0.1)  # loop_late: a warning without debounce
    w = sup.update(late(nominal(0.02)))
    assert w is not first
    assert (w.response, w.rule, w.new, w.active) == (
        Response.WARN,
        "loop_late",
        True,
        ("loop_late",),
    )
    w2 = sup.update(late(nominal(0.03)))
    assert w2 is not w
    assert not w2.new
    assert w2.active == ("loop_late",)
    assert sup.update(late(nominal(0.04))) is w2
    cleared = sup.update(nominal(0.05))  # warnings clear with their cause
    assert (cleared.response, cleared.active) == (Response.OK, ())
    t = 0.06
    while sup.response != Response.HOLD:
        sup.update(bar(position_error_m=1.0)(nominal(t)))
        t += 0.01
    held = sup.update(nominal(t))
    assert held.response == Response.HOLD
    assert held.active == ()
    assert sup.operator_resume()
    resumed = sup.update(nominal(t + 0.01))
    assert resumed is not held
    assert (resumed.response, resumed.rule) == (Response.OK, "")
