"""Where one control cycle's time goes, per stage, in microseconds, in a real flight on loopback.

    .venv/bin/python tools/profile_cycle.py [--rate 250] [--backend pymavlink] [--seconds 12]
        [--warmup 3] [--runs 3] [--json OUT] [--app-arg=ARG ...]

The flight is the one tools/bench_latency.py measures (its probe streams mocap frames and relays the
two MAVLink links to two mock autopilots; the app is flightapp's runtime through run_flight), run
with `tools/_benchapp.py --profile stages`: the runtime's own stage hooks (flightapp/runtime/probe.py,
injected through LaunchOptions.probe) time-stamped with `time.perf_counter_ns`; nothing in flightapp
is replaced. For each in-flight cycle each stage is the time between two hooks; the table gives, per
stage, the median over the cycles (and p90, p99), then the median of those over --runs runs. Off
the cycle, per occurrence: gc pauses, the logger thread's batches, the vision sends, the sequencer's
supervisor tick.

"coalesced wake-ups": frames the control loop took after one or more it never saw (each a skip);
for each, the work that overlapped the 1.5 periods before it is named (the largest overlap;
"nothing of the app's" when less than 0.2 ms of the app's own work ran then: the process was not
scheduled, or the source itself sent two frames together).

Every time-stamping hook costs ~0.3 us on a quiet machine (calibrated, printed); latency figures
come from tools/bench_latency.py (the default probe: empty hooks). Shared pieces: tools/_benchrun.py.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchrun import DEFAULT_MISSION, combine, print_table, run_app_retry


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mission", type=Path, default=DEFAULT_MISSION)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--backend", default="pymavlink", choices=["pymavlink", "mavsdk"])
    ap.add_argument("--seconds", type=float, default=12.0, help="profiled in-flight seconds")
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None, help="also write the combined table here")
    ap.add_argument(
        "--app-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for tools/_benchapp.py; repeat for each token",
    )
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="profile_cycle-"))
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}; {args.backend} at {args.rate:g} Hz, {args.runs} x "
        f"{args.seconds:g} s"
    )
    tables = []
    for _ in range(args.runs):
        st, info = run_app_retry(
            args.mission,
            args.backend,
            args.rate,
            args.seconds,
            args.warmup,
            work,
            profile="stages",
            app_args=tuple(args.app_arg),
        )
        tables.append(info["stages"])
        print(
            f"  run: {st.cycles} cycles, p50 {st.p50_us:.0f} us, p99 {st.p99_us:.0f} us, "
            f"skipped {st.skipped}/{st.frames} (instrumented)",
            flush=True,
        )
    c = combine(tables)
    print_table(c, f"one control cycle, {args.backend}, {args.rate:g} Hz, in flight")
    if args.json is not None:
        args.json.write_text(json.dumps(c, indent=1))
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
