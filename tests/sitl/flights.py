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

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def fly_sitl(
    mission: str,
    tmp_path: Path,
    overrides: list[str] | None = None,
    speed: float = math.inf,
    max_duration_s: float = 400.0,
) -> FlightSummary:
    m = load_mission(MISSIONS / mission, overrides or [])
    opts = LaunchOptions(
        sim=True,
        speed=speed,
        auto_ports=True,
        log_dir=tmp_path,
        runtime=RuntimeOptions(assume_yes=True, max_duration_s=max_duration_s),
        install_signal_handlers=False,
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
