"""The flight's motion profile: from the bar on the ground to the plan and back to the ground.

Phases (all transitions logged by the runtime):

    TAKEOFF  vehicles climb from their ground spots to the taut points above the bar's attachments
             (cables slack on the way: the straight line stays inside the cable's reach), no bar load
    LIFT     the bar's weight is ramped into the feedforward (load_fraction 0 -> 1): tensions build
             while the bar still touches the ground. When the feedforward does not know the bar's
             mass (m_hat < m), LIFT then picks the bar up: the weight put on the integrators
             rises until the bar leaves the ground (seen by mocap), and ASCEND waits until the bar
             hangs still a little above its ground pose (or lands, if the bar never lifts)
    ASCEND   the bar reference moves (min-jerk) from its ground pose to the plan's first pose;
             integrators on
    PLAN     the plan's references, on the plan's clock
    LOWER    the bar reference moves down to the ground under its current x, y and heading
    RELEASE  load and integral terms ramp to zero: the bar rests on the ground, cables just taut
    DESCEND  each vehicle moves out and down to a landing spot beside its end of the bar
    LANDED   the runtime hands over to the autopilots' own landing and disarms

ASCEND and LOWER give the reference's velocity and acceleration with it (MotionCommand.
reference_rates, fed forward by core.control.control_law_tracking), PLAN its vertical part only;
a STEP has none, and a held reference stands still.

HOLD freezes the profile's clock (the reference stays where it is); `request_land` goes to the safe
way down from wherever the profile is. Pure: time and the estimate are arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from flightapp.core.control import ZERO_RATES, rot_z
from flightapp.core.params import BarReference, SystemParams
from flightapp.flight.cycle import ZERO3, MotionCommand
from flightapp.flight.estimator import StateEstimate
from flightapp.flight.trajectory import (
    ReferenceTrajectory,
    minjerk,
    minjerk_move,
    yaw_from_axis,
)
from flightapp.frames import wrap_pi

FloatArray = NDArray[np.floating]


class Phase(Enum):
    GROUND = "ground"
    TAKEOFF = "takeoff"
    LIFT = "lift"
    ASCEND = "ascend"
    PLAN = "plan"
    LOWER = "lower"
    RELEASE = "release"
    DESCEND = "descend"
    LANDED = "landed"


AIRBORNE_WITH_BAR = (Phase.ASCEND, Phase.PLAN, Phase.LOWER)


@dataclass(frozen=True, slots=True)
class ProfileTiming:
    climb_s: float = 6.0
    lift_s: float = 3.0
    ascend_speed: float = (
        0.25  # [m/s] peak speed of a min-jerk ascent / lowering (peak = 1.875 x mean)
    )
    min_transition_s: float = 4.0
    release_s: float = 3.0
    descend_s: float = 6.0
    landing_spread: float = 0.6  # [m] how far out beyond the bar's end each vehicle lands
    bar_ground_clearance: float = 0.0  # [m] bar centre height above its ground pose when "down"
    # picking up a bar of unknown mass (m_hat < m), after the load ramp:
    pickup_rate: float = 0.25  # integral load growth, fraction of the config's bar mass per second
    pickup_max: float = 1.5  # give up (land) when the load passes this x the config's bar mass
    pickup_clearance: float = 0.02  # [m] bar reference above its ground pose while picking up
    liftoff_rise: float = 0.01  # [m] the bar this far above its ground pose: it is lifted
    pickup_settle_s: float = 5.0  # longest wait after lift-off for the bar to hang still
    pickup_settle_tol: float = 0.01  # [m] and [m/s]: "still" at the pick-up reference
    # the load taken at lift-off is the one this long before the bar was seen up: the delay from
    # pulling to a visible rise (thrust response, estimator; ~0.4 s measured in SITL)
    pickup_backoff_s: float = 0.4


def _minjerk_rate(s: float, duration: float) -> float:
    if not 0.0 < s < 1.0 or duration <= 0.0:
        return 0.0
    return 30.0 * s * s * (1.0 - s) ** 2 / duration


class MotionProfile:
    def __init__(
        self,
        params: SystemParams,
        plan: ReferenceTrajectory,
        plan_end: float,
        timing: ProfileTiming,
        m_hat: float | None = None,
    ) -> None:
        """m_hat: the bar mass the feedforward expects (None: the config's, params.m); below
        params.m, LIFT picks the bar up by putting its weight on the integrators."""
        self.params = params
        self._pickup = m_hat is not None and m_hat < params.m * (1.0 - 1e-9)
        self._m_hat = params.m if m_hat is None else m_hat
        self._pickup_load: float | None = None  # integral load at lift-off [kg]
        self._liftoff_tau: float | None = None
        self.plan = plan
        self.plan_end = plan_end  # plan-clock time at which the plan is complete
        self.timing = timing
        self.phase = Phase.GROUND
        self._phase_t0 = 0.0  # profile-clock time the current phase started
        self._paused_at: float | None = None
        self._paused_total = 0.0
        self._ground_ref = BarReference()
        self._vehicle_ground: list[FloatArray] = [ZERO3, ZERO3]
        self._from_ref = BarReference()
        self._to_ref = BarReference()
        self._move_s = 0.0
        self._plan_t0 = 0.0
        self._last_ref = BarReference()
        self._land_requested = False
        self.transitions: list[tuple[float, Phase, str]] = []

    # -- clock ---------------------------------------------------------------------------
    def _tau(self, t: float) -> float:
        """Profile clock: wall (injected) time minus the time spent holding."""
        paused = self._paused_total + (t - self._paused_at if self._paused_at is not None else 0.0)
        return t - paused

    @property
    def holding(self) -> bool:
        return self._paused_at is not None

    def hold(self, t: float) -> None:
        if self._paused_at is None:
            self._paused_at = t

    def resume(self, t: float) -> None:
        if self._paused_at is not None:
            self._paused_total += t - self._paused_at
            self._paused_at = None

    def _enter(self, t: float, phase: Phase, why: str) -> None:
        self.phase = phase
        self._phase_t0 = self._tau(t)
        self.transitions.append((t, phase, why))

    # -- geometry ------------------------------------------------------------------------
    def _taut_points(self, ref: BarReference) -> list[FloatArray]:
        R = rot_z(ref.yaw)
        p = np.asarray(ref.position, dtype=float)
        return [
            p + R @ np.array([vp.d, 0.0, 0.0]) + np.array([0.0, 0.0, vp.cable_length])
            for vp in self.params.vehicles
        ]

    def ground_height(self, i: int) -> float:
        """Vehicle i's height when it stood on the ground before take-off [m] (its mocap origin)."""
        return float(self._vehicle_ground[i][2])

    def landing_spots(self) -> list[FloatArray]:
        """Beside each end of the bar on the ground, `landing_spread` further out along the bar."""
        ref = self._last_ref
        R = rot_z(ref.yaw)
        p = np.asarray(ref.position, dtype=float)
        spots = []
        for i, vp in enumerate(self.params.vehicles):
            out = math.copysign(abs(vp.d) + self.timing.landing_spread, vp.d)
            spot = p + R @ np.array([out, 0.0, 0.0])
            spot[2] = float(self._vehicle_ground[i][2])
            spots.append(spot)
        return spots

    def _move_duration(self, a: BarReference, b: BarReference) -> float:
        dist = float(np.linalg.norm(np.asarray(b.position) - np.asarray(a.position)))
        turn = abs(wrap_pi(b.yaw - a.yaw)) * max(abs(self.params.d1), abs(self.params.d2))
        return max(self.timing.min_transition_s, 1.875 * max(dist, turn) / self.timing.ascend_speed)

    # -- transitions ---------------------------------------------------------------------
    def begin_takeoff(self, t: float, est: StateEstimate) -> None:
        """Record where the bar and the vehicles rest, then climb."""
        if self.phase is not Phase.GROUND:
            raise RuntimeError(f"take-off from phase {self.phase.value}")
        p = est.bar.position.copy()
        p[2] += self.timing.bar_ground_clearance
        self._ground_ref = BarReference(
            (float(p[0]), float(p[1]), float(p[2])), yaw_from_axis(est.n)
        )
        self._last_ref = self._ground_ref
        self._vehicle_ground = [est.vehicles[i].position.copy() for i in (0, 1)]
        self._enter(t, Phase.TAKEOFF, "take-off: climbing to the taut points")

    def request_land(self, t: float, why: str = "land requested") -> None:
        self.resume(t)
        self._land_requested = True
        if self.phase in (Phase.ASCEND, Phase.PLAN):
            self._start_lower(t, why)
        elif self.phase is Phase.LIFT:
            self._enter(t, Phase.RELEASE, why)
        elif self.phase is Phase.TAKEOFF:
            self._enter(t, Phase.DESCEND, why)

    def _start_lower(self, t: float, why: str) -> None:
        a = self._last_ref
        g = self._ground_ref.position
        self._from_ref = a
        self._to_ref = BarReference((a.position[0], a.position[1], g[2]), a.yaw)
        self._move_s = self._move_duration(self._from_ref, self._to_ref)
        self._enter(t, Phase.LOWER, why)

    # -- the command of this cycle ---------------------------------------------------------
    def command(self, t: float, est: StateEstimate) -> MotionCommand:
        tau = self._tau(t)
        el = tau - self._phase_t0
        tm = self.timing
        ph = self.phase
        if ph is Phase.GROUND:
            return MotionCommand(
                self._ground_ref, load_fraction=0.0, integrate=False, integral_scale=0.0
            )
        if ph is Phase.TAKEOFF:
            s = minjerk(el / tm.climb_s)
            sd = _minjerk_rate(el / tm.climb_s, tm.climb_s)
            taut = self._taut_points(self._ground_ref)
            offs = tuple((self._vehicle_ground[i] - taut[i]) * (1.0 - s) for i in (0, 1))
            rates = tuple(-(self._vehicle_ground[i] - taut[i]) * sd for i in (0, 1))
            if el >= tm.climb_s and not self.holding:
                self._enter(t, Phase.LIFT, "cables taut: lifting the bar's weight")
            return MotionCommand(
                self._ground_ref, (offs[0], offs[1]), (rates[0], rates[1]), 0.0, False, 0.0
            )
        if ph is Phase.LIFT:
            f = min(1.0, el / tm.lift_s)
            if f >= 1.0 and self._pickup:
                return self._pick_up(t, tau, el - tm.lift_s, est)
            if f >= 1.0 and not self.holding:
                self._start_ascend(t, self._ground_ref, "bar weight carried: ascending")
            return MotionCommand(
                self._ground_ref, load_fraction=f, integrate=False, integral_scale=0.0
            )
        if ph in (Phase.ASCEND, Phase.LOWER):
            ref, move_rates = minjerk_move(self._from_ref, self._to_ref, el, self._move_s)
            self._last_ref = ref
            if el >= self._move_s and not self.holding:
                if ph is Phase.ASCEND:
                    self._plan_t0 = self._tau(t)
                    self._enter(t, Phase.PLAN, "at the plan's first pose: flying the plan")
                else:
                    self._enter(t, Phase.RELEASE, "bar on the ground: releasing the tension")
            # integrators off while lowering: the ground will carry the bar
            return MotionCommand(
                ref,
                integrate=ph is Phase.ASCEND,
                reference_rates=ZERO_RATES if self.holding else move_rates,
            )
        if ph is Phase.PLAN:
            tp = tau - self._plan_t0
            ref = self.plan.at(tp)
            self._last_ref = ref
            if tp >= self.plan_end and not self.holding:
                self._start_lower(t, "plan complete: lowering the bar")
            # the plan's vertical motion only: a horizontal move or a turn needs the cables to tilt
            # and the bar to swing, which the vehicles' references do not model; fed forward, the
            # paper experiment's 0.5 m move overshot by 11.5 cm (0 with the paper's law) and its
            # turn by 1.2 deg (0.25 deg), measured in lockstep SITL (docs/paper-corrections.md)
            plan_rates = ZERO_RATES if self.holding else self.plan.rates_at(tp).vertical()
            return MotionCommand(ref, reference_rates=plan_rates)
        if ph is Phase.RELEASE:
            f = max(0.0, 1.0 - el / tm.release_s)
            if f <= 0.0 and not self.holding:
                self._enter(t, Phase.DESCEND, "tension released: vehicles descending")
            return MotionCommand(self._last_ref, load_fraction=f, integrate=False, integral_scale=f)
        if ph is Phase.DESCEND:
            s = minjerk(el / tm.descend_s)
            sd = _minjerk_rate(el / tm.descend_s, tm.descend_s)
            taut = self._taut_points(self._last_ref)
            spots = self.landing_spots()
            offs = tuple((spots[i] - taut[i]) * s for i in (0, 1))
            rates = tuple((spots[i] - taut[i]) * sd for i in (0, 1))
            if el >= tm.descend_s and not self.holding:
                self._enter(t, Phase.LANDED, "vehicles at their landing spots")
            return MotionCommand(
                self._last_ref, (offs[0], offs[1]), (rates[0], rates[1]), 0.0, False, 0.0
            )
        # LANDED: keep pushing the vehicles onto their spots, no load
        taut = self._taut_points(self._last_ref)
        spots = self.landing_spots()
        offs = tuple(spots[i] - taut[i] + np.array([0.0, 0.0, -0.3]) for i in (0, 1))
        return MotionCommand(
            self._last_ref,
            (offs[0], offs[1]),
            load_fraction=0.0,
            integrate=False,
            integral_scale=0.0,
        )

    def _start_ascend(self, t: float, start: BarReference, why: str) -> None:
        plan_start = self.plan.at(0.0)
        self._from_ref, self._to_ref = start, plan_start
        self._move_s = self._move_duration(start, plan_start)
        self._enter(t, Phase.ASCEND, why)

    def _pick_up(self, t: float, tau: float, el: float, est: StateEstimate) -> MotionCommand:
        """LIFT for a bar the feedforward does not carry (m_hat < m).

        While the ground carries the bar the integrators cannot learn its weight (the vehicles
        hold their heights, eq. 8 integrates nothing), and starting the ascent then leaves the
        bar behind until they have (tens of cm). So the weight is put on the integrators here
        (MotionCommand.integral_load, eq. 15): it rises from m_hat at `pickup_rate` until the bar
        is seen `liftoff_rise` above its ground pose, and is set back to its value
        `pickup_backoff_s` earlier (the bar rises only that long after the load passes its
        weight: the rise would overshoot); then the integrators run, at a reference
        `pickup_clearance` above the ground pose, until the bar hangs still there (or
        `pickup_settle_s` passes), and ASCEND starts from that pose. If the load reaches
        `pickup_max` x the config's bar mass with the bar still down (caught, heavier than
        configured), the flight lands: the vehicles pull no harder.
        """
        tm = self.timing
        g = self._ground_ref
        ref = BarReference(
            (g.position[0], g.position[1], g.position[2] + tm.pickup_clearance), g.yaw
        )
        bar_z = float(est.bar.position[2])
        if self._liftoff_tau is None:
            load = self._m_hat + tm.pickup_rate * self.params.m * el
            if bar_z - g.position[2] + tm.bar_ground_clearance >= tm.liftoff_rise:
                load = max(self._m_hat, load - tm.pickup_rate * self.params.m * tm.pickup_backoff_s)
                self._liftoff_tau, self._pickup_load = tau, load
            elif load > tm.pickup_max * self.params.m:
                self._land_requested = True
                self._enter(
                    t,
                    Phase.RELEASE,
                    f"bar not lifted at {load:.2f} kg on the integrators "
                    f"({tm.pickup_max:g} x the config's {self.params.m:g} kg): landing",
                )
                load = tm.pickup_max * self.params.m
            return MotionCommand(ref, integrate=False, integral_load=load)
        still = (
            abs(bar_z - ref.position[2]) < tm.pickup_settle_tol
            and abs(float(est.bar.velocity[2])) < tm.pickup_settle_tol
        )
        if (still or tau - self._liftoff_tau >= tm.pickup_settle_s) and not self.holding:
            self._start_ascend(
                t,
                ref,
                f"bar weight carried (lifted off at {self._pickup_load:.2f} kg on the "
                "integrators): ascending",
            )
        return MotionCommand(ref)

    def plan_time(self, t: float) -> float | None:
        """Time on the plan's clock (holds excluded), None outside the plan."""
        if self.phase is not Phase.PLAN:
            return None
        return self._tau(t) - self._plan_t0

    @property
    def plan_done(self) -> bool:
        """The plan ran to its end (as opposed to a land request cutting it short)."""
        return any(why.startswith("plan complete") for _, _, why in self.transitions)

    def step_labels(self, plan_t: float | None) -> tuple[str, str]:
        """(the step in force, the next one), for the operator."""
        if plan_t is None:
            order = [p.value for p in Phase]
            k = order.index(self.phase.value)
            nxt = order[k + 1] if k + 1 < len(order) else ""
            return self.phase.value, nxt
        targets = self.plan.targets
        k = self.plan.segment_index(plan_t)
        cur = targets[k].label if k >= 0 else ""
        nxt = targets[k + 1].label if k + 1 < len(targets) else "land"
        return cur, nxt

    @property
    def reference(self) -> BarReference:
        return self._last_ref

    @property
    def land_requested(self) -> bool:
        return self._land_requested
