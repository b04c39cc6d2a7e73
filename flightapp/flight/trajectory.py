"""Bar-pose references over time: the plan's setpoints with step or smooth transitions.

The paper steps the reference (section VII); a step in p* is a step in every vehicle's p_i*, which
saturates the law of eq. 14 hard. A min-jerk transition (position and heading along the shortest
arc) over a given duration keeps the reference twice differentiable.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from flightapp.core.control import ZERO_RATES, ReferenceRates
from flightapp.core.params import BarReference
from flightapp.frames import wrap_pi


class Transition(Enum):
    STEP = "step"
    MINJERK = "minjerk"


@dataclass(frozen=True, slots=True)
class PoseTarget:
    """From time t_start on, move the bar towards (position, yaw) with the given transition."""

    t_start: float
    position: tuple[float, float, float]
    yaw: float  # [rad], ENU heading of n*
    transition: Transition = Transition.STEP
    transition_time: float = 0.0
    label: str = ""


def minjerk(s: float) -> float:
    """10 s^3 - 15 s^4 + 6 s^5 on [0, 1]: zero velocity and acceleration at both ends."""
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class ReferenceTrajectory:
    """The bar reference as a function of time, from an initial pose and a list of targets."""

    def __init__(self, initial: BarReference, targets: list[PoseTarget]) -> None:
        ts = [tg.t_start for tg in targets]
        if any(b < a for a, b in itertools.pairwise(ts)):
            raise ValueError("plan targets must be in time order")
        self._initial = initial
        self._targets = list(targets)
        # pose at the start of each segment, computed once (a target may start before the previous
        # transition ended: it starts from wherever the reference is then)
        self._starts: list[BarReference] = []
        prev = initial
        for k, tg in enumerate(self._targets):
            start = prev if k == 0 else self._eval_segment(k - 1, tg.t_start)
            self._starts.append(start)
            prev = start

    @property
    def targets(self) -> list[PoseTarget]:
        return list(self._targets)

    def _eval_segment(self, k: int, t: float) -> BarReference:
        tg = self._targets[k]
        a = self._starts[k]
        if tg.transition is Transition.STEP or tg.transition_time <= 0.0:
            s = 1.0 if t >= tg.t_start else 0.0
        else:
            s = minjerk((t - tg.t_start) / tg.transition_time)
        pa, pb = np.asarray(a.position), np.asarray(tg.position)
        p = pa + s * (pb - pa)
        yaw = wrap_pi(a.yaw + s * wrap_pi(tg.yaw - a.yaw))
        return BarReference(position=(float(p[0]), float(p[1]), float(p[2])), yaw=yaw)

    def at(self, t: float) -> BarReference:
        k = self.segment_index(t)
        if k < 0:
            return self._initial
        return self._eval_segment(k, t)

    def rates_at(self, t: float) -> ReferenceRates:
        """The velocity and acceleration of `at(t)`: the min-jerk derivatives of the segment in force
        (zero before the first target, after a transition, and for a STEP, whose jump has none)."""
        k = self.segment_index(t)
        if k < 0:
            return ZERO_RATES
        tg = self._targets[k]
        if tg.transition is Transition.STEP or tg.transition_time <= 0.0:
            return ZERO_RATES
        goal = BarReference(tg.position, tg.yaw)
        return minjerk_move(self._starts[k], goal, t - tg.t_start, tg.transition_time)[1]

    def segment_index(self, t: float) -> int:
        """Index of the target in force at t (-1 before the first)."""
        k = -1
        for i, tg in enumerate(self._targets):
            if t >= tg.t_start:
                k = i
        return k

    def settled_after(self, k: int) -> float:
        """Time at which target k's transition ends."""
        tg = self._targets[k]
        return tg.t_start + (tg.transition_time if tg.transition is Transition.MINJERK else 0.0)


def minjerk_derivatives(s: float) -> tuple[float, float]:
    """(dy/ds, d2y/ds2) of y = minjerk(s): 30 s^2 (1 - s)^2 and 60 s (1 - s)(1 - 2 s) inside (0, 1),
    zero outside (the reference rests before and after the move)."""
    if not 0.0 < s < 1.0:
        return 0.0, 0.0
    return 30.0 * s * s * (1.0 - s) ** 2, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)


def minjerk_move(
    a: BarReference, b: BarReference, elapsed: float, duration: float
) -> tuple[BarReference, ReferenceRates]:
    """The pose `elapsed` seconds into a min-jerk move from a to b (heading the short way round),
    with its velocity and acceleration (chain rule: d/dt = (1/T) d/ds)."""
    s_raw = elapsed / duration if duration > 0.0 else 1.0
    s = minjerk(s_raw)
    ds, dds = minjerk_derivatives(s_raw) if duration > 0.0 else (0.0, 0.0)
    k1, k2 = (ds / duration, dds / (duration * duration)) if duration > 0.0 else (0.0, 0.0)
    pa, pb = a.position, b.position
    dp = (pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2])
    dyaw = wrap_pi(b.yaw - a.yaw)
    ref = BarReference(
        (pa[0] + s * dp[0], pa[1] + s * dp[1], pa[2] + s * dp[2]), wrap_pi(a.yaw + s * dyaw)
    )
    if k1 == 0.0 and k2 == 0.0:
        return ref, ZERO_RATES
    rates = ReferenceRates(
        velocity=(k1 * dp[0], k1 * dp[1], k1 * dp[2]),
        acceleration=(k2 * dp[0], k2 * dp[1], k2 * dp[2]),
        yaw_rate=k1 * dyaw,
        yaw_accel=k2 * dyaw,
    )
    return ref, rates


def yaw_from_axis(n_world: np.ndarray) -> float:
    return math.atan2(float(n_world[1]), float(n_world[0]))
