"""Fly missions in the SITL world from tests: in-process, real UDP and MAVLink, lockstep time."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightapp.config import load_mission
from flightapp.log.flightlog import read_channel
from flightapp.log.records import CONTROL
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.launch import LaunchOptions, run_flight
from flightapp.runtime.probe import NULL_PROBE, Probe

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def fly_sitl(
    mission: str,
    tmp_path: Path,
    overrides: list[str] | None = None,
    speed: float = math.inf,
    max_duration_s: float = 400.0,
    busy_poll_s: float | None = None,
    switch_interval_s: float | None = None,
    probe: Probe = NULL_PROBE,
) -> FlightSummary:
    m = load_mission(MISSIONS / mission, overrides or [])
    opts = LaunchOptions(
        sim=True,
        speed=speed,
        auto_ports=True,
        log_dir=tmp_path,
        runtime=RuntimeOptions(assume_yes=True, max_duration_s=max_duration_s),
        install_signal_handlers=False,
        busy_poll_s=busy_poll_s,
        switch_interval_s=switch_interval_s,
        probe=probe,
    )
    return run_flight(m, opts)


@dataclass(frozen=True, slots=True)
class PlanTrace:
    plan_t: np.ndarray
    pos_err: np.ndarray  # |bar - reference| [m]
    yaw_err_deg: np.ndarray
    xi: np.ndarray  # (n, 2)

    def window(self, t0: float, t1: float) -> np.ndarray:
        return (self.plan_t >= t0) & (self.plan_t < t1)


def plan_trace(log: str | None) -> PlanTrace:
    assert log is not None
    t, e, y, xi = [], [], [], []
    for _, d in read_channel(Path(log), CONTROL):
        if d.plan_t is None or d.err is None or d.err.yaw is None:
            continue
        t.append(d.plan_t)
        e.append(float(np.linalg.norm(np.asarray(d.err.p, dtype=float))))  # None (NaN) -> NaN
        y.append(math.degrees(d.err.yaw))
        xi.append(d.xi)
    return PlanTrace(np.array(t), np.array(e), np.array(y), np.array(xi))


@dataclass(frozen=True, slots=True)
class TrackingFigures:
    """How the bar follows the take-off and landing references (issue 13, section 5), from the
    /control records: errors are |bar - reference| as the controller saw them (err.p)."""

    ascend_max_m: float  # max tracking error while ASCEND
    lower_max_m: float  # max tracking error while LOWER
    overshoot_m: float  # max excursion of the bar past the first plan pose, along the ascent
    settle_s: float | None  # plan time after which |err| stays < 1 cm until the next target
    # (None: not settled within the first plan pose's window)

    def row(self) -> str:
        settle = "never" if self.settle_s is None else f"{self.settle_s:.2f} s"
        return (
            f"ascent {100 * self.ascend_max_m:6.2f} cm  lowering {100 * self.lower_max_m:6.2f} cm  "
            f"overshoot {100 * self.overshoot_m:6.2f} cm  within 1 cm after {settle}"
        )


def tracking_figures(log: str | None, band_m: float = 0.01) -> TrackingFigures:
    assert log is not None
    phase, plan_t, err, bar, ref = [], [], [], [], []
    for _, d in read_channel(Path(log), CONTROL):
        if d.err is None or d.ref is None:
            continue  # not flying under the law (idle setpoints)
        phase.append(d.phase.value)
        plan_t.append(d.plan_t)
        err.append(float(np.linalg.norm(np.asarray(d.err.p, dtype=float))))  # None (NaN) -> NaN
        bar.append(d.bar.p)
        ref.append((*d.ref.p, d.ref.yaw))
    ph = np.array(phase)
    e = np.array(err)
    b = np.array(bar)
    r = np.array(ref)
    asc = ph == "ascend"
    low = ph == "lower"
    plan = np.flatnonzero(ph == "plan")
    assert asc.any(), "the flight never ascended"
    assert plan.size, "the flight never reached the plan"
    first = r[plan[0]]
    # the first plan pose's window: PLAN records until the reference first moves off it
    moved = np.flatnonzero(np.abs(r[plan] - first).max(axis=1) > 1e-9)
    win = plan[: moved[0]] if moved.size else plan
    ia = np.flatnonzero(asc)
    u = first[:3] - r[ia[0], :3]
    u /= np.linalg.norm(u)
    span = np.r_[ia, win]
    overshoot = max(0.0, float(((b[span] - first[:3]) @ u).max()))
    out = np.flatnonzero(e[win] >= band_m)
    if not out.size:
        settle: float | None = 0.0
    elif out[-1] == win.size - 1:
        settle = None
    else:
        settle = float(plan_t[win[out[-1] + 1]])
    return TrackingFigures(
        ascend_max_m=float(e[asc].max()),
        lower_max_m=float(e[low].max()) if low.any() else math.nan,
        overshoot_m=overshoot,
        settle_s=settle,
    )
