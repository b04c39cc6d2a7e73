"""A deterministic trajectory of the SITL physics, used to hold a refactor of World.step to the
numbers it had before (tests/sim/test_physics_fingerprint.py).

The scenario goes through every branch of the kernel: on the ground with slack cables (penalty
contact, Coulomb friction of the bar and the vehicles), lift-off by the paper's law on
ActuatorCommands (attitude loop eq. 7, yaw, motor lag, thrust limits), cables catching (position
projection, inelastic re-tensioning), taut flight with drag, wind, seeded turbulence and a gust with a
torque, an impulse that slackens a cable, the ideal-force input, and a landing.

Regenerate the stored numbers only on purpose (a physics change), with
    PYTHONPATH=$PWD python -m tests.sim.physics_fingerprint --write
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from flightapp.core import control as C
from flightapp.core.params import BarReference, ControllerConfig
from flightapp.frames import thrust_dir_yaw_to_rot
from flightapp.sim.interfaces import ActuatorCommand
from flightapp.sim.physics import (
    Body,
    Gust,
    Impulse,
    TurbulenceConfig,
    World,
    default_world_config,
)
from tests.conftest import paper_system
from tests.core.test_control import G1, G2, SATS

DATA = Path(__file__).parent / "data" / "physics_fingerprint.json"
H = 1.0


def _world() -> tuple[World, ControllerConfig]:
    prm = paper_system()
    base = default_world_config(prm)
    vehicles = tuple(
        dataclasses.replace(vc, drag=0.3 + 0.1 * i) for i, vc in enumerate(base.vehicles)
    )
    cfg = dataclasses.replace(
        base,
        vehicles=(vehicles[0], vehicles[1]),
        bar_drag=0.2,
        wind=(0.5, -0.3, 0.0),
        xi_ref_heights=(H + prm.l1, H + prm.l2),
        turbulence=TurbulenceConfig({Body.BAR: 0.3, Body.VEHICLE2: 0.2}, interval=0.05),
        seed=7,
    )
    w = World(
        cfg,
        yaw0=(0.1, -0.2),
        disturbances=[
            Gust(t=6.0, duration=0.5, body=Body.BAR, force_n=(2.0, -1.0, 0.5), at_d=0.3),
            Impulse(t=8.0, body=Body.VEHICLE1, impulse_n_s=(0.0, 0.0, -2.0)),
            Impulse(t=9.0, body=Body.BAR, impulse_n_s=(0.3, 0.2, 0.0), at_d=0.4),
        ],
    )
    ccfg = ControllerConfig(prm, (G1, G2), m_hat=prm.m, saturations=SATS)
    return w, ccfg


def _fly(
    w: World, ccfg: ControllerConfig, ref: BarReference, seconds: float, ideal: bool
) -> list[float]:
    """Fly `seconds`; return how many steps had a slack cable and the bar on the ground (the
    scenario's coverage, part of the fingerprint)."""
    slack = grounded = 0
    for k in range(round(seconds / 1e-3)):
        if k % 4 == 0:
            out = C.control_law(w.state_z(), ref, ccfg)
            for i in (0, 1):
                u = np.asarray(out.u(i), dtype=float)
                if ideal:
                    w.command_force(i, u)
                    continue
                f = float(np.linalg.norm(u))
                thr = w.cfg.vehicles[i].thrust.throttle(f)
                att = thrust_dir_yaw_to_rot(u / max(f, 1e-9), 0.3 * i)
                w.command(i, ActuatorCommand(True, att, thr))
        w.step()
        slack += not all(w.cable_taut())
        grounded += w.bar_on_ground()
    return [float(slack), float(grounded)]


def fingerprint() -> list[float]:
    """The final state and the step's side outputs after the scenario (plain floats)."""
    w, ccfg = _world()
    prm = w.cfg.params
    out: list[float] = []
    out += _fly(w, ccfg, BarReference((0, 0, H)), 7.0, ideal=False)  # lift-off, catch, gust
    out += [*w.tensions(), *map(float, w.cable_taut())]
    out += _fly(w, ccfg, BarReference((0, 0, H)), 3.0, ideal=True)  # impulses, slack, re-tension
    out += [*w.tensions(), *map(float, w.cable_taut())]
    w.set_xi_ref_heights(prm.l1 - 0.3, prm.l2 - 0.3)
    out += _fly(w, ccfg, BarReference((0, 0, -0.3)), 6.0, ideal=False)  # landing of the bar
    out += [*w.tensions(), *map(float, w.cable_taut())]
    out += [float(v) for v in w._x]
    for i in (0, 1):
        tr = w.vehicle_truth(i)
        out += [*map(float, tr.angular_rate_body), float(tr.on_ground)]
    out += [*w.contact_speeds(), float(w.bar_on_ground()), w.t]
    return out


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.sim.physics_fingerprint --write")
    DATA.write_text(json.dumps(fingerprint(), indent=0) + "\n")
    print(f"wrote {DATA}")
