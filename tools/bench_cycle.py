"""Cost of one control cycle's pure part, on the paper's system in hover, stage by stage, as the
runtime calls it (flightapp/runtime/control.py, runtime/supervision.py):

- estimator: MocapEstimator.update (the gate, the filters) + estimate;
- step_setpoints: FlightController.step_setpoints (the law, xi, both setpoints: what the
  runtime needs before it sends);
- step_finish: FlightController.step_finish (tensions, cable lengths, errors: after the send);
- observe: runtime.supervision.observe (the Observations of the cycle's result) and
- supervisor: Supervisor.update (the rules table): what the runtime's per-cycle supervise does.

    .venv/bin/python tools/bench_cycle.py [--cycles N] [--runs R] [--baseline-src DIR] [--json OUT]

Prints the median and p99 per cycle over R runs (median of the runs' medians), the median of each
part, and allocations per cycle (a separate pass after the timed ones, with tracemalloc on and the
garbage collector off): `peak` is the cycle's transient high-water mark in bytes above what was
allocated before it, `kept` the memory blocks (sys.getallocatedblocks) the cycle's outputs hold
while the next cycle starts (what the runtime keeps as its latest result).

--baseline-src DIR: the same benchmark (this file) on the flightapp of the source tree DIR (e.g. a
worktree of an older commit), in the same run: each run is a subprocess with its tree first on
PYTHONPATH, alternating this tree / DIR (A/B/A/B) so that both see the same drift of a shared
machine's load; prints both and the ratio this / DIR per part. Compare ratios, not absolute
values, between versions on a shared, noisy machine.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import statistics
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from flightapp import frames
from flightapp.config import load_mission
from flightapp.config.limits import limits_from_mission
from flightapp.core.params import BarReference
from flightapp.flight.cycle import FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose
from flightapp.flight.profile import Phase
from flightapp.links.base import AutopilotStatus
from flightapp.mocap.receiver import MocapObservation
from flightapp.runtime.control import CycleResult
from flightapp.runtime.supervision import Geometry, observe
from flightapp.safety.supervisor import Supervisor

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper_experiment.yaml"
PARTS = ("estimator", "step_setpoints", "step_finish", "observe", "supervisor")
RATE_HZ = 250.0


class _Bench:
    """One flight's worth of pure parts, fed synthetic hover poses with 0.5 mm noise."""

    def __init__(self, seed: int) -> None:
        m = load_mission(MISSION)
        tms = m.thrust_models()
        self.ctrl = FlightController(
            m.controller_config(), (VehicleLimits(tms[0]), VehicleLimits(tms[1]))
        )
        self.est = MocapEstimator(RATE_HZ)
        self.supervisor = Supervisor(limits_from_mission(m).supervisor)
        self.geometry = Geometry(m.system_params(), ("vehicle 1", "vehicle 2"))
        self.cmd = MotionCommand(BarReference((0.4, -0.5, 0.4), math.pi / 2))
        self.rng = np.random.default_rng(seed)
        self.q_bar = frames.rot_to_quat(
            frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), math.pi / 2)
        )
        self.level = frames.rot_to_quat(np.eye(3))
        self.base = (
            np.array([0.4, -0.5, 0.4]),
            np.array([0.4, 0.5, 1.85]),
            np.array([0.4, -1.5, 1.6]),
        )
        # armed, in the attitude mode, heartbeats fresh (frame()): every rule is evaluated,
        # none fires
        self.status = AutopilotStatus()
        self.k = 0
        self.result: CycleResult | None = None

    def frame(self) -> tuple[float, MocapObservation]:
        t = self.k / RATE_HZ
        self.k += 1
        noise = self.rng.normal(0.0, 5e-4, size=(3, 3))
        poses = (
            Pose(self.base[0] + noise[0], self.q_bar),
            Pose(self.base[1] + noise[1], self.level),
            Pose(self.base[2] + noise[2], self.level),
        )
        # the links' status as the runtime reads it: a fresh snapshot, made off the cycle
        self.status = AutopilotStatus(
            connected=True,
            last_heartbeat=t,
            armed=True,
            in_attitude_mode=True,
            battery_remaining=90,
        )
        return t, MocapObservation(self.k, self.k, t, t, 0.0, poses[0], (poses[1], poses[2]))

    def cycle(self, t: float, obs: MocapObservation) -> tuple[float, ...]:
        """One cycle, timed: perf_counter at the start and after each part."""
        t0 = time.perf_counter()
        est = self.est
        est.update(t, obs.bar, obs.vehicles[0], obs.vehicles[1])
        e = est.estimate(t)
        t1 = time.perf_counter()
        sps = self.ctrl.step_setpoints(t, e, self.cmd)
        t2 = time.perf_counter()
        out = self.ctrl.step_finish()
        t3 = time.perf_counter()
        res = CycleResult(t, obs, e, Phase.PLAN, self.cmd, sps, 0.0, out, t)
        st = self.status
        o = observe(res, (st, st), (True, True), Phase.PLAN, True, (0.0, 0.0), self.geometry, t)
        assert o is not None
        t4 = time.perf_counter()
        self.supervisor.update(o)
        t5 = time.perf_counter()
        self.result = res
        return t0, t1, t2, t3, t4, t5


def measure(cycles: int, runs: int, alloc_cycles: int) -> dict[str, Any]:
    """`runs` timed runs of `cycles` cycles each (a fresh estimator, controller and supervisor
    each), then one allocation pass."""
    totals: list[float] = []
    p99s: list[float] = []
    parts: dict[str, list[float]] = {p: [] for p in PARTS}
    for r in range(runs):
        b = _Bench(r)
        times: list[float] = []
        split: dict[str, list[float]] = {p: [] for p in PARTS}
        for _ in range(cycles):
            t, obs = b.frame()
            stamps = b.cycle(t, obs)
            times.append(stamps[-1] - stamps[0])
            for j, p in enumerate(PARTS):
                split[p].append(stamps[j + 1] - stamps[j])
        times.sort()
        totals.append(times[len(times) // 2])
        p99s.append(times[int(0.99 * len(times))])
        for p in PARTS:
            parts[p].append(statistics.median(split[p]))
    # allocations: tracemalloc's peak above the cycle's start, and the blocks its result holds
    b = _Bench(runs)
    for _ in range(200):  # warm up: first-cycle initializations, caches
        b.cycle(*b.frame())
    gc.collect()
    gc.disable()
    tracemalloc.start()
    peaks: list[int] = []
    kept: list[int] = []
    try:
        for _ in range(alloc_cycles):
            t, obs = b.frame()  # the synthetic frame's own allocations are not the cycle's
            b.result = None
            blocks0 = sys.getallocatedblocks()
            cur0, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            b.cycle(t, obs)
            _, peak = tracemalloc.get_traced_memory()
            kept.append(sys.getallocatedblocks() - blocks0)
            peaks.append(peak - cur0)
    finally:
        tracemalloc.stop()
        gc.enable()
    import flightapp

    return {
        "flightapp": str(Path(flightapp.__file__).resolve().parent.parent),
        "runs": runs,
        "cycles": cycles,
        "total_us": [1e6 * x for x in totals],
        "p99_us": [1e6 * x for x in p99s],
        "parts_us": {p: [1e6 * x for x in v] for p, v in parts.items()},
        "alloc_peak_bytes": statistics.median(peaks),
        "alloc_kept_blocks": statistics.median(kept),
    }


def _print(m: dict[str, Any], label: str) -> None:
    print(
        f"{label}: cycle median {statistics.median(m['total_us']):.0f} us, p99 "
        f"{statistics.median(m['p99_us']):.0f} us  ({m['runs']} runs x {m['cycles']} cycles; "
        f"flightapp from {m['flightapp']})"
    )
    for p in PARTS:
        print(f"  {p:<16} median {statistics.median(m['parts_us'][p]):6.1f} us")
    print(
        f"  allocations per cycle: peak {m['alloc_peak_bytes']:.0f} B above the start, "
        f"{m['alloc_kept_blocks']:.0f} blocks kept by its result"
    )


def _worker(src: Path, args: argparse.Namespace) -> dict[str, Any]:
    """One run of this benchmark in a subprocess on the flightapp of `src`."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(src), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])]
    )
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--runs", "1"]
    cmd += ["--cycles", str(args.cycles), "--alloc-cycles", str(args.alloc_cycles)]
    out = subprocess.run(cmd, env=env, cwd=src, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"bench_cycle worker on {src} failed:\n{out.stderr}")
    res: dict[str, Any] = json.loads(out.stdout)
    if Path(res["flightapp"]) != src:
        raise SystemExit(f"the worker for {src} imported flightapp from {res['flightapp']}")
    return res


def _merge(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Several one-run results as one result of as many runs."""
    return {
        "flightapp": results[0]["flightapp"],
        "runs": len(results),
        "cycles": results[0]["cycles"],
        "total_us": [x for r in results for x in r["total_us"]],
        "p99_us": [x for r in results for x in r["p99_us"]],
        "parts_us": {p: [x for r in results for x in r["parts_us"][p]] for p in PARTS},
        "alloc_peak_bytes": statistics.median(r["alloc_peak_bytes"] for r in results),
        "alloc_kept_blocks": statistics.median(r["alloc_kept_blocks"] for r in results),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--alloc-cycles", type=int, default=500)
    ap.add_argument("--baseline-src", type=Path, default=None, metavar="DIR")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.cycles < 1 or a.runs < 1 or a.alloc_cycles < 1:
        ap.error("--cycles, --runs and --alloc-cycles must be at least 1")
    if a.worker:  # one side of a --baseline-src comparison: JSON on stdout
        print(json.dumps(measure(a.cycles, a.runs, a.alloc_cycles)))
        return 0
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}"
    )
    if a.baseline_src is None:
        m = measure(a.cycles, a.runs, a.alloc_cycles)
        _print(m, "this tree")
        report: dict[str, Any] = {"this": m}
    else:
        base = a.baseline_src.resolve()
        if not (base / "flightapp" / "flight" / "cycle.py").is_file():
            ap.error(f"--baseline-src {a.baseline_src}: no flightapp source tree there")
        sides = (ROOT, base)
        by_src: dict[Path, list[dict[str, Any]]] = {s: [] for s in sides}
        for r in range(a.runs):  # A/B/A/B: both sides see the same load drift
            for s in sides:
                by_src[s].append(_worker(s, a))
            print(f"  run {r + 1}/{a.runs} done", flush=True)
        new, old = _merge(by_src[ROOT]), _merge(by_src[base])
        _print(new, "this tree")
        _print(old, "baseline")
        med = statistics.median
        print("ratio this tree / baseline (median of the runs' medians; below 1: faster):")
        print(f"  cycle            {med(new['total_us']) / med(old['total_us']):.2f}")
        for p in PARTS:
            print(f"  {p:<16} {med(new['parts_us'][p]) / med(old['parts_us'][p]):.2f}")
        report = {"this": new, "baseline": old}
    if a.json is not None:
        a.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
