"""The motion profile's phases on synthetic time (the physics is exercised in the SITL tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core.params import BarReference, SystemParams
from flightapp.flight.estimator import MocapEstimator, Pose
from flightapp.flight.profile import MotionProfile, Phase, ProfileTiming
from flightapp.flight.trajectory import PoseTarget, ReferenceTrajectory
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
