"""Fly a mission in lockstep SITL with its shipped gains and with designed gains; settling table.

    .venv/bin/python tools/design_flights.py DESIGN.json [MISSION.yaml] [--set PATH=VALUE ...]

DESIGN.json is the output of `flightapp design MISSION --json` (its `after.base_gains` are flown).
Both flights use the pymavlink backend for both vehicles (lockstep virtual time: deterministic, as
fast as the host allows), the same mission and the same --set overrides. For every transition of the
plan and every push: settling time (to 2 cm and 1 deg, after the reference stops), overshoot past the
target along the move, and the error when the next change starts (flightapp.report.step_metrics).
Prints a Markdown table (docs/design.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flightapp.config import load_mission  # noqa: E402
from flightapp.config.schema import GAIN_NAMES  # noqa: E402
from flightapp.report.step_metrics import (  # noqa: E402
    StepMetrics,
    read_trace,
    step_metrics,
    transitions_of,
)

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]


def fly(mission_path: str, overrides: list[str], log_dir: Path) -> list[StepMetrics]:
    """`flightapp fly --sim --speed inf` (lockstep), then the metrics of its flight log."""
    over = [*BOTH_PYMAVLINK, *overrides]
    summary = log_dir / "summary.json"
    cmd = [sys.executable, "-m", "flightapp.cli", "fly", mission_path, "--sim", "--speed", "inf",
           "--yes", "--auto-ports", "--no-tui", "--log-dir", str(log_dir), "--summary", str(summary)]
    for o in over:
        cmd += ["--set", o]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"flight failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    log = json.loads(summary.read_text())["log"]
    trace = read_trace(Path(log))
    return [step_metrics(trace, tr) for tr in transitions_of(load_mission(mission_path, over))]


def gain_overrides(design_json: Path) -> list[str]:
    base = json.loads(design_json.read_text())["after"]["base_gains"]
    return [f"gains.base.{n}={base[n]!r}" for n in GAIN_NAMES]


def _s(x: float | None) -> str:
    return "not settled" if x is None else f"{x:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("design", type=Path)
    ap.add_argument("mission", nargs="?", default=str(ROOT / "missions" / "paper_experiment.yaml"))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        shipped = fly(args.mission, args.overrides, Path(tmp) / "shipped")
        designed = fly(args.mission, [*args.overrides, *gain_overrides(args.design)],
                       Path(tmp) / "designed")
    print("| after | settling [s] shipped / designed | overshoot [cm] shipped / designed | "
          "overshoot [deg] shipped / designed | error at next change [cm] shipped / designed |")
    print("|---|---|---|---|---|")
    for a, b in zip(shipped, designed, strict=True):
        print(f"| {a.label} | {_s(a.settling_s)} / {_s(b.settling_s)} | "
              f"{100 * a.overshoot_m:.1f} / {100 * b.overshoot_m:.1f} | "
              f"{a.overshoot_deg:.2f} / {b.overshoot_deg:.2f} | "
              f"{100 * a.final_err_m:.2f} / {100 * b.final_err_m:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
