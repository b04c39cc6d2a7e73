"""The fault-injection matrix: each case is a mission, the faults injected into the SITL world, and
the designed response. tests/sitl/test_faults.py flies every case; tools/dev faults writes the
measured table into docs/faults.md (tests/sitl/conftest.py renders it).

Fault times are on the plan's clock (5 s into the hover's 20 s hold) unless a case says otherwise.
"""

from __future__ import annotations

import platform
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import Enum
from pathlib import Path

from flightapp.runtime.events import EventKind, FlightSummary

# the hover mission with a 10 s hold: every fault lands inside it, completed cases end sooner
SHORT_PLAN = (
    "plan={steps: [{goto: {position: [0.0, 0.0, 1.0], yaw_deg: 0.0, duration: 10.0}}, land]}"
)
PYM = ("vehicles[0].link.backend=pymavlink",)  # both on pymavlink: lockstep (faster than real time)
BODIES = ("bar", "astec", "tarot")
SAFE_IMPACT_MPS = 1.0  # the bar may meet the ground no faster than this after a designed response


class Outcome(Enum):
    COMPLETED = "mission completed"  # rides through: the plan and the landing as planned
    REFUSED = "refused before arming"  # nothing armed
    LAND = "controlled landing"  # the app lowers the bar, then lands the vehicles
    AUTOLAND = "autopilots' LAND"  # the app hands both vehicles to their own landing
    FAILSAFE = "autopilots' failsafe"  # the app is gone; the autopilots' offboard-loss failsafe


@dataclass(frozen=True, slots=True)
class FaultCase:
    id: str
    fault: str  # what goes wrong, for the table
    overrides: tuple[str, ...]
    expected: Outcome
    # the bar may hit the ground hard: the fault itself drops it (a cable or a vehicle lost)
    impact_unbounded: str | None = None
    # when the fault begins, for the table: 'injected' (the world's record), 'armed' (a property
    # of the configuration: from the take-off), 'plan+5' (a disturbance 5 s into the plan)
    onset: str = "injected"
    detect_within_s: float = 1.0  # the first reaction after the onset, at the latest
    safe_within_s: float = 15.0  # onset -> everything at rest, disarmed on the ground
    mission: str = "hover.yaml"

    def faults_set(self) -> tuple[str, ...]:
        return (*PYM, SHORT_PLAN, *self.overrides)


def _faults(*items: str) -> str:
    return "sim={faults: [" + ", ".join(items) + "]}"


def _all_bodies(kind: str, at: float, extra: str = "") -> str:
    return _faults(*(f"{{kind: {kind}, target: {b}, at: {at}{extra}}}" for b in BODIES))


CASES: tuple[FaultCase, ...] = (
    FaultCase(
        "mocap_drop_bar_100ms",
        "mocap: bar not tracked for 100 ms",
        (_faults("{kind: mocap_drop, target: bar, at: 5.0, duration: 0.1}"),),
        Outcome.COMPLETED,
    ),
    FaultCase(
        "mocap_drop_all_100ms",
        "mocap: all bodies lost for 100 ms",
        (_all_bodies("mocap_drop", 5.0, ", duration: 0.1"),),
        Outcome.COMPLETED,
    ),
    FaultCase(
        "mocap_drop_vehicle",
        "mocap: one vehicle (tarot) lost for good",
        (_faults("{kind: mocap_drop, target: tarot, at: 5.0}"),),
        Outcome.AUTOLAND,
    ),
    FaultCase(
        "mocap_drop_all",
        "mocap: all bodies lost for good",
        (_all_bodies("mocap_drop", 5.0),),
        Outcome.AUTOLAND,
    ),
    FaultCase(
        "mocap_latency_spike",
        "mocap: +60 ms latency for 2 s",
        (_faults("{kind: mocap_latency, target: mocap, at: 5.0, duration: 2.0, delay: 0.06}"),),
        Outcome.COMPLETED,
    ),
    FaultCase(
        "mocap_jitter",
        "mocap: 10 ms arrival jitter (std) for 5 s",
        (_faults("{kind: mocap_jitter, target: mocap, at: 5.0, duration: 5.0, delay: 0.01}"),),
        Outcome.COMPLETED,
    ),
    FaultCase(
        "mocap_freeze_vehicle",
        "mocap: one vehicle's pose frozen (stuck tracker)",
        (_faults("{kind: mocap_freeze, target: astec, at: 5.0}"),),
        Outcome.AUTOLAND,
    ),
    FaultCase(
        "link_in_astec",
        "link: app -> astec lost (one way)",
        (_faults("{kind: drop_link, target: astec, at: 5.0, direction: in}"),),
        Outcome.AUTOLAND,
        detect_within_s=2.2,  # COM_OF_LOSS_T (1 s), then the next HEARTBEAT (1 Hz),
    ),
    FaultCase(
        "link_out_tarot",
        "link: tarot -> app lost (one way)",
        (_faults("{kind: drop_link, target: tarot, at: 5.0, direction: out}"),),
        Outcome.AUTOLAND,
        detect_within_s=1.6,  # link_lost_s,
    ),
    FaultCase(
        "link_both_astec",
        "link: astec lost both ways",
        (_faults("{kind: drop_link, target: astec, at: 5.0, direction: both}"),),
        Outcome.AUTOLAND,
        detect_within_s=1.6,
    ),
    FaultCase(
        "link_both_tarot_300ms",
        "link: tarot lost both ways for 300 ms",
        (_faults("{kind: drop_link, target: tarot, at: 5.0, direction: both, duration: 0.3}"),),
        Outcome.COMPLETED,
    ),
    FaultCase(
        "reboot_on_ground",
        "autopilot reboot (astec) before take-off",
        (_faults("{kind: reboot, target: astec, at: 2.0, clock: world, duration: 3.0}"),),
        Outcome.REFUSED,
        detect_within_s=5.0,
    ),
    FaultCase(
        "reboot_in_flight",
        "autopilot reboot (tarot) in flight",
        (_faults("{kind: reboot, target: tarot, at: 5.0, duration: 2.0}"),),
        Outcome.AUTOLAND,
        impact_unbounded="the rebooting vehicle's motors stop: it falls with its end of the bar",
    ),
    FaultCase(
        "arming_refused",
        "arming refused (tarot)",
        (_faults("{kind: refuse_arming, target: tarot, clock: world}"),),
        Outcome.REFUSED,
        detect_within_s=5.0,  # from the world's start: connect, preflight, arm,
    ),
    FaultCase(
        "offboard_rejected",
        "OFFBOARD rejected (astec)",
        (_faults("{kind: reject_offboard, target: astec, clock: world}"),),
        Outcome.REFUSED,
        detect_within_s=5.0,
    ),
    FaultCase(
        "pilot_takeover",
        "pilot takes over (astec) in flight",
        (_faults("{kind: pilot_takeover, target: astec, at: 5.0}"),),
        Outcome.AUTOLAND,
    ),
    FaultCase(
        "cable_break",
        "cable break (tarot) in flight",
        (_faults("{kind: cable_break, target: tarot, at: 5.0}"),),
        Outcome.AUTOLAND,
        impact_unbounded="the bar's free end falls on its own when the cable breaks",
    ),
    FaultCase(
        "m_hat_zero",
        "bar mass unknown to the feedforward (m_hat = 0)",
        ("m_hat=unknown",),
        Outcome.COMPLETED,
        onset="armed",
    ),
    FaultCase(
        "m_hat_double",
        "bar mass overestimated (m_hat = 2 m)",
        ("m_hat=2.96",),
        Outcome.COMPLETED,
        onset="armed",
    ),
    FaultCase(
        "overweight_bar",
        "bar 8 kg (configured 1.48 kg): beyond the thrust",
        ("sim={bar_mass_kg: 8.0}",),
        Outcome.LAND,
        onset="armed",
        detect_within_s=20.0,  # the plan's first pose not reached: position error, then thrust
        safe_within_s=50.0,
    ),
    FaultCase(
        "push_3x",
        "push: 6 N s on the tarot (3x the paper's 2 N s)",
        ("sim={disturbances: [{at: 5.0, body: tarot, impulse: [0.0, 6.0, 0.0]}]}",),
        Outcome.COMPLETED,
        onset="plan+5",
    ),
    FaultCase(
        "strong_gust",
        "gust: 12 N on the bar for 2 s (24 N s)",
        ("sim={disturbances: [{at: 5.0, body: bar, force: [0.0, 12.0, 0.0], duration: 2.0}]}",),
        Outcome.LAND,
        onset="plan+5",
        detect_within_s=1.5,
        safe_within_s=25.0,
    ),
)


@dataclass(frozen=True, slots=True)
class FaultRow:
    """One measured row of docs/faults.md."""

    case: str
    fault: str
    outcome: str
    detected_s: float | None  # after the injection
    safe_s: float | None  # injection -> everything at rest, disarmed on the ground
    bar_impact_mps: float
    first_reaction: str

    def cells(self) -> list[str]:
        def num(x: float | None, fmt: str) -> str:
            return "-" if x is None else format(x, fmt)

        return [
            f"`{self.case}`",
            self.fault,
            num(self.detected_s, ".2f"),
            num(self.safe_s, ".1f"),
            f"{self.bar_impact_mps:.2f}",
            self.outcome,
            self.first_reaction,
        ]


HEADER = (
    "case",
    "fault",
    "detected [s]",
    "safe state [s]",
    "bar impact [m/s]",
    "outcome",
    "first reaction",
)


def outcome_of(s: FlightSummary) -> Outcome:
    texts = [e.text for e in s.events]
    if s.completed:
        return Outcome.COMPLETED
    if "both vehicles armed" not in texts:
        return Outcome.REFUSED
    if "both autopilots commanded to LAND" in texts:
        return Outcome.AUTOLAND
    if any(t.startswith("supervisor LAND") for t in texts):
        return Outcome.LAND
    return Outcome.FAILSAFE


def measure(case: FaultCase, s: FlightSummary) -> FaultRow:
    """The row of the table, from the summary and the world's truth."""
    assert s.sim is not None
    t_fault = onset_time(case, s)
    reaction = next(
        (e for e in s.events if e.t >= t_fault and e.kind is EventKind.FAULT),
        None,
    )
    rest = s.sim.at_rest_since
    return FaultRow(
        case=case.id,
        fault=case.fault,
        outcome=outcome_of(s).value,
        detected_s=None if reaction is None else reaction.t - t_fault,
        safe_s=None if rest is None else max(0.0, rest - t_fault),
        bar_impact_mps=s.sim.max_touchdown_speed("bar", after=t_fault),
        first_reaction="-" if reaction is None else _short(reaction.text),
    )


def onset_time(case: FaultCase, s: FlightSummary) -> float:
    """When the case's fault began, on the flight's clock."""
    assert s.sim is not None
    if case.onset == "injected":
        return s.sim.faults[0][0] if s.sim.faults else 0.0
    if case.onset == "armed":
        return next((e.t for e in s.events if e.text == "both vehicles armed"), 0.0)
    plan = next((e.t for e in s.events if e.text.startswith("plan:")), 0.0)
    return plan + 5.0


def _short(text: str, n: int = 70) -> str:
    text = text.replace("|", "/")
    return text if len(text) <= n else text[: n - 1] + "…"


def render(rows: list[FaultRow]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines) + "\n"


BEGIN = "<!-- BEGIN fault table: written by tools/dev faults -->"
END = "<!-- END fault table -->"


def write_table(doc: Path, rows: list[FaultRow], passed: bool) -> None:
    """Replace the table between the markers of `doc` with the measured rows (in CASES order)."""
    order = {c.id: k for k, c in enumerate(CASES)}
    rows = sorted(rows, key=lambda r: order.get(r.case, len(order)))
    stamp = (
        f"Measured {datetime.now(UTC):%Y-%m-%d %H:%M} UTC on {platform.node() or 'this machine'} "
        f"(Python {platform.python_version()}); {len(rows)} cases; "
        f"{'all passed' if passed else 'SOME FAILED: see the test run'}."
    )
    text = doc.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(f"{head}{BEGIN}\n{stamp}\n\n{render(rows)}{END}{tail}")
