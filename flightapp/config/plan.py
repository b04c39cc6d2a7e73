"""The `plan` section: goto / hold / land steps, their timing rules and the errors naming them."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from flightapp.config.fields import (
    Loc,
    NonNegative,
    Positive,
    Real,
    Strict,
    Vec3,
    fmt,
    raise_issues,
)
from flightapp.flight.plan import StepKind, StepSpec, TimedStep, step_times, timeline


class GotoStep(Strict):
    """Move the bar's reference to a pose (Remark 1): p* [m] world ENU, heading of n* [deg]."""

    position: Vec3
    yaw_deg: Real
    at: NonNegative | None = Field(None, description="start time, from the plan's start [s]")
    duration: Positive | None = Field(None, description="how long the step lasts [s]")
    transition: Literal["step", "minjerk"] = "step"
    transition_time: Positive | None = Field(
        None, description="minjerk only: time to reach the pose [s]"
    )

    @model_validator(mode="after")
    def _transition(self) -> GotoStep:
        if self.transition == "minjerk" and self.transition_time is None:
            raise_issues([(("transition_time",), "required with transition: minjerk")])
        if self.transition == "step" and self.transition_time is not None:
            raise_issues([(("transition_time",), "only meaningful with transition: minjerk")])
        return self


class HoldStep(Strict):
    """Keep the previous pose."""

    at: NonNegative | None = None
    duration: Positive | None = None


class LandStep(Strict):
    """Put the bar down below the last pose and land both vehicles (last step only)."""

    at: NonNegative | None = None


class PlanStep(Strict):
    """One step, written as a one-key mapping: {goto: {...}}, {hold: {...}} or {land: {}} (or `land`)."""

    goto: GotoStep | None = None
    hold: HoldStep | None = None
    land: LandStep | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_word(cls, data: Any) -> Any:
        if data == "land":
            return {"land": {}}
        return data

    @model_validator(mode="after")
    def _exactly_one(self) -> PlanStep:
        if sum(s is not None for s in (self.goto, self.hold, self.land)) != 1:
            raise_issues([((), "a step is exactly one of {goto: ...}, {hold: ...}, {land: ...}")])
        return self

    @property
    def kind(self) -> StepKind:
        return "goto" if self.goto is not None else "hold" if self.hold is not None else "land"

    def spec(self) -> StepSpec:
        """The step as the timeline reads it (flightapp.flight.plan)."""
        if self.goto is not None:
            g = self.goto
            return StepSpec(
                "goto", g.at, g.duration, g.position, g.yaw_deg, g.transition, g.transition_time
            )
        if self.hold is not None:
            return StepSpec("hold", self.hold.at, self.hold.duration)
        assert self.land is not None
        return StepSpec("land", self.land.at)


class Plan(Strict):
    steps: list[PlanStep] = Field(min_length=1)

    @model_validator(mode="after")
    def _consistent(self) -> Plan:
        raise_issues([(("steps", *loc), reason) for loc, reason in _timeline_issues(self.steps)])
        return self

    def timeline(self) -> tuple[TimedStep, ...]:
        """Start/end time and pose of every step (docs/config.md, "Timing"; flightapp.flight.plan)."""
        return timeline([step.spec() for step in self.steps])


def _timeline_issues(steps: list[PlanStep]) -> list[tuple[Loc, str]]:
    issues: list[tuple[Loc, str]] = []
    if steps[0].kind != "goto":
        issues.append(((0,), "the first step must be a goto (it sets the initial bar pose)"))
    for k, step in enumerate(steps):
        if step.kind == "land" and k != len(steps) - 1:
            issues.append(((k, "land"), "land must be the last step"))
    specs = [step.spec() for step in steps]
    starts, ends = step_times(specs)
    for k, step in enumerate(steps):
        at = specs[k].at
        loc: Loc = (k, step.kind)
        if starts[k] is None:
            issues.append(
                (loc, f"start time undefined: give it 'at', or give step {k - 1} a 'duration'")
            )
            continue
        if k == 0 or at is None:
            continue
        prev_start, prev_end = starts[k - 1], ends[k - 1]
        prev_has_duration = specs[k - 1].duration is not None
        if prev_start is not None and at <= prev_start:
            issues.append(
                (
                    (*loc, "at"),
                    f"{fmt(at)} s is not after step {k - 1}'s start ({fmt(prev_start)} s)",
                )
            )
        elif prev_has_duration and prev_end is not None and at < prev_end - 1e-9:
            issues.append(
                ((*loc, "at"), f"{fmt(at)} s is before step {k - 1} ends ({fmt(prev_end)} s)")
            )
    for k, step in enumerate(steps):
        g = step.goto
        s, e = starts[k], ends[k]
        if (
            g is not None
            and g.transition_time is not None
            and s is not None
            and e is not None
            and g.transition_time > e - s + 1e-9
        ):
            issues.append(
                (
                    (k, "goto", "transition_time"),
                    f"{fmt(g.transition_time)} s is longer than the step ({fmt(e - s)} s)",
                )
            )
    return issues
