"""The plan on the time axis (flightapp/flight/plan.py): the timing rules of docs/config.md, the pose
in force during each step, and the reference trajectory the flight follows."""

from __future__ import annotations

import math

import pytest

from flightapp.flight.plan import (
    StepSpec,
    TransitionKind,
    plan_trajectory,
    step_times,
    timeline,
)
from flightapp.flight.trajectory import Transition


def goto(
    x: float,
    at: float | None = None,
    transition: TransitionKind = "step",
    transition_time: float | None = None,
) -> StepSpec:
    return StepSpec(
        "goto", at, position=(x, 0.0, 1.0), transition=transition, transition_time=transition_time
    )


STEPS = [
    goto(0.0),  # 0 .. next at
    goto(1.0, at=10.0, transition="minjerk", transition_time=2.0),  # 10 .. 12
    StepSpec("hold", duration=5.0),  # 12 .. 17
    StepSpec("goto", position=(1.0, 1.0, 1.0), yaw_deg=90.0, at=20.0, duration=4.0),  # gap held
    StepSpec("land"),  # 24 .. open
]


def test_step_times_follow_the_documented_rules() -> None:
    starts, ends = step_times(STEPS)
    assert starts == [0.0, 10.0, 12.0, 20.0, 24.0]
    assert ends == [10.0, 12.0, 17.0, 24.0, None]
    # a goto without duration before a step without `at`: its transition time (0 for a step)
    assert step_times([goto(0.0), StepSpec("hold", duration=1.0)]) == ([0.0, 0.0], [0.0, 1.0])
    # a start after an open end is undefined
    assert step_times([goto(0.0), StepSpec("hold"), StepSpec("hold")])[0] == [0.0, 0.0, None]


def test_the_timeline_carries_the_last_pose_through_hold_and_land() -> None:
    tl = timeline(STEPS)
    assert [s.kind for s in tl] == ["goto", "goto", "hold", "goto", "land"]
    assert tl[2].target == tl[1].target == (1.0, 0.0, 1.0)
    assert (tl[1].transition, tl[1].transition_time) == ("minjerk", 2.0)
    assert (tl[2].transition, tl[2].transition_time) == ("step", 0.0)
    assert tl[4].target == (1.0, 1.0, 1.0)
    assert tl[4].reference().yaw == pytest.approx(math.pi / 2)


def test_an_undefined_start_is_refused() -> None:
    with pytest.raises(ValueError, match="plan step 2: start time undefined"):
        timeline([goto(0.0), StepSpec("hold"), StepSpec("hold")])


def test_the_trajectory_follows_the_plan_and_ends_where_the_landing_starts() -> None:
    traj, end = plan_trajectory(timeline(STEPS))
    assert end == 24.0
    assert traj.at(0.0).position == (0.0, 0.0, 1.0)
    assert traj.at(11.0).position == pytest.approx((0.5, 0.0, 1.0))  # min-jerk half-way
    assert traj.at(12.0).position == pytest.approx((1.0, 0.0, 1.0))
    assert traj.at(19.0).position == pytest.approx((1.0, 0.0, 1.0))  # the gap is held
    assert traj.at(20.0).position == (1.0, 1.0, 1.0)
    assert traj.at(20.0).yaw == pytest.approx(math.pi / 2)
    kinds = [t.transition for t in traj.targets]
    assert kinds == [Transition.STEP, Transition.MINJERK, Transition.STEP, Transition.STEP]
    assert traj.targets[3].label == "goto (1.00, 1.00, 1.00) m, 90 deg"


def test_without_a_land_step_the_plan_ends_with_its_last_step() -> None:
    _, end = plan_trajectory(timeline(STEPS[:4]))
    assert end == 24.0
    _, end = plan_trajectory(timeline([goto(0.0, at=0.0, transition="minjerk", transition_time=3.0)]))
    assert end == 3.0  # an open-ended last goto: the end of its transition


def test_a_plan_without_a_pose_has_no_trajectory() -> None:
    with pytest.raises(ValueError, match="no pose"):
        plan_trajectory(timeline([StepSpec("land")]))
