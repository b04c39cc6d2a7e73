"""Whether a refactor of the pure cycle changed its numbers: one deterministic stream of mocap
poses and motion commands (every kind the profile sends: plain, offsets with a load fraction and
an integral scale, vertical and full moving references, an integral preload, no integration)
through MocapEstimator + FlightController.step_setpoints / step_finish, every output float
printed exactly (repr).

    .venv/bin/python tools/cycle_outputs.py [--cycles N] --baseline-src DIR

With --baseline-src the same stream runs on DIR's flightapp too (a subprocess with DIR first on
PYTHONPATH) and each output field that differs is listed with its largest difference; exit 0
when every float is the same bit for bit, 1 otherwise. Without it the floats are printed.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from flightapp import frames
from flightapp.config import load_mission
from flightapp.core.control import ReferenceRates
from flightapp.core.params import BarReference
from flightapp.flight.cycle import ZERO3, FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose

ROOT = Path(__file__).resolve().parent.parent
SP_FIELDS = (
    "qw",
    "qx",
    "qy",
    "qz",
    "roll",
    "pitch",
    "yaw",
    "thrust",
    "thrust_n",
    "tilt",
    "tl",
    "ts",
)
FIELDS = (
    *(f"u{i}" for i in range(6)),
    "xi1", "xi2", "T1", "T2", "cable1", "cable2", "perr_x", "perr_y", "perr_z", "yaw_err",
    "verr1", "verr2",
    *(f"sp{s}_{n}" for s in (1, 2) for n in SP_FIELDS),
    "sat1", "sat2",
    *(f"bar_p{i}" for i in range(3)), *(f"bar_v{i}" for i in range(3)),
    *(f"n{i}" for i in range(3)), *(f"w{i}" for i in range(3)), *(f"R1_{i}" for i in range(9)),
)  # fmt: skip


def _command(k: int, ref: BarReference) -> MotionCommand:
    kind = (k // 300) % 5
    if kind == 1:
        off = (np.array([0.0, 0.0, -0.3]), np.array([0.0, 0.1, -0.2]))
        return MotionCommand(
            ref, off, (np.array([0.0, 0.0, 0.1]), ZERO3), load_fraction=0.3, integral_scale=0.5
        )
    if kind == 2:
        rates = ReferenceRates((0.0, 0.0, 0.1), (0.0, 0.0, 0.2))
        return MotionCommand(ref, reference_rates=rates, yaw_hold=(0.1, -0.2))
    if kind == 3:
        return MotionCommand(ref, integral_load=0.9 if k % 300 < 5 else None, load_fraction=0.7)
    if kind == 4:
        rates = ReferenceRates((0.1, 0.2, 0.1), (0.3, 0.0, 0.2), 0.1, 0.05)
        return MotionCommand(ref, integrate=False, reference_rates=rates)
    return MotionCommand(ref)


def outputs(cycles: int) -> list[list[float]]:
    m = load_mission(ROOT / "missions" / "paper_experiment.yaml")
    tms = m.thrust_models()
    ctrl = FlightController(m.controller_config(), (VehicleLimits(tms[0]), VehicleLimits(tms[1])))
    est = MocapEstimator(250.0)
    rng = np.random.default_rng(1)
    base = (np.array([0.4, -0.5, 0.4]), np.array([0.4, 0.5, 1.85]), np.array([0.4, -1.5, 1.6]))
    rows = []
    for k in range(cycles):
        t = k / 250.0
        noise = rng.normal(0.0, 2e-2, size=(3, 3))
        poses = []
        for j in range(3):
            r = np.array([0.05 * rng.normal(), 0.05 * rng.normal(), 1.0])
            q = frames.rot_to_quat(
                frames.thrust_dir_yaw_to_rot(r, math.pi / 2 + rng.normal(0, 0.2))
            )
            poses.append(Pose(base[j] + noise[j] + 1e-3 * k * np.array([0.1, 0.0, 0.2]), q))
        est.update(t, poses[0], poses[1], poses[2])
        e = est.estimate(t)
        ref = BarReference((0.4 + 0.1 * math.sin(k / 100), -0.5, 0.4), math.pi / 2)
        ctrl.step_setpoints(t, e, _command(k, ref))
        o = ctrl.step_finish()
        row = [*o.u_world.tolist(), *o.xi, *o.tensions.tolist(), *o.cable_length_measured]
        row += [*o.position_error.tolist(), o.yaw_error, *o.vehicle_errors]
        for sp in o.setpoints:
            row += [*sp.q_ned_frd.tolist(), sp.roll, sp.pitch, sp.yaw_ned, sp.thrust, sp.thrust_n]
            row += [sp.tilt, float(sp.tilt_limited), float(sp.thrust_saturated)]
        row += [float(f.any) for f in o.saturation]
        row += [*e.bar.position.tolist(), *e.bar.velocity.tolist(), *e.n.tolist()]
        row += [*e.omega.tolist(), *e.vehicles[0].rotation.ravel().tolist()]
        rows.append([float(x) for x in row])
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--baseline-src", type=Path, default=None, metavar="DIR")
    a = ap.parse_args(argv)
    rows = outputs(a.cycles)
    if a.baseline_src is None:
        for row in rows:
            print(" ".join(repr(x) for x in row))
        return 0
    src = a.baseline_src.resolve()
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]),
    }
    cmd = [sys.executable, str(Path(__file__).resolve()), "--cycles", str(a.cycles)]
    out = subprocess.run(cmd, env=env, cwd=src, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"cycle_outputs on {src} failed:\n{out.stderr}")
    old = [[float(x) for x in line.split()] for line in out.stdout.splitlines()]
    if len(old) != len(rows):
        raise SystemExit(f"{src}: {len(old)} cycles, this tree {len(rows)}")
    worst: dict[str, tuple[int, float]] = {}  # field -> (cycles differing, max |difference|)
    for new_row, old_row in zip(rows, old, strict=True):
        for name, x, y in zip(FIELDS, new_row, old_row, strict=True):
            if x.hex() != y.hex():
                n, d = worst.get(name, (0, 0.0))
                worst[name] = (n + 1, max(d, abs(x - y)))
    for name, (n, d) in worst.items():
        print(f"{name}: differs in {n} of {len(rows)} cycles, by up to {d:.3g}")
    print(
        f"{len(rows)} cycles x {len(FIELDS)} floats: {'SAME bit for bit' if not worst else 'DIFFERENT'}"
    )
    return 0 if not worst else 1


if __name__ == "__main__":
    sys.exit(main())
