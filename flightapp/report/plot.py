"""`flightapp plot LOG -o fig.png`: the panels of the paper's Fig. 5 from a flight log.

(a) bar position vs reference, (b) bar pitch and yaw (n = (cos th cos psi, cos th sin psi, sin th)),
(c), (d) each vehicle's position, (e), (f) each vehicle's control input u_i, (g) the integral terms
xi_i, and the estimated cable tensions (not in the paper's figure, but the first thing to look at).

The time axis is the flight's time T+ (the records' log time: seconds since the flight started), the
clock of the events and of the dashboard. Each panel is shaded by phase (the /control records'
phase, then the /monitor records' sequencer state: the autopilots' LAND after an abort or the
hand-over), and the operator's commands, aborts, hand-overs and safe states are marked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flightapp.flight.profile import AIRBORNE_WITH_BAR, Phase
from flightapp.log.flightlog import read_log
from flightapp.log.records import (
    V3,
    ControlRecord,
    EventRecord,
    F,
    FlightRecord,
    MonitorRecord,
    SummaryRecord,
)

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(slots=True)
class FlightSeries:
    """The control cycles of a log as columns (None, a value not finite when written, as NaN),
    and the frames monitored after the control stopped (`m_*`). Times: T+ [s] (log time)."""

    t: list[float] = field(default_factory=list)
    phase: list[Phase] = field(default_factory=list)
    bar_p: list[V3] = field(default_factory=list)
    ref_p: list[V3] = field(default_factory=list)
    ref_yaw: list[F] = field(default_factory=list)
    n: list[V3] = field(default_factory=list)
    veh_p: tuple[list[V3], list[V3]] = field(default_factory=lambda: ([], []))
    u: list[tuple[F, ...]] = field(default_factory=list)
    xi: list[tuple[F, F]] = field(default_factory=list)
    tensions: list[tuple[F, F]] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    m_t: list[float] = field(default_factory=list)
    m_state: list[str] = field(default_factory=list)
    m_bar_p: list[V3] = field(default_factory=list)
    m_veh_p: tuple[list[V3], list[V3]] = field(default_factory=lambda: ([], []))
    vehicle_ids: tuple[str, str] = ("vehicle 1", "vehicle 2")

    def arr(self, name: str) -> NDArray[np.floating]:
        return np.asarray(getattr(self, name), dtype=float)  # None -> NaN


def load_series(path: Path) -> FlightSeries:
    s = FlightSeries()
    ids: tuple[str, ...] = ()
    for rec in read_log(path):
        d = rec.data
        if isinstance(d, EventRecord):
            s.events.append(d)
        elif isinstance(d, FlightRecord) or (isinstance(d, SummaryRecord) and not ids):
            ids = d.vehicle_ids
        elif isinstance(d, ControlRecord):
            if d.u is None or d.xi is None or d.tensions is None:
                continue  # on the ground: no control law ran
            s.t.append(rec.t)
            s.phase.append(d.phase)
            s.bar_p.append(d.bar.p)
            s.n.append(d.bar.n)
            s.ref_p.append(_NAN3 if d.ref is None else d.ref.p)
            s.ref_yaw.append(math.nan if d.ref is None else d.ref.yaw)
            for i in (0, 1):
                s.veh_p[i].append(d.vehicles[i].p)
            s.u.append(d.u)
            s.xi.append(d.xi)
            s.tensions.append(d.tensions)
        elif isinstance(d, MonitorRecord):
            s.m_t.append(rec.t)
            s.m_state.append(d.state)
            s.m_bar_p.append(d.bar.p)
            for i in (0, 1):
                s.m_veh_p[i].append(d.vehicles[i].p)
    if len(ids) == 2:
        s.vehicle_ids = (ids[0], ids[1])
    if not s.t:
        raise ValueError(f"{path}: no control cycles in this log (was the flight armed?)")
    return s


def phase_spans(s: FlightSeries) -> list[tuple[float, float, str]]:
    """(start, end, name) on T+: the control's phases, then the monitored states after it."""
    spans: list[tuple[float, float, str]] = []
    for times, names in ((s.t, [p.value for p in s.phase]), (s.m_t, s.m_state)):
        for t, name in zip(times, names, strict=True):
            if spans and spans[-1][2] == name and spans[-1][1] <= t:
                spans[-1] = (spans[-1][0], t, name)
            else:
                spans.append((t, t, name))
    return spans


# what is marked on the time axis: the operator's commands, aborts and the other faults, the
# hand-over to the autopilots and the safe states (the phases are the shading)
_MARKED = {"command": "tab:blue", "fault": "tab:red", "safe": "tab:green"}


def event_marks(s: FlightSeries) -> list[tuple[float, str, str]]:
    """(T+, label, colour) of the events marked on the time axis."""
    marks = []
    for e in s.events:
        colour = _MARKED.get(e.kind.value)
        if e.kind.value == "phase" and "handing over" in e.text:
            colour = "tab:purple"
        if colour is not None:
            marks.append((e.t, e.text if len(e.text) <= 40 else e.text[:39] + "…", colour))
    return marks


def plot_flight(path: Path, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = load_series(path)
    t = s.arr("t")
    mt = np.asarray(s.m_t, dtype=float)
    fig, axes = plt.subplots(4, 2, figsize=(14, 14), sharex=True)
    ax = axes.ravel()
    bar, ref = s.arr("bar_p"), s.arr("ref_p")
    m_bar = np.asarray(s.m_bar_p, dtype=float).reshape(-1, 3)
    for k, lab in enumerate("xyz"):
        (line,) = ax[0].plot(t, bar[:, k], label=f"{lab}")
        ax[0].plot(t, ref[:, k], "--", color=line.get_color(), lw=0.8)
        ax[0].plot(mt, m_bar[:, k], ":", color=line.get_color())
    ax[0].set_title("(a) bar position [m] (dashed: reference; dotted: after the control stopped)")
    n = s.arr("n")
    pitch = np.degrees(np.arcsin(np.clip(n[:, 2], -1, 1)))
    yaw = np.degrees(np.unwrap(np.arctan2(n[:, 1], n[:, 0])))
    ax[1].plot(t, pitch, label="pitch theta")
    ax[1].plot(t, yaw, label="yaw psi")
    ax[1].plot(t, np.degrees(np.unwrap(s.arr("ref_yaw"))), "--", lw=0.8, label="yaw reference")
    ax[1].set_title("(b) bar attitude [deg]")
    for i in (0, 1):
        vp = np.asarray(s.veh_p[i], dtype=float)
        m_vp = np.asarray(s.m_veh_p[i], dtype=float).reshape(-1, 3)
        for k, lab in enumerate("xyz"):
            (line,) = ax[2 + i].plot(t, vp[:, k], label=lab)
            ax[2 + i].plot(mt, m_vp[:, k], ":", color=line.get_color())
        ax[2 + i].set_title(f"({'cd'[i]}) {s.vehicle_ids[i]} position [m] (dotted: after)")
    u = s.arr("u")
    for i in (0, 1):
        for k, lab in enumerate("xyz"):
            ax[4 + i].plot(t, u[:, 3 * i + k], label=f"u{i + 1},{lab}")
        ax[4 + i].set_title(f"({'ef'[i]}) {s.vehicle_ids[i]} control input u{i + 1} [N]")
    xi = s.arr("xi")
    for i in (0, 1):
        ax[6].plot(t, xi[:, i], label=f"xi{i + 1} ({s.vehicle_ids[i]})")
    ax[6].set_title("(g) integral terms xi [m s]")
    T = s.arr("tensions")
    airborne = np.array([p in AIRBORNE_WITH_BAR for p in s.phase])
    for i in (0, 1):
        ax[7].plot(t, np.where(airborne, T[:, i], np.nan), label=f"T{i + 1} ({s.vehicle_ids[i]})")
    ax[7].set_title("estimated cable tensions [N] (bar airborne)")
    spans = phase_spans(s)
    marks = event_marks(s)
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper left", fontsize=8)
        for j, (t0, t1, _name) in enumerate(spans):
            a.axvspan(t0, t1, color="0.5" if j % 2 else "0.8", alpha=0.15, lw=0)
        for tm, _label, colour in marks:
            a.axvline(tm, color=colour, lw=0.8, alpha=0.8)
    for a in axes[0]:  # the names once, on the top row, between the panel and its title
        a.set_title(a.get_title(), pad=14)
        tr = a.get_xaxis_transform()
        for t0, t1, name in spans:
            a.text((t0 + t1) / 2, 1.01, name, transform=tr, ha="center", va="bottom", fontsize=7)
    for j, (tm, label, colour) in enumerate(marks):  # the events once, on the bottom row
        for a in axes[-1]:
            a.text(
                tm, 0.02 + 0.12 * (j % 6), label, transform=a.get_xaxis_transform(),
                rotation=0, fontsize=6, color=colour, ha="left", va="bottom",
            )  # fmt: skip
    for a in axes[-1]:
        a.set_xlabel("flight time T+ [s] (the events' and the dashboard's clock)")
    fig.suptitle(f"{path.name}", fontsize=10, y=0.995)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
