from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core.params import BarReference
from flightapp.flight.trajectory import PoseTarget, ReferenceTrajectory, Transition, minjerk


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
