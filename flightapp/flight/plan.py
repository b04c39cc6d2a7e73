"""The flight plan on the time axis: when each step starts and ends, the pose in force, and the bar
reference trajectory it makes (flightapp.flight.trajectory). Pure: plain data in, plain data out.

The steps come from the mission's `plan:` section (flightapp.config.plan, which also validates the
timing rules that make every start defined); docs/config.md, "Timing", is the specification:

- start of a step: its `at` if given, else the end of the previous step (the first starts at 0);
- end of a step: start + `duration` if given; else the next step's `at`; else, for a goto that is
  not last, start + `transition_time` (0 for a step transition); else open-ended (None).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from flightapp.core.params import BarReference
from flightapp.flight.trajectory import PoseTarget, ReferenceTrajectory, Transition

StepKind = Literal["goto", "hold", "land"]
TransitionKind = Literal["step", "minjerk"]
Position = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class StepSpec:
    """One plan step as written: its kind, its timing fields and, for a goto, its pose."""

    kind: StepKind
    at: float | None = None  # [s] from the plan's start
    duration: float | None = None  # [s]
    position: Position | None = None  # goto: the bar position p* [m], world ENU
    yaw_deg: float = 0.0  # goto: heading of n* [deg]
    transition: TransitionKind = "step"
    transition_time: float | None = None  # [s], minjerk only


@dataclass(frozen=True, slots=True)
class TimedStep:
    """A plan step placed on the time axis (see `timeline`)."""

    index: int
    kind: StepKind
    start: float  # [s] from the plan's start
    end: float | None  # None: open-ended (last step)
    target: (
        Position  # bar position reference p* [m] in force during the step (after its transition)
    )
    yaw_deg: float
    transition: TransitionKind
    transition_time: float  # [s], 0 for step

    def reference(self) -> BarReference:
        return BarReference(position=self.target, yaw=math.radians(self.yaw_deg))


def step_times(steps: Sequence[StepSpec]) -> tuple[list[float | None], list[float | None]]:
    """Start and end of each step (None: undefined, or open-ended for the last one)."""
    starts: list[float | None] = []
    ends: list[float | None] = []
    prev_end: float | None = 0.0
    n = len(steps)
    for k, step in enumerate(steps):
        start = step.at if step.at is not None else prev_end
        nxt_at = steps[k + 1].at if k + 1 < n else None
        end: float | None
        if start is None:
            end = None
        elif step.duration is not None:
            end = start + step.duration
        elif nxt_at is not None:
            end = nxt_at
        elif step.kind == "goto" and k + 1 < n:
            end = start + (step.transition_time or 0.0)
        else:
            end = None
        starts.append(start)
        ends.append(end)
        prev_end = end
    return starts, ends


def timeline(steps: Sequence[StepSpec]) -> tuple[TimedStep, ...]:
    """Start/end time and pose of every step; a hold or land keeps the previous goto's pose.

    Raises ValueError if a start is undefined (the config's validation rules that out).
    """
    starts, ends = step_times(steps)
    out: list[TimedStep] = []
    pos: Position = (0.0, 0.0, 0.0)
    yaw = 0.0
    for k, step in enumerate(steps):
        s = starts[k]
        if s is None:
            raise ValueError(f"plan step {k}: start time undefined")
        trans: TransitionKind = "step"
        ttime = 0.0
        if step.kind == "goto" and step.position is not None:
            pos, yaw = step.position, step.yaw_deg
            trans, ttime = step.transition, step.transition_time or 0.0
        out.append(
            TimedStep(
                index=k,
                kind=step.kind,
                start=s,
                end=ends[k],
                target=pos,
                yaw_deg=yaw,
                transition=trans,
                transition_time=ttime,
            )
        )
    return tuple(out)


def plan_trajectory(steps: Sequence[TimedStep]) -> tuple[ReferenceTrajectory, float]:
    """The plan as a bar reference trajectory on the plan's clock, and the plan's end time [s]
    (the land step's start; else the end of the last step, or of its transition)."""
    targets: list[PoseTarget] = []
    end = 0.0
    initial: BarReference | None = None
    for st in steps:
        if st.kind == "land":
            end = st.start
            break
        ref = st.reference()
        if initial is None:
            initial = ref
        trans = Transition.MINJERK if st.transition == "minjerk" else Transition.STEP
        label = f"{st.kind} ({ref.position[0]:.2f}, {ref.position[1]:.2f}, {ref.position[2]:.2f}) m, {st.yaw_deg:.0f} deg"
        targets.append(
            PoseTarget(st.start, ref.position, ref.yaw, trans, st.transition_time, label)
        )
        end = st.end if st.end is not None else st.start + st.transition_time
    if initial is None:
        raise ValueError("the plan has no pose")
    return ReferenceTrajectory(initial, targets), end
