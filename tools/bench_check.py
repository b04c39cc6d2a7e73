"""Cold-start wall time of `flightapp check MISSION` (each run a new Python process).

    .venv/bin/python tools/bench_check.py [-n 20] [--json] [MISSION.yaml]

Prints median / min / max wall time of the check, and of `python -c pass` as the floor (interpreter
start-up alone). Uses the `flightapp` console script next to this Python if there is one, else
`python -m flightapp.cli`. Target: median < 1 s on the lab's 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _time(cmd: list[str], n: int, ok_codes: tuple[int, ...]) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False)
        out.append(time.perf_counter() - t0)
        if proc.returncode not in ok_codes:
            sys.exit(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr.decode()}")
    return out


def _line(label: str, ts: list[float]) -> str:
    return (f"{label:<34} median {statistics.median(ts):6.3f} s   min {min(ts):6.3f} s   "
            f"max {max(ts):6.3f} s   (n={len(ts)})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mission", nargs="?", default=str(ROOT / "missions" / "paper_experiment.yaml"))
    ap.add_argument("-n", type=int, default=20, help="runs per command (default 20)")
    ap.add_argument("--json", action="store_true", help="bench `check --json` instead of the text report")
    args = ap.parse_args()
    script = Path(sys.executable).parent / ("flightapp.exe" if os.name == "nt" else "flightapp")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "flightapp.cli"]
    cmd = [*base, "check", args.mission, *(["--json"] if args.json else [])]
    floor = _time([sys.executable, "-c", "pass"], args.n, (0,))
    check = _time(cmd, args.n, (0, 1))  # 1 = not stable is still a full run
    print(f"command: {' '.join(cmd)}   (cpus: {os.cpu_count()})")
    print(_line("python -c pass (floor)", floor))
    print(_line("flightapp check" + (" --json" if args.json else ""), check))
    return 0


if __name__ == "__main__":
    sys.exit(main())
