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


def yaw_from_axis(n_world: np.ndarray) -> float:
    return math.atan2(float(n_world[1]), float(n_world[0]))
