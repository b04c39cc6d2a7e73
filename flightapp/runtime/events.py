"""Flight events and the summary the runtime writes at the end (the `--summary` JSON)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the product does not import the simulator at run time
    from flightapp.links.base import LinkTraffic
    from flightapp.mocap.receiver import MocapSummary
    from flightapp.sim.truth import SimOutcome


class EventKind(Enum):
    PHASE = "phase"
    COMMAND = "command"  # operator command received
    LINK = "link"  # autopilot answers, refusals, mode changes
    CHECK = "check"  # preflight check results
    FAULT = "fault"  # something went wrong: detection
    SAFE = "safe"  # a safe state was reached
    INFO = "info"


@dataclass(frozen=True, slots=True)
class FlightEvent:
    t: float  # seconds since the flight started (injected clock)
    kind: EventKind
    text: str

    def as_json(self) -> dict[str, object]:
        return {"t": round(self.t, 4), "kind": self.kind.value, "text": self.text}


@dataclass(slots=True)
class TensionRange:
    lo: float = math.inf
    hi: float = -math.inf

    def add(self, value: float) -> None:
        self.lo = min(self.lo, value)
        self.hi = max(self.hi, value)


class LoopGaps:
    """The gaps between consecutive control cycles that sent setpoints during the plan (issue 14,
    section 4: a stalled event loop shows here first). Times on the flight's clock."""

    __slots__ = ("_gaps", "_last")
    CAP = 1_000_000  # ~1 h at 250 Hz; past it the figures describe the first CAP gaps

    def __init__(self) -> None:
        self._gaps: list[float] = []
        self._last: float | None = None

    def sent(self, t: float) -> None:
        if self._last is not None and len(self._gaps) < self.CAP:
            self._gaps.append(t - self._last)
        self._last = t

    def pause(self) -> None:
        """The plan stopped sending (held, left the plan): the next send starts a new run."""
        self._last = None

    def summary(self) -> LoopGapSummary | None:
        if not self._gaps:
            return None
        g = sorted(self._gaps)
        n = len(g)
        return LoopGapSummary(
            n=n,
            median_ms=1e3 * g[n // 2],
            p99_ms=1e3 * g[min(n - 1, int(0.99 * n))],
            max_ms=1e3 * g[-1],
            over_40ms=sum(1 for x in g if x > 0.040),
            over_100ms=sum(1 for x in g if x > 0.100),
        )


@dataclass(frozen=True, slots=True)
class LoopGapSummary:
    n: int
    median_ms: float
    p99_ms: float
    max_ms: float
    over_40ms: int
    over_100ms: int

    def as_json(self) -> dict[str, object]:
        return {
            "n": self.n,
            "median_ms": round(self.median_ms, 3),
            "p99_ms": round(self.p99_ms, 3),
            "max_ms": round(self.max_ms, 3),
            "over_40ms": self.over_40ms,
            "over_100ms": self.over_100ms,
        }


@dataclass(slots=True)
class FlightStats:
    """Accumulated over the flight for the summary."""

    sq_err_sum: float = 0.0
    n_err: int = 0
    final_pos_err: float | None = None
    final_yaw_err_deg: float | None = None
    tensions: tuple[TensionRange, TensionRange] = field(
        default_factory=lambda: (TensionRange(), TensionRange())
    )
    cycles: int = 0
    deadline_misses: int = 0
    plan_gaps: LoopGaps = field(default_factory=LoopGaps)

    def add_error(self, pos_err: float, yaw_err_deg: float) -> None:
        self.sq_err_sum += pos_err * pos_err
        self.n_err += 1
        self.final_pos_err = pos_err
        self.final_yaw_err_deg = yaw_err_deg

    @property
    def rms(self) -> float | None:
        return math.sqrt(self.sq_err_sum / self.n_err) if self.n_err else None


@dataclass(frozen=True, slots=True)
class BusyPollSummary:
    """What `fly --busy-poll` cost (runtime/polling.py): how often the loop polled rather than
    slept around the expected mocap frames (once per frame or more: anything else that comes in
    a window ends that poll, and the next select polls again) and the wall time spent polling, a
    core's time."""

    lead_s: float  # polling started this long before each frame was due
    polls: int
    polled_s: float
    share_of_flight: float  # polled_s / the flight's duration: the share of one core

    def as_json(self) -> dict[str, object]:
        return {
            "lead_s": self.lead_s,
            "polls": self.polls,
            "polled_s": round(self.polled_s, 3),
            "share_of_flight": round(self.share_of_flight, 4),
        }


@dataclass(frozen=True, slots=True)
class FlightEnd:
    """How the flight ended, measured after the control stopped commanding (runtime.monitor):
    from the mocap estimate, until both vehicles were disarmed and at rest or the monitor timed
    out. `bar_err_m` is the bar's distance from the last reference the controller held."""

    at_rest: bool
    t_end: float  # s since the start
    bar_p: tuple[float, float, float] | None  # world ENU [m]
    bar_err_m: float | None
    bar_touchdown_mps: float | None  # its downward speed at the touchdown (None: never airborne)

    def as_json(self) -> dict[str, object]:
        return {
            "at_rest": self.at_rest,
            "t_end": round(self.t_end, 3),
            "bar_p": self.bar_p,
            "bar_err_m": self.bar_err_m,
            "bar_touchdown_mps": self.bar_touchdown_mps,
        }


@dataclass(frozen=True, slots=True)
class FlightSummary:
    completed: bool
    aborted: bool
    abort_reason: str | None
    duration_s: float
    bar_pos_err_rms_m: float | None
    bar_pos_err_final_m: float | None
    bar_yaw_err_final_deg: float | None
    tension_min_N: dict[str, float | None]
    tension_max_N: dict[str, float | None]
    events: tuple[FlightEvent, ...]
    log: str | None
    sim: SimOutcome | None = None  # SITL only: the world's ground truth at the end
    mocap: MocapSummary | None = None  # the system, the adapter that received the frames, counts
    end: FlightEnd | None = None  # after the control stopped (None: nothing armed)
    links: tuple[LinkTraffic, ...] = ()  # what each vehicle's link carried (docs/links.md)
    plan_loop_gaps: LoopGapSummary | None = None  # the plan's control-cycle gaps (None: no plan flown)
    busy_poll: BusyPollSummary | None = None  # fly --busy-poll only

    def as_json(self) -> dict[str, object]:
        doc: dict[str, object] = {
            "completed": self.completed,
            "aborted": self.aborted,
            "abort_reason": self.abort_reason,
            "duration_s": round(self.duration_s, 3),
            "bar_pos_err_rms_m": self.bar_pos_err_rms_m,
            "bar_pos_err_final_m": self.bar_pos_err_final_m,
            "bar_yaw_err_final_deg": self.bar_yaw_err_final_deg,
            "tension_min_N": self.tension_min_N,
            "tension_max_N": self.tension_max_N,
            "events": [e.as_json() for e in self.events],
            "log": self.log,
        }
        if self.mocap is not None:
            doc["mocap"] = self.mocap.as_json()
        if self.end is not None:
            doc["end"] = self.end.as_json()
        if self.plan_loop_gaps is not None:
            doc["plan_loop_gaps"] = self.plan_loop_gaps.as_json()
        if self.links:
            doc["links"] = [lt.as_json() for lt in self.links]
        if self.busy_poll is not None:
            doc["busy_poll"] = self.busy_poll.as_json()
        if self.sim is not None:
            doc["sim"] = self.sim.as_json()
        return doc
