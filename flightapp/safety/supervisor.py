"""The in-flight safety supervisor: pure, fed synthetic time, its transitions a table.

Every control cycle (and every watchdog tick) the runtime hands it `Observations`; it answers with
the response the *pair* must take. Two vehicles tied to one bar fail together, so every response is
chosen for both:

    OK -> WARN -> HOLD (hover, keep the bar) -> LAND (controlled: lower the bar, then the vehicles)
       -> AUTOLAND (both autopilots' own LAND, when the app can no longer control) -> (disarmed)

Responses only escalate; an operator resume clears HOLD once its cause is gone. Each rule has a
debounce (how long its condition must hold) and names its cause; the supervisor reports the time
of detection, and the runtime reports when the safe state was reached. KILL is never chosen here:
only the operator can kill.

The table (RULES) is the specification: docs/safety.md shows it, tests/safety/ walk it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

FLOOR_TOLERANCE_M = 0.1


class Response(IntEnum):
    OK = 0
    WARN = 1
    HOLD = 2
    LAND = 3
    AUTOLAND = 4


@dataclass(frozen=True, slots=True, kw_only=True)
class Limits:
    """The supervisor's thresholds. Those without a default are the mission's (its `safety:`
    section and its static tensions): flightapp.config.limits.limits_from_mission derives them, so
    that they have one default, the config's (docs/config.md). The others are the supervisor's own.
    """

    # from the mission
    mocap_lost_s: float  # the app can no longer control
    link_lost_s: float  # no HEARTBEAT
    tension_min_n: float  # below: a cable going slack
    tension_max_n: float  # above: overload
    geofence_min: tuple[float, float, float] | None
    geofence_max: tuple[float, float, float] | None
    max_bar_tilt_deg: float
    max_position_error_m: float
    land_position_error_m: float
    battery_land_pct: int
    # the supervisor's own
    mocap_warn_s: float = 0.06  # a body this old: the estimator is predicting
    loop_stall_s: float = 0.25  # no control cycle for this long
    loop_late_s: float = 0.05  # a late cycle (warning)
    tension_debounce_s: float = 0.3
    overload_land_s: float = 2.0  # overload that long: land
    cable_slack_frac: float = 0.08  # |q_i| < (1 - frac) l_i: slack (or an attachment came loose)
    cable_detached_m: float = 0.15  # |q_i| > l_i + this: the cable is gone
    cable_debounce_s: float = 0.3
    geofence_land_margin_m: float = 0.5  # this far outside: land
    max_swing_rate: float = 1.5  # bar angular rate [rad/s]
    excursion_debounce_s: float = 0.5
    saturation_warn_s: float = 2.0
    thrust_limit_land_s: float = 2.0  # a vehicle at its thrust limit this long: land
    hold_timeout_s: float = 60.0  # a HOLD no operator answers: land
    in_flight_height_m: float = 0.3  # a vehicle higher than this above its take-off spot is flying
    link_saturated_fraction: float = 0.1  # setpoints dropped at the link's queue bound: saturated
    link_saturated_s: float = 1.0


@dataclass(frozen=True, slots=True)
class VehicleObs:
    link_age_s: float  # since the last HEARTBEAT
    armed: bool
    in_attitude_mode: bool
    attitude_mode_seen: bool  # the attitude mode had been confirmed in this flight
    mocap_age_s: float
    cable_length_m: float  # measured |p_i - (p + d_i n)|
    cable_nominal_m: float
    tension_n: float | None  # estimated (paper's formula); None when the formula does not apply
    saturated: bool
    battery_pct: int | None
    position: tuple[float, float, float]
    height_m: float = (
        10.0  # above its take-off spot [m]: an autopilot may disarm a vehicle that landed
    )
    thrust_limited: bool = False  # its setpoint asks for more than its maximum thrust
    link_drop_fraction: float = 0.0  # recent setpoints dropped at the link's queue bound (share)


@dataclass(frozen=True, slots=True)
class Observations:
    t: float
    airborne: bool  # armed and past take-off: in-flight rules apply
    bar_loaded: bool  # cables taut and the bar carried (tension/geometry rules apply)
    bar_mocap_age_s: float
    bar_position: tuple[float, float, float]
    bar_tilt_deg: float
    bar_rate: float  # |w| [rad/s]
    position_error_m: float | None  # during the plan
    loop_gap_s: float  # since the last completed control cycle
    vehicles: tuple[VehicleObs, VehicleObs]
    ids: tuple[str, str] = ("vehicle 1", "vehicle 2")


Condition = Callable[[Observations, Limits], str | None]  # a cause text when the condition holds


@dataclass(frozen=True, slots=True)
class Rule:
    name: str
    response: Response
    debounce_s: Callable[[Limits], float]
    condition: Condition
    description: str


def _any_vehicle(o: Observations, pred: Callable[[VehicleObs], bool], what: str) -> str | None:
    # both vehicles judged, the names listed only when one is bad: this runs for a dozen rules
    # every control cycle, and nearly always finds nothing
    v1, v2 = o.vehicles
    bad1, bad2 = pred(v1), pred(v2)
    if not (bad1 or bad2):
        return None
    bad = [name for name, b in zip(o.ids, (bad1, bad2), strict=True) if b]
    return f"{', '.join(bad)}: {what}"


def _in_flight(pred: Callable[[VehicleObs, Limits], bool], what: str) -> Condition:
    """A per-vehicle condition that only counts while the pair is airborne."""
    return lambda o, lim: _any_vehicle(o, lambda v: pred(v, lim), what) if o.airborne else None


def _outside(
    p: tuple[float, float, float],
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    margin: float,
) -> bool:
    # the floor of the fence is the ground: a body resting on it (mocap noise a mm below) is inside
    floor = lo[2] - max(margin, FLOOR_TOLERANCE_M)
    return (
        p[2] < floor
        or p[2] > hi[2] + margin
        or p[0] < lo[0] - margin
        or p[0] > hi[0] + margin
        or p[1] < lo[1] - margin
        or p[1] > hi[1] + margin
    )


def _fence(margin_of: Callable[[Limits], float]) -> Condition:
    def cond(o: Observations, lim: Limits) -> str | None:
        lo, hi = lim.geofence_min, lim.geofence_max
        if not o.airborne or lo is None or hi is None:
            return None
        m = margin_of(lim)
        names = []
        if _outside(o.bar_position, lo, hi, m):
            names.append("bar")
        names += [o.ids[i] for i, v in enumerate(o.vehicles) if _outside(v.position, lo, hi, m)]
        return (
            f"outside the geofence{f' by > {m:g} m' if m > 0 else ''}: {', '.join(names)}"
            if names
            else None
        )

    return cond


def _mocap_older(limit_of: Callable[[Limits], float], what: str) -> Condition:
    """Any body's mocap (bar or a vehicle) older than a limit, in flight."""

    def cond(o: Observations, lim: Limits) -> str | None:
        if not o.airborne:
            return None
        limit = limit_of(lim)
        if o.bar_mocap_age_s > limit:
            return f"{what}: bar {o.bar_mocap_age_s * 1e3:.0f} ms old"
        return _any_vehicle(o, lambda v: v.mocap_age_s > limit, what)

    return cond


def _tension_above_limit(o: Observations, lim: Limits) -> str | None:
    """A cable carrying more than tension_max_n while the bar is carried (hold, then land)."""
    if not o.bar_loaded:
        return None
    return _any_vehicle(
        o,
        lambda v: v.tension_n is not None and v.tension_n > lim.tension_max_n,
        "cable tension above its limit",
    )


def _zero(_: Limits) -> float:
    return 0.0


RULES: tuple[Rule, ...] = (
    # -- the app can no longer control: both autopilots land ---------------------------------------
    Rule(
        "mocap_lost",
        Response.AUTOLAND,
        _zero,
        _mocap_older(lambda lim: lim.mocap_lost_s, "mocap lost"),
        "a body's mocap older than mocap_lost_s",
    ),
    Rule(
        "link_lost",
        Response.AUTOLAND,
        _zero,
        lambda o, lim: (
            _any_vehicle(o, lambda v: v.link_age_s > lim.link_lost_s, "link lost (no HEARTBEAT)")
            if o.airborne
            else None
        ),
        "a vehicle silent for link_lost_s",
    ),
    Rule(
        "link_saturated",
        Response.AUTOLAND,
        lambda lim: lim.link_saturated_s,
        _in_flight(
            lambda v, lim: v.link_drop_fraction > lim.link_saturated_fraction,
            "link saturated (setpoints dropped at its queue bound)",
        ),
        "a vehicle's link drops more than link_saturated_fraction of its setpoints (its outgoing "
        "queue full: the link cannot carry the control) for link_saturated_s",
    ),
    Rule(
        "left_attitude_mode",
        Response.AUTOLAND,
        _zero,
        lambda o, lim: (
            _any_vehicle(
                o,
                lambda v: (
                    v.attitude_mode_seen
                    and not v.in_attitude_mode
                    and v.link_age_s <= lim.link_lost_s
                ),
                "left the attitude mode (pilot takeover or autopilot failsafe)",
            )
            if o.airborne
            else None
        ),
        "an autopilot leaves OFFBOARD / GUIDED_NOGPS",
    ),
    Rule(
        "disarmed_in_flight",
        Response.AUTOLAND,
        _zero,
        lambda o, lim: (
            _any_vehicle(
                o,
                lambda v: (
                    not v.armed
                    and v.link_age_s <= lim.link_lost_s
                    and v.height_m > lim.in_flight_height_m
                ),
                "disarmed in flight",
            )
            if o.airborne
            else None
        ),
        "a vehicle reports disarmed while the pair flies",
    ),
    Rule(
        "loop_stalled",
        Response.AUTOLAND,
        _zero,
        lambda o, lim: (
            f"control loop stalled {o.loop_gap_s:.2f} s"
            if o.airborne and o.loop_gap_s > lim.loop_stall_s
            else None
        ),
        "no control cycle for loop_stall_s (the setpoints have stopped)",
    ),
    Rule(
        "cable_detached",
        Response.AUTOLAND,
        lambda lim: lim.cable_debounce_s,
        lambda o, lim: (
            _any_vehicle(
                o,
                lambda v: v.cable_length_m > v.cable_nominal_m + lim.cable_detached_m,
                "cable broken or detached",
            )
            if o.bar_loaded
            else None
        ),
        "a vehicle farther from its attachment than its cable reaches",
    ),
    # -- controlled landing ------------------------------------------------------------------------
    Rule(
        "geofence_far",
        Response.LAND,
        lambda lim: lim.excursion_debounce_s,
        _fence(lambda lim: lim.geofence_land_margin_m),
        "bar or a vehicle beyond the geofence by geofence_land_margin_m",
    ),
    Rule(
        "position_error_large",
        Response.LAND,
        lambda lim: lim.excursion_debounce_s,
        lambda o, lim: (
            f"bar {o.position_error_m:.2f} m from its reference"
            if o.position_error_m is not None and o.position_error_m > lim.land_position_error_m
            else None
        ),
        "bar position error above land_position_error_m",
    ),
    Rule(
        "overload",
        Response.LAND,
        lambda lim: lim.overload_land_s,
        _tension_above_limit,
        "tension above tension_max_n for overload_land_s",
    ),
    Rule(
        "cable_slack",
        Response.LAND,
        lambda lim: lim.cable_debounce_s,
        lambda o, lim: (
            _any_vehicle(
                o,
                lambda v: v.cable_length_m < (1.0 - lim.cable_slack_frac) * v.cable_nominal_m,
                "cable slack",
            )
            if o.bar_loaded
            else None
        ),
        "a vehicle closer to its attachment than its cable length (slack)",
    ),
    Rule(
        "thrust_limit",
        Response.LAND,
        lambda lim: lim.thrust_limit_land_s,
        _in_flight(lambda v, lim: v.thrust_limited, "at its thrust limit: cannot carry its share"),
        "a vehicle at its maximum thrust for thrust_limit_land_s (an overweight bar, a failing motor)",
    ),
    Rule(
        "battery_low",
        Response.LAND,
        lambda lim: 1.0,
        _in_flight(
            lambda v, lim: v.battery_pct is not None and v.battery_pct < lim.battery_land_pct,
            "battery low",
        ),
        "battery below battery_land_pct",
    ),
    # -- hold: hover, keep the bar, wait for the operator ------------------------------------------
    Rule(
        "geofence",
        Response.HOLD,
        lambda lim: lim.excursion_debounce_s,
        _fence(lambda lim: 0.0),
        "bar or a vehicle outside the geofence",
    ),
    Rule(
        "position_error",
        Response.HOLD,
        lambda lim: lim.excursion_debounce_s,
        lambda o, lim: (
            f"bar {o.position_error_m:.2f} m from its reference"
            if o.position_error_m is not None and o.position_error_m > lim.max_position_error_m
            else None
        ),
        "bar position error above max_position_error_m",
    ),
    Rule(
        "bar_tilt",
        Response.HOLD,
        lambda lim: lim.excursion_debounce_s,
        lambda o, lim: (
            f"bar tilted {o.bar_tilt_deg:.0f} deg"
            if o.bar_loaded and abs(o.bar_tilt_deg) > lim.max_bar_tilt_deg
            else None
        ),
        "bar tilt above max_bar_tilt_deg",
    ),
    Rule(
        "bar_swing",
        Response.HOLD,
        lambda lim: lim.excursion_debounce_s,
        lambda o, lim: (
            f"bar turning at {o.bar_rate:.2f} rad/s"
            if o.bar_loaded and o.bar_rate > lim.max_swing_rate
            else None
        ),
        "bar angular rate above max_swing_rate",
    ),
    Rule(
        "tension_high",
        Response.HOLD,
        lambda lim: lim.tension_debounce_s,
        _tension_above_limit,
        "tension above tension_max_n",
    ),
    # -- warnings ----------------------------------------------------------------------------------
    Rule(
        "tension_low",
        Response.WARN,
        lambda lim: lim.tension_debounce_s,
        lambda o, lim: (
            _any_vehicle(
                o,
                lambda v: v.tension_n is not None and v.tension_n < lim.tension_min_n,
                "cable tension below its limit",
            )
            if o.bar_loaded
            else None
        ),
        "tension below tension_min_n",
    ),
    Rule(
        "mocap_late",
        Response.WARN,
        _zero,
        _mocap_older(lambda lim: lim.mocap_warn_s, "mocap late"),
        "a body's mocap older than mocap_warn_s (the estimator predicts)",
    ),
    Rule(
        "loop_late",
        Response.WARN,
        _zero,
        lambda o, lim: (
            f"control cycle {o.loop_gap_s * 1e3:.0f} ms late"
            if o.airborne and o.loop_gap_s > lim.loop_late_s
            else None
        ),
        "control cycle later than loop_late_s",
    ),
    Rule(
        "saturated",
        Response.WARN,
        lambda lim: lim.saturation_warn_s,
        _in_flight(lambda v, lim: v.saturated, "saturated (eq. 14 / tilt / thrust)"),
        "a vehicle's law or setpoint saturated for saturation_warn_s",
    ),
)


_HOLD_TIMEOUT = Rule(
    "hold_timeout",
    Response.LAND,
    _zero,
    lambda o, lim: None,
    "a HOLD not answered by the operator for hold_timeout_s",
)


@dataclass(frozen=True, slots=True)
class Decision:
    response: Response  # the response in force (latched maximum)
    rule: str  # the rule that caused it ("" for OK)
    cause: str
    detected_at: float | None  # when that rule's condition was first seen (before debounce)
    new: bool  # this update escalated the response
    active: tuple[str, ...]  # every rule whose condition holds now (after debounce)


@dataclass(slots=True)
class Supervisor:
    limits: Limits
    rules: tuple[Rule, ...] = RULES
    _since: dict[str, float] = field(default_factory=dict)
    _latched: Response = Response.OK
    _latched_rule: str = ""
    _latched_cause: str = ""
    _latched_at: float | None = None
    history: list[Decision] = field(default_factory=list)
    _last: Decision | None = None  # the last update's answer

    def update(self, o: Observations) -> Decision:
        active: list[tuple[Rule, str, float]] = []
        lim, since, t = self.limits, self._since, o.t
        for rule in self.rules:
            cause = rule.condition(o, lim)
            if cause is None:
                if since:  # nearly always empty in a flight: no lookup per rule
                    since.pop(rule.name, None)
                continue
            t0 = since.setdefault(rule.name, t)
            if t - t0 >= rule.debounce_s(lim):
                active.append((rule, cause, t0))
        new = False
        if (
            self._latched == Response.HOLD
            and self._latched_at is not None
            and o.t - self._latched_at > self.limits.hold_timeout_s
        ):
            active.append(
                (
                    _HOLD_TIMEOUT,
                    f"held {self.limits.hold_timeout_s:g} s without the operator ({self._latched_cause})",
                    o.t,
                )
            )
        worst = max(active, key=lambda a: a[0].response, default=None)
        if worst is not None and worst[0].response > self._latched:
            self._latched, self._latched_rule, self._latched_cause, self._latched_at = (
                worst[0].response,
                worst[0].name,
                worst[1],
                worst[2],
            )
            new = True
        elif self._latched == Response.WARN and worst is None:
            # warnings are not latched: they clear when their cause clears
            self._latched, self._latched_rule, self._latched_cause, self._latched_at = (
                Response.OK,
                "",
                "",
                None,
            )
        names = tuple(r.name for r, _, _ in active)
        d = self._last
        if (
            new
            or d is None
            or d.new
            or d.active != names
            or d.response != self._latched
            or d.rule != self._latched_rule
            or d.cause != self._latched_cause
            or d.detected_at != self._latched_at
        ):  # else the same decision as the last update's (frozen): not built again each cycle
            d = Decision(
                self._latched,
                self._latched_rule,
                self._latched_cause,
                self._latched_at,
                new,
                names,
            )
            self._last = d
        if new:
            self.history.append(d)
        return d

    def operator_resume(self) -> bool:
        """The operator resumes after a HOLD: allowed once no HOLD-or-worse condition holds."""
        if self._latched != Response.HOLD:
            return False
        self._latched, self._latched_rule, self._latched_cause, self._latched_at = (
            Response.OK,
            "",
            "",
            None,
        )
        return True

    @property
    def response(self) -> Response:
        return self._latched


def table_rows(lim: Limits) -> list[tuple[str, str, str, str]]:
    """(rule, response, debounce, condition) for docs/safety.md (the debounces are the supervisor's
    own limits, the same whatever the mission)."""
    return [
        (
            r.name,
            r.response.name,
            f"{r.debounce_s(lim):g} s" if r.debounce_s(lim) else "-",
            r.description,
        )
        for r in sorted((*RULES, _HOLD_TIMEOUT), key=lambda r: -r.response)
    ]
