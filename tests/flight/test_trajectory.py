from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core.params import BarReference
from flightapp.flight.trajectory import (
    PoseTarget,
    ReferenceTrajectory,
    Transition,
    minjerk,
    minjerk_derivatives,
)


def test_minjerk_endpoints_and_monotonic() -> None:
    s = np.linspace(0, 1, 101)
    y = np.array([minjerk(float(x)) for x in s])
    assert y[0] == 0.0
    assert y[-1] == 1.0
    assert np.all(np.diff(y) >= 0)
    h = 1e-4
    assert (minjerk(h) - minjerk(0)) / h < 1e-6  # zero slope at the start


def test_step_and_smooth_transitions() -> None:
    init = BarReference((0.4, -0.5, 0.4), math.pi / 2)
    traj = ReferenceTrajectory(
        init,
        [
            PoseTarget(55.0, (0.9, -0.5, 0.4), math.pi / 2),
            PoseTarget(60.0, (0.9, -0.5, 0.4), 0.0, Transition.MINJERK, 4.0),
        ],
    )
    assert traj.at(54.99).position == init.position
    assert traj.at(55.0).position == pytest.approx((0.9, -0.5, 0.4))
    assert traj.at(62.0).yaw == pytest.approx(math.pi / 4)
    assert traj.at(64.0).yaw == pytest.approx(0.0, abs=1e-12)
    assert traj.settled_after(1) == 64.0
    assert traj.segment_index(0.0) == -1


def test_heading_takes_the_short_way_round() -> None:
    traj = ReferenceTrajectory(
        BarReference((0, 0, 1), math.radians(170)),
        [PoseTarget(0.0, (0, 0, 1), math.radians(-170), Transition.MINJERK, 2.0)],
    )
    assert abs(traj.at(1.0).yaw) == pytest.approx(math.pi, abs=1e-9)


def test_targets_out_of_order_are_rejected() -> None:
    with pytest.raises(ValueError, match="time order"):
        ReferenceTrajectory(
            BarReference(), [PoseTarget(5.0, (0, 0, 0), 0.0), PoseTarget(1.0, (0, 0, 0), 0.0)]
        )


def _plan() -> ReferenceTrajectory:
    return ReferenceTrajectory(
        BarReference((0.4, -0.5, 0.4), math.pi / 2),
        [
            PoseTarget(0.0, (0.4, -0.5, 0.4), math.pi / 2),
            PoseTarget(5.0, (0.9, -0.5, 0.6), math.pi / 2, Transition.MINJERK, 3.0),
            PoseTarget(10.0, (0.9, 0.5, 0.6), math.radians(-170), Transition.MINJERK, 4.0),
            PoseTarget(20.0, (0.0, 0.0, 1.0), 0.0),
        ],
    )


def _xyz_yaw(r: BarReference) -> np.ndarray:
    return np.array([*r.position, r.yaw])


def test_minjerk_derivatives_are_the_derivatives() -> None:
    h = 1e-6
    for s in (0.1, 0.3, 0.5, 0.77, 0.95):
        d1, d2 = minjerk_derivatives(s)
        assert d1 == pytest.approx((minjerk(s + h) - minjerk(s - h)) / (2 * h), rel=1e-8)
        assert d2 == pytest.approx(
            (minjerk_derivatives(s + h)[0] - minjerk_derivatives(s - h)[0]) / (2 * h), abs=1e-6
        )
    assert minjerk_derivatives(0.0) == (0.0, 0.0)
    assert minjerk_derivatives(1.0) == (0.0, 0.0)


def test_plan_rates_are_the_derivatives_of_the_plan() -> None:
    traj = _plan()
    h = 1e-5
    for t in (5.4, 6.5, 7.9, 10.3, 12.0, 13.8):
        r = traj.rates_at(t)
        dp = (_xyz_yaw(traj.at(t + h)) - _xyz_yaw(traj.at(t - h))) / (2 * h)
        # the heading goes the short way round through +-180 deg: unwrap the difference
        dp[3] = math.remainder(traj.at(t + h).yaw - traj.at(t - h).yaw, 2 * math.pi) / (2 * h)
        np.testing.assert_allclose([*r.velocity, r.yaw_rate], dp, atol=1e-7)
        k = 1e-3
        rp, rm = traj.rates_at(t + k), traj.rates_at(t - k)
        acc = [
            (a - b) / (2 * k)
            for a, b in zip([*rp.velocity, rp.yaw_rate], [*rm.velocity, rm.yaw_rate], strict=True)
        ]
        np.testing.assert_allclose([*r.acceleration, r.yaw_accel], acc, atol=1e-5)


def test_a_resting_or_stepped_reference_has_no_rates() -> None:
    traj = _plan()
    for t in (-1.0, 0.0, 3.0, 8.0, 9.99, 14.0, 19.0, 20.0, 25.0):
        assert traj.rates_at(t).is_zero, t
    assert not traj.rates_at(6.0).is_zero
