"""Behaviour before and after a change, measured in one run: the same lockstep SITL flights flown from
two source trees, their event sequences and final errors compared.

    .venv/bin/python tools/compare_behaviour.py --before /path/to/old/checkout [--after .]

Each flight is `flightapp fly MISSION --sim --speed K --yes --no-tui` in a subprocess whose
PYTHONPATH puts the tree under test first, with both vehicles on pymavlink (lockstep time needs it).
Lockstep time makes a flight repeatable, so a pure refactor gives the same events at the same
times; a change of floating-point order may move the last digits of the errors. Prints one table per
mission and a verdict line: SAME (events and outcome identical, errors within --tol), or DIFFERENT
with the first difference. Exit 0 when every mission is SAME, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BOTH_PYMAVLINK = ("vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink")
DEFAULT_MISSIONS = ("paper_experiment.yaml", "hover.yaml")


@dataclass(frozen=True, slots=True)
class Flight:
    tree: Path
    exit_code: int
    summary: dict[str, object]
    wall_s: float

    def events(self) -> list[tuple[float, str, str]]:
        evs = self.summary.get("events", [])
        assert isinstance(evs, list)
        return [(float(e["t"]), str(e["kind"]), str(e["text"])) for e in evs]

    def number(self, key: str) -> float | None:
        v = self.summary.get(key)
        return float(v) if isinstance(v, int | float) else None


def fly(tree: Path, mission: str, speed: float, extra: list[str]) -> Flight:
    import time

    with tempfile.TemporaryDirectory(prefix="compare-") as tmp:
        summary = Path(tmp) / "summary.json"
        sets = [a for s in (*BOTH_PYMAVLINK, *extra) for a in ("--set", s)]
        cmd = [
            sys.executable,
            "-m",
            "flightapp.cli",
            "fly",
            str(tree / "missions" / mission),
            "--sim",
            "--speed",
            f"{speed:g}",
            "--yes",
            "--no-tui",
            "--auto-ports",
            "--log-dir",
            tmp,
            "--summary",
            str(summary),
            *sets,
        ]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        t0 = time.monotonic()
        proc = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, timeout=1800)
        wall = time.monotonic() - t0
        if not summary.exists():
            sys.stderr.write(proc.stdout[-2000:] + proc.stderr[-4000:])
            raise SystemExit(f"{tree}: {mission} wrote no summary (exit {proc.returncode})")
        doc = json.loads(summary.read_text())
    return Flight(tree, proc.returncode, doc, wall)


def compare(before: Flight, after: Flight, tol_m: float) -> tuple[bool, list[str]]:
    lines: list[str] = []
    same = True
    eb, ea = before.events(), after.events()
    seq_b = [(k, t) for _, k, t in eb]
    seq_a = [(k, t) for _, k, t in ea]
    if seq_b != seq_a:
        same = False
        for i, (b, a) in enumerate(zip(seq_b, seq_a, strict=False)):
            if b != a:
                lines.append(f"first different event #{i}: before {b} / after {a}")
                break
        else:
            lines.append(f"event counts differ: {len(seq_b)} before, {len(seq_a)} after")
    else:
        dt = max((abs(b[0] - a[0]) for b, a in zip(eb, ea, strict=True)), default=0.0)
        lines.append(
            f"events: {len(eb)} identical in kind and text; max time shift {dt * 1e3:.1f} ms"
        )
    if before.exit_code != after.exit_code:
        same = False
        lines.append(f"exit code differs: {before.exit_code} before, {after.exit_code} after")
    for key in ("completed", "aborted", "abort_reason"):
        if before.summary.get(key) != after.summary.get(key):
            same = False
            lines.append(f"{key} differs: {before.summary.get(key)} / {after.summary.get(key)}")
    for key in ("bar_pos_err_final_m", "bar_pos_err_rms_m", "bar_yaw_err_final_deg"):
        vb, va = before.number(key), after.number(key)
        if vb is None or va is None:
            ok = vb is None and va is None
        else:
            ok = abs(vb - va) <= (tol_m if key.endswith("_m") else 1e3 * tol_m)
        same &= ok
        lines.append(f"{key}: before {vb}, after {va}{'' if ok else '  <- beyond tolerance'}")
    lines.append(f"wall time: before {before.wall_s:.1f} s, after {after.wall_s:.1f} s")
    return same, lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--before", type=Path, required=True, help="the old source tree (a checkout)")
    ap.add_argument(
        "--after", type=Path, default=ROOT, help="the new source tree (default: this one)"
    )
    ap.add_argument("--missions", nargs="+", default=list(DEFAULT_MISSIONS))
    ap.add_argument("--speed", type=float, default=1000.0, help="lockstep speed factor")
    ap.add_argument(
        "--tol", type=float, default=1e-4, help="tolerance on errors [m] (x1000 for deg)"
    )
    ap.add_argument("--set", action="append", default=[], dest="sets", help="extra --set for both")
    ap.add_argument("--json", type=Path, help="write both summaries and the verdicts here")
    args = ap.parse_args(argv)
    all_same = True
    report: dict[str, object] = {}
    for mission in args.missions:
        before = fly(args.before.resolve(), mission, args.speed, args.sets)
        after = fly(args.after.resolve(), mission, args.speed, args.sets)
        same, lines = compare(before, after, args.tol)
        all_same &= same
        print(f"== {mission}")
        for line in lines:
            print(f"   {line}")
        print(f"   verdict: {'SAME' if same else 'DIFFERENT'}")
        report[mission] = {"same": same, "before": before.summary, "after": after.summary}
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2))
    print(f"overall: {'SAME' if all_same else 'DIFFERENT'}")
    return 0 if all_same else 1


if __name__ == "__main__":
    raise SystemExit(main())
