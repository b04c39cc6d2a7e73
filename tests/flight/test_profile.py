"""The motion profile's phases on synthetic time (the physics is exercised in the SITL tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core.params import BarReference, SystemParams
from flightapp.flight.estimator import MocapEstimator, Pose
from flightapp.flight.profile import MotionProfile, Phase, ProfileTiming
from flightapp.flight.trajectory import PoseTarget, ReferenceTrajectory, Transition
from tests.flight.test_estimator import _pose

PLAN_START = BarReference((0.4, -0.5, 0.4), math.pi / 2)


def _ground_estimate(params: SystemParams):  # type: ignore[no-untyped-def]
    est = MocapEstimator(100.0)
    bar = Pose(np.array([0.4, -0.5, 0.05]), _pose(np.zeros(3), math.pi / 2).q_wxyz)
    v1 = _pose(np.array([0.4, 1.1, 0.1]))  # beside the +d end (along +y at yaw 90 deg)
    v2 = _pose(np.array([0.4, -2.1, 0.1]))
    est.update(0.0, bar, v1, v2)
    return est.estimate(0.0)


def _profile(params: SystemParams) -> MotionProfile:
    plan = ReferenceTrajectory(PLAN_START, [PoseTarget(5.0, (0.9, -0.5, 0.4), math.pi / 2)])
    return MotionProfile(params, plan, plan_end=10.0, timing=ProfileTiming())


def _run(p: MotionProfile, est, t0: float, t1: float, dt: float = 0.01) -> list[Phase]:  # type: ignore[no-untyped-def]
    seen: list[Phase] = []
    t = t0
    while t < t1:
        p.command(t, est)
        if not seen or seen[-1] is not p.phase:
            seen.append(p.phase)
        t += dt
    return seen


def test_full_sequence_from_ground_to_ground(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    p = _profile(paper_params)
    first = p.command(0.0, est)
    assert first.load_fraction == 0.0
    p.begin_takeoff(0.0, est)
    c0 = p.command(0.0, est)
    # at the start every vehicle target is where the vehicle is: no jump
    taut = p._taut_points(p._ground_ref)
    np.testing.assert_allclose(taut[0] + c0.offsets[0], est.vehicles[0].position, atol=1e-12)
    phases = _run(p, est, 0.0, 120.0)
    assert phases == [
        Phase.TAKEOFF,
        Phase.LIFT,
        Phase.ASCEND,
        Phase.PLAN,
        Phase.LOWER,
        Phase.RELEASE,
        Phase.DESCEND,
        Phase.LANDED,
    ]
    # landed beside the ends of the bar, on the ground
    spots = p.landing_spots()
    assert spots[0][2] == pytest.approx(0.1)
    # the plan moved the bar to x = 0.9; vehicle 1 (d = +1) lands 0.6 m beyond its end along n = +y
    assert np.linalg.norm(spots[0][:2] - np.array([0.9, -0.5 + 1.0 + 0.6])) < 1e-9


def test_hold_freezes_the_reference_and_resume_continues(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    p = _profile(paper_params)
    p.begin_takeoff(0.0, est)
    _run(p, est, 0.0, 15.0)  # timeline: take-off 0-6 s, lift 6-9, ascend 9-13, plan 13-23
    assert p.phase is Phase.PLAN
    p.hold(15.0)
    ref_a = p.command(15.0, est).reference
    ref_b = p.command(100.0, est).reference  # time passes while holding: still here
    assert ref_a == ref_b
    assert p.phase is Phase.PLAN
    p.resume(100.0)
    _run(p, est, 100.0, 140.0)
    assert p.phase is not Phase.PLAN


def test_land_request_takes_the_safe_way_down_from_each_phase(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    for stop_at, expected in ((2.0, Phase.DESCEND), (7.0, Phase.RELEASE), (15.0, Phase.LOWER)):
        p = _profile(paper_params)
        p.begin_takeoff(0.0, est)
        _run(p, est, 0.0, stop_at)
        p.request_land(stop_at)
        assert p.phase is expected, (stop_at, p.phase)
        assert _run(p, est, stop_at, stop_at + 60.0)[-1] is Phase.LANDED


def test_lowering_starts_from_the_current_reference(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    p = _profile(paper_params)
    p.begin_takeoff(0.0, est)
    _run(p, est, 0.0, 18.0)
    here = p.reference
    p.request_land(18.0)
    assert p.command(18.0, est).reference.position == pytest.approx(here.position)


def _in_phase(p: MotionProfile, est, phase: Phase, t0: float = 0.0, dt: float = 0.01) -> float:  # type: ignore[no-untyped-def]
    t = t0
    while p.phase is not phase:
        p.command(t, est)
        t += dt
        assert t < t0 + 200.0, p.phase
    return t


def test_ascent_gives_the_references_velocity_and_acceleration(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    p = _profile(paper_params)
    p.begin_takeoff(0.0, est)
    t = _in_phase(p, est, Phase.ASCEND) + 1.0
    h = 1e-4
    c0, cp, cm = (p.command(x, est) for x in (t, t + h, t - h))
    v = (np.array(cp.reference.position) - np.array(cm.reference.position)) / (2 * h)
    np.testing.assert_allclose(c0.reference_rates.velocity, v, atol=1e-8)
    assert c0.reference_rates.velocity[2] > 0.05  # going up
    a = (np.array(cp.reference_rates.velocity) - np.array(cm.reference_rates.velocity)) / (2 * h)
    np.testing.assert_allclose(c0.reference_rates.acceleration, a, atol=1e-6)
    # a held reference stands still
    p.hold(t)
    assert p.command(t + 1.0, est).reference_rates.is_zero


def test_plan_rates_are_the_plans_vertical_motion(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    plan = ReferenceTrajectory(
        PLAN_START,
        [PoseTarget(2.0, (0.9, -0.5, 0.7), 0.0, Transition.MINJERK, 3.0)],  # up, sideways, a turn
    )
    p = MotionProfile(paper_params, plan, plan_end=10.0, timing=ProfileTiming())
    p.begin_takeoff(0.0, est)
    t = _in_phase(p, est, Phase.PLAN)
    for dt in (0.5, 3.0, 4.5, 6.0):
        c = p.command(t + dt, est)
        full = plan.rates_at(p.plan_time(t + dt) or 0.0)
        assert c.reference_rates == full.vertical()
    moving = p.command(t + 3.0, est).reference_rates
    assert moving.velocity[2] != 0.0  # the climb is fed forward ...
    assert moving.velocity[:2] == (0.0, 0.0)  # ... the sideways move and the turn are not
    assert moving.yaw_rate == 0.0
    assert not plan.rates_at(p.plan_time(t + 3.0) or 0.0).vertical().is_zero


def _lifted_estimate(params: SystemParams, rise: float):  # type: ignore[no-untyped-def]
    est = MocapEstimator(100.0)
    bar = Pose(np.array([0.4, -0.5, 0.05 + rise]), _pose(np.zeros(3), math.pi / 2).q_wxyz)
    est.update(
        0.0, bar, _pose(np.array([0.4, 0.5, 1.5 + rise])), _pose(np.array([0.4, -1.5, 1.25 + rise]))
    )
    return est.estimate(0.0)


def test_known_bar_mass_lifts_without_a_pick_up(paper_params: SystemParams) -> None:
    est = _ground_estimate(paper_params)
    for m_hat in (None, paper_params.m):
        p = MotionProfile(paper_params, _profile(paper_params).plan, 10.0, ProfileTiming(), m_hat)
        p.begin_takeoff(0.0, est)
        t = _in_phase(p, est, Phase.ASCEND)
        assert t == pytest.approx(9.0, abs=0.05)  # take-off 6 s + lift 3 s, as before


def test_unknown_bar_mass_is_picked_up_before_the_ascent(paper_params: SystemParams) -> None:
    """m_hat = 0: after the load ramp the integrators are given the weight of a growing mass until
    the bar is seen off the ground; the ascent starts once it hangs still at the pick-up pose."""
    ground = _ground_estimate(paper_params)
    tm = ProfileTiming()
    p = MotionProfile(paper_params, _profile(paper_params).plan, 10.0, tm, m_hat=0.0)
    p.begin_takeoff(0.0, ground)
    t = _in_phase(p, ground, Phase.LIFT)
    t = _run_until(p, ground, t, t + tm.lift_s + 2.0)
    c = p.command(t, ground)
    assert p.phase is Phase.LIFT
    assert c.integral_load == pytest.approx(tm.pickup_rate * paper_params.m * 2.0, abs=0.01)
    assert not c.integrate
    assert c.reference.position[2] == pytest.approx(0.05 + tm.pickup_clearance)
    # the bar leaves the ground: the load stops growing, then the integrators take over
    high = _lifted_estimate(paper_params, 2 * tm.pickup_clearance)
    load = c.integral_load
    assert load is not None
    c = p.command(t + 0.01, high)
    # set back by what the ramp added in the time the bar takes to show it is lifted
    backoff = tm.pickup_rate * paper_params.m * tm.pickup_backoff_s
    assert c.integral_load == pytest.approx(load - backoff, abs=0.01)
    c = p.command(t + 0.02, high)  # 2 cm above the pick-up pose: not there yet
    assert _phase(p) is Phase.LIFT
    assert c.integral_load is None
    assert c.integrate
    c = p.command(t + 0.03, _lifted_estimate(paper_params, tm.pickup_clearance))  # still: go
    assert _phase(p) is Phase.ASCEND
    assert "lifted off at" in p.transitions[-1][2]
    assert p.command(t + 0.04, ground).reference.position[2] == pytest.approx(
        0.05 + tm.pickup_clearance, abs=1e-6
    )


def test_a_bar_that_does_not_lift_is_put_down(paper_params: SystemParams) -> None:
    ground = _ground_estimate(paper_params)
    tm = ProfileTiming()
    p = MotionProfile(paper_params, _profile(paper_params).plan, 10.0, tm, m_hat=0.0)
    p.begin_takeoff(0.0, ground)
    seen = _run(p, ground, 0.0, 40.0)
    assert seen[:3] == [Phase.TAKEOFF, Phase.LIFT, Phase.RELEASE]
    give_up = next(x for x in p.transitions if x[1] is Phase.RELEASE)
    assert give_up[0] == pytest.approx(6.0 + tm.lift_s + tm.pickup_max / tm.pickup_rate, abs=0.05)
    assert "bar not lifted" in give_up[2]
    assert p.land_requested
    assert seen[-1] is Phase.LANDED


def _run_until(p: MotionProfile, est, t0: float, t1: float, dt: float = 0.01) -> float:  # type: ignore[no-untyped-def]
    t = t0
    while t < t1:
        p.command(t, est)
        t += dt
    return t


def _phase(p: MotionProfile) -> Phase:
    """p.phase, read anew (an assert on p.phase would narrow it for mypy across commands)."""
    return p.phase
