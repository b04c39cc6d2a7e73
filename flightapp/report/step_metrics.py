"""Settling time and overshoot of the bar after each transition of a flown plan (from a flight log).

For a transition whose reference stops moving at t_end (its start + transition time) and whose next
change starts at t_next: the settling time is how long after t_end the bar takes to stay, until
t_next, within `band_m` of the reference position and `band_deg` of its heading (0 when it already
is at t_end); the overshoot is the largest excursion past the target after t_end, along the move
(position moves: the error's component along the move direction; turns: the heading error in the
turn's sense), 0 when the bar never passes the target. Pure: arrays in, numbers out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flightapp.config.loader import Mission

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Trace:
    plan_t: FloatArray  # [s]
    err_p: FloatArray  # (n, 3) bar position - reference, world ENU [m]
    err_yaw: FloatArray  # bar heading - reference [rad]


@dataclass(frozen=True, slots=True)
class Transition:
    label: str
    t_start: float  # [s] plan time
    duration: float  # [s] the min-jerk's transition time (0: a step)
    t_next: float  # [s] plan time of the next change (or the window's end)
    direction: tuple[float, float, float]  # unit move direction (world), zero for a pure turn
    turn_sign: float  # sign of the heading change (0 for a pure move)


@dataclass(frozen=True, slots=True)
class StepMetrics:
    label: str
    settling_s: float | None  # None: not settled before t_next
    overshoot_m: float
    overshoot_deg: float
    final_err_m: float  # at t_next
    final_err_deg: float


def read_trace(log: Path) -> Trace:
    """The plan's position and heading errors from a flight log's /control records."""
    from flightapp.log.flightlog import read_channel
    from flightapp.log.records import CONTROL

    t, p, y = [], [], []
    for _, d in read_channel(log, CONTROL):
        if d.plan_t is None or d.err is None or d.err.yaw is None:
            continue
        t.append(d.plan_t)
        p.append([math.nan if v is None else v for v in d.err.p])  # null (not finite) -> NaN
        y.append(d.err.yaw)
    return Trace(np.array(t), np.array(p).reshape(-1, 3), np.array(y))


def step_metrics(
    trace: Trace, tr: Transition, band_m: float = 0.02, band_deg: float = 1.0
) -> StepMetrics:
    t_end = tr.t_start + tr.duration
    w = (trace.plan_t >= t_end) & (trace.plan_t < tr.t_next)
    if not np.any(w):
        raise ValueError(f"{tr.label}: no samples between {t_end:g} s and {tr.t_next:g} s")
    t, ep, ey = trace.plan_t[w], trace.err_p[w], trace.err_yaw[w]
    dist = np.linalg.norm(ep, axis=1)
    deg = np.degrees(np.abs(ey))
    outside = (dist > band_m) | (deg > band_deg)
    if not outside.any():
        settle: float | None = 0.0
    elif outside[-1]:
        settle = None
    else:
        last = int(np.nonzero(outside)[0][-1])
        settle = float(t[last + 1] - t_end)
    d = np.asarray(tr.direction, dtype=float)
    over_m = float(max(0.0, float(np.max(ep @ d)))) if np.any(d) else 0.0
    over_deg = (
        float(max(0.0, math.degrees(float(np.max(tr.turn_sign * ey))))) if tr.turn_sign else 0.0
    )
    return StepMetrics(tr.label, settle, over_m, over_deg, float(dist[-1]), float(deg[-1]))


def transitions_of(mission: Mission) -> list[Transition]:
    """Every change of the reference after the first goto, and every sim push (a step of size 0 in
    the reference: the bar is knocked off it), each with the window up to the next change."""
    plan = mission.plan
    if plan is None:
        return []
    tl = plan.timeline()
    sim = mission.config.sim
    pushes = sorted(
        (float(d.at), tuple(float(v) for v in d.impulse), str(d.body))
        for d in sim.disturbances
        if d.impulse is not None
    )
    land = next((s.start for s in tl if s.kind == "land"), None)
    changes = [s for s in tl if s.kind == "goto"][1:]
    events = sorted([c.start for c in changes] + [p[0] for p in pushes])
    end = land if land is not None else (events[-1] + 30.0 if events else 0.0)

    def nxt(t: float) -> float:
        return min([e for e in events if e > t] + [end])

    out: list[Transition] = []
    prev = next(s for s in tl if s.kind == "goto")
    for c in changes:
        dp = np.subtract(c.target, prev.target)
        dn = float(np.linalg.norm(dp))
        dyaw = math.remainder(c.yaw_deg - prev.yaw_deg, 360.0)
        what = []
        if dn > 0:
            what.append(f"move {dn:g} m")
        if dyaw:
            what.append(f"turn {dyaw:+g} deg")
        out.append(
            Transition(
                f"{' + '.join(what) or 'hold'} at {c.start:g} s",
                c.start,
                c.transition_time,
                nxt(c.start),
                tuple(float(v) for v in (dp / dn if dn > 0 else np.zeros(3))),  # type: ignore[arg-type]
                float(np.sign(dyaw)),
            )
        )
        prev = c
    for at, imp, body in pushes:
        n = float(np.linalg.norm(imp))
        d = tuple(float(v) / n for v in imp) if n > 0 else (0.0, 0.0, 0.0)
        out.append(Transition(f"push on {body} at {at:g} s", at, 0.0, nxt(at), d, 0.0))  # type: ignore[arg-type]
    return sorted(out, key=lambda x: x.t_start)
