"""Time of the robustness certificate's batched eigenvalues (`flightapp check --robust`).

    .venv/bin/python tools/bench_robust.py [-n 10000] [--runs 3] [MISSION.yaml]

Measures, in this process (imports and the mission load excluded): the margins of N random systems
of the box `mass=10% cable=0.05 bar_mass=10% bar_J=10% m_hat=0..m` (one batched linearization:
complex-step Jacobians and eigenvalues with numpy), the whole certificate (vertices + N samples +
local search + driving parameter), and one system through the one-at-a-time analysis for scale.
Target (issue 16): 10,000 samples in under 10 s on the lab's 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flightapp.config import load_mission  # noqa: E402
from flightapp.core.analysis import analyze  # noqa: E402
from flightapp.core.robust import certify, margins, parse_box  # noqa: E402

BOX = ["mass=10%", "cable=0.05", "bar_mass=10%", "bar_J=10%", "m_hat=0..m"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mission", nargs="?", default=str(ROOT / "missions" / "paper_experiment.yaml"))
    ap.add_argument("-n", "--samples", type=int, default=10_000)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    mission = load_mission(args.mission, [])
    params, gains, m_hat = mission.system_params(), mission.gains(), mission.m_hat()
    box = parse_box(BOX, params, m_hat, mission.vehicle_ids)
    lo = np.array([iv.lo for iv in box.intervals])
    hi = np.array([iv.hi for iv in box.intervals])
    X = lo + np.random.default_rng(0).random((args.samples, len(lo))) * (hi - lo)
    t_samples, t_cert = [], []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        m = margins(params, gains, m_hat, box, X)
        t_samples.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = certify(params, gains, m_hat, box, samples=args.samples)
        t_cert.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(20):
        analyze(params, gains, m_hat)
    one = (time.perf_counter() - t0) / 20
    print(f"mission {mission.name}, box {' '.join(BOX)}; {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{args.samples} samples, batched margins: median {statistics.median(t_samples):.2f} s "
          f"(min {min(t_samples):.2f}, max {max(t_samples):.2f}; {args.runs} runs) = "
          f"{1e6 * statistics.median(t_samples) / args.samples:.0f} us per system")
    print(f"whole certificate ({res.vertices} vertices + {res.samples} samples + "
          f"{res.search_evaluations} search points): median {statistics.median(t_cert):.2f} s "
          f"(min {min(t_cert):.2f}, max {max(t_cert):.2f})")
    print(f"one system through core.analysis.analyze: {1e3 * one:.1f} ms "
          f"(x{args.samples} = {one * args.samples:.0f} s)")
    print(f"worst margin of the samples {m.max():.3f} 1/s; certificate worst {res.worst_margin:.3f} 1/s, "
          f"driven by {res.driving_parameter}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
