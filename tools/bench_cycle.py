"""Cost of one control cycle's pure part (estimator update + estimate + FlightController.step,
which includes the law, xi, tensions and both setpoints), on the paper's system in hover; and its
parts: the estimator and FlightController.step_setpoints (what the runtime needs before it sends
the setpoints) and step_finish (tensions, errors: after the send).

    .venv/bin/python tools/bench_cycle.py [--cycles N] [--runs R]

Prints the median and p99 per cycle over R runs (median of the runs' medians). Compare ratios
between versions on the same machine; the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from flightapp import frames
from flightapp.config import load_mission
from flightapp.core.params import BarReference
from flightapp.flight.cycle import FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    m = load_mission("missions/paper_experiment.yaml")
    cfg = m.controller_config()
    tms = m.thrust_models()
    ctrl = FlightController(cfg, (VehicleLimits(tms[0]), VehicleLimits(tms[1])))
    ref = BarReference((0.4, -0.5, 0.4), math.pi / 2)
    cmd = MotionCommand(ref)
    rng = np.random.default_rng(0)
    q_bar = frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), math.pi / 2))
    level = frames.rot_to_quat(np.eye(3))
    base = [np.array([0.4, -0.5, 0.4]), np.array([0.4, 0.5, 1.85]), np.array([0.4, -1.5, 1.6])]
    parts = (
        "estimator (update + estimate)",
        "step_setpoints (law, setpoints)",
        "step_finish (tensions, errors)",
    )
    medians, p99s = [], []
    part_medians: dict[str, list[float]] = {p: [] for p in parts}
    two_phase = hasattr(ctrl, "step_setpoints")
    for _ in range(a.runs):
        est = MocapEstimator(250.0)
        times = []
        split: dict[str, list[float]] = {p: [] for p in parts}
        for k in range(a.cycles):
            t = k / 250.0
            noise = rng.normal(0.0, 5e-4, size=(3, 3))
            poses = (
                Pose(base[0] + noise[0], q_bar),
                Pose(base[1] + noise[1], level),
                Pose(base[2] + noise[2], level),
            )
            t0 = time.perf_counter()
            est.update(t, *poses)
            e = est.estimate(t)
            t1 = time.perf_counter()
            if two_phase:
                ctrl.step_setpoints(t, e, cmd)
                t2 = time.perf_counter()
                ctrl.step_finish()
            else:
                ctrl.step(t, e, cmd)
                t2 = time.perf_counter()
            t3 = time.perf_counter()
            times.append(t3 - t0)
            for p, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2), strict=True):
                split[p].append(dt)
        times.sort()
        medians.append(times[len(times) // 2])
        p99s.append(times[int(0.99 * len(times))])
        for p in parts:
            part_medians[p].append(statistics.median(split[p]))
    print(
        f"cycle (estimator + law + tensions + setpoints): median {1e6 * statistics.median(medians):.0f} us, "
        f"p99 {1e6 * statistics.median(p99s):.0f} us  ({a.runs} runs x {a.cycles} cycles)"
    )
    if two_phase:  # what the runtime needs before it sends, and what it does after
        for p in parts:
            print(f"  {p:<34} median {1e6 * statistics.median(part_medians[p]):5.0f} us")


if __name__ == "__main__":
    main()
