"""Real-time factor of the standalone SITL physics (flightapp.sim.physics.World) at a 1 kHz step.

    .venv/bin/python tools/bench_sim.py [--seconds 10] [--runs 5]

Scenarios (commands held constant, so only World.step is timed):
- hover: the paper's aircraft (tests/conftest.py values) at z* of eq. 10, 2 m up, actuator commands
  at hover throttle through the VehiclePort (thrust model, motor lag, attitude loop), ground on;
- disturbed: the same plus wind and bar drag, seeded turbulence on all bodies, a gust on the bar,
  and repeated impulses that slacken and re-tension cable 1;
- ground: everything resting on the ground (contacts and friction active, cables slack).
Prints the median real-time factor and microseconds per step over --runs runs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from flightapp.core import model as M
from flightapp.core.params import SystemParams, VehicleParams
from flightapp.sim.interfaces import ActuatorCommand
from flightapp.sim.physics import (
    Body,
    Gust,
    Impulse,
    TurbulenceConfig,
    World,
    default_world_config,
    hover_state,
)

DT = 1e-3


def paper_system() -> SystemParams:
    m = 1.48
    J = 2 * 0.6 * 1.0**2 + (m - 1.2) * 2.0**2 / 12
    return SystemParams(
        m=m, J=J, vehicles=(VehicleParams(2.22, 1.45, 1.0), VehicleParams(3.53, 1.2, -1.0))
    )


def _hover_world(disturbed: bool) -> World:
    prm = paper_system()
    cfg = default_world_config(prm)
    if disturbed:
        from dataclasses import replace

        cfg = replace(
            cfg,
            turbulence=TurbulenceConfig(
                force_std_n={Body.BAR: 0.5, Body.VEHICLE1: 0.3, Body.VEHICLE2: 0.3}
            ),
            bar_drag=0.2,
            wind=(1.0, 0.5, 0.0),
        )
    w = World(cfg, hover_state(prm, (0.0, 0.0, 2.0)))
    u = M.equilibrium_input(prm)
    for i in (0, 1):
        thr = cfg.vehicles[i].thrust.throttle(float(u[3 * i + 2]))
        w.vehicle_port(i).command(ActuatorCommand(armed=True, attitude=np.eye(3), throttle=thr))
    if disturbed:
        w.schedule(Gust(t=1.0, duration=2.0, body=Body.BAR, force_n=(1.0, 0.5, 0.0), at_d=0.5))
        for k in range(20):
            w.schedule(Impulse(t=0.5 + 0.5 * k, body=Body.VEHICLE1, impulse_n_s=(0.0, 0.0, -0.5)))
    return w


def _ground_world() -> World:
    return World(default_world_config(paper_system()))


def bench(make: Callable[[], World], seconds: float, runs: int) -> tuple[float, float]:
    rtfs = []
    for _ in range(runs):
        w = make()
        n = round(seconds / DT)
        step = w.step
        t0 = time.perf_counter()
        for _ in range(n):
            step(DT)
        el = time.perf_counter() - t0
        rtfs.append(seconds / el)
    rtf = statistics.median(rtfs)
    return rtf, 1e6 * DT / rtf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    for name, make in (
        ("hover", lambda: _hover_world(False)),
        ("disturbed", lambda: _hover_world(True)),
        ("ground", _ground_world),
    ):
        rtf, us = bench(make, a.seconds, a.runs)
        print(f"{name:10s} real-time factor {rtf:7.1f}x   {us:6.2f} us/step (dt = 1 ms, median of {a.runs})")


if __name__ == "__main__":
    main()
