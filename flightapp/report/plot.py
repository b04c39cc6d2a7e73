"""`flightapp plot LOG -o fig.png`: the panels of the paper's Fig. 5 from a flight log.

(a) bar position vs reference, (b) bar pitch and yaw (n = (cos th cos psi, cos th sin psi, sin th)),
(c), (d) each vehicle's position, (e), (f) each vehicle's control input u_i, (g) the integral terms
xi_i, and the estimated cable tensions (not in the paper's figure, but the first thing to look at).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flightapp.flight.profile import AIRBORNE_WITH_BAR, Phase
from flightapp.log.flightlog import read_log
from flightapp.log.records import V3, ControlRecord, EventRecord, F, FlightRecord, SummaryRecord

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(slots=True)
class FlightSeries:
    """The control cycles of a log as columns (None, a value not finite when written, as NaN)."""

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
            s.t.append(d.t)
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
    if len(ids) == 2:
        s.vehicle_ids = (ids[0], ids[1])
    if not s.t:
        raise ValueError(f"{path}: no control cycles in this log (was the flight armed?)")
    return s


def plot_flight(path: Path, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = load_series(path)
    t = s.arr("t") - s.t[0]
    fig, axes = plt.subplots(4, 2, figsize=(13, 13), sharex=True)
    ax = axes.ravel()
    bar, ref = s.arr("bar_p"), s.arr("ref_p")
    for k, lab in enumerate("xyz"):
        (line,) = ax[0].plot(t, bar[:, k], label=f"{lab}")
        ax[0].plot(t, ref[:, k], "--", color=line.get_color(), lw=0.8)
    ax[0].set_title("(a) bar position [m] (dashed: reference)")
    n = s.arr("n")
    pitch = np.degrees(np.arcsin(np.clip(n[:, 2], -1, 1)))
    yaw = np.degrees(np.unwrap(np.arctan2(n[:, 1], n[:, 0])))
    ax[1].plot(t, pitch, label="pitch theta")
    ax[1].plot(t, yaw, label="yaw psi")
    ax[1].plot(t, np.degrees(np.unwrap(s.arr("ref_yaw"))), "--", lw=0.8, label="yaw reference")
    ax[1].set_title("(b) bar attitude [deg]")
    for i in (0, 1):
        vp = np.asarray(s.veh_p[i], dtype=float)
        for k, lab in enumerate("xyz"):
            ax[2 + i].plot(t, vp[:, k], label=lab)
        ax[2 + i].set_title(f"({'cd'[i]}) {s.vehicle_ids[i]} position [m]")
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
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
    for a in axes[-1]:
        a.set_xlabel("time since take-off [s]")
    fig.suptitle(f"{path.name}", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
