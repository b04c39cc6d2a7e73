"""Where one control cycle's time goes, per stage, in microseconds, in a real flight on loopback.

    .venv/bin/python tools/profile_cycle.py [--rate 250] [--backend pymavlink] [--seconds 12]
        [--warmup 3] [--runs 3] [--json OUT] [--app-arg=ARG ...]

The flight is the one tools/bench_latency.py measures (its probe streams mocap frames and relays the
two MAVLink links to two mock autopilots; the app is flightapp's runtime through run_flight), run
with `tools/_benchapp.py --profile stages`: `time.perf_counter_ns` wrappers installed from outside
around each stage (nothing in flightapp is edited). For each in-flight cycle the time of each stage
is summed over that cycle, including the receive path that fed it; the table gives, per stage, the
median over the cycles (and p90, p99), then the median of those over --runs runs. Rows marked
"rest" are a parent minus its measured children. Off the cycle, per occurrence: gc pauses, the
logger thread's batches, the vision and supervisor ticks, the links' receive callbacks.

"coalesced wake-ups": wake-ups of the loop on the mocap socket that found two or more frames
queued (each such wake-up skips a frame); for each, the work that overlapped the 1.5 periods
before it is named (the largest overlap; "nothing of the app's" when less than 0.2 ms of the app's
own work ran then: the process was not scheduled, or the source itself sent two frames together).

Every wrapper costs ~0.3 us (printed as calibrated): a stage's figure includes its children's
wrappers, and the end-to-end figures here are a few us above an uninstrumented run's. Latency
figures come from tools/bench_latency.py (no wrappers).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_latency import DEFAULT_MISSION, run_app_retry

ORDER = (  # (stage, indent, the parent it is shown under: the row is shown when that exists)
    ("rx: _readable (recvfrom until EAGAIN, decode, accept)", 0, None),
    ("rx: decode_frame", 1, None),
    ("rx: accept (checks, poses, observation, put)", 1, None),
    ("rx: recvfrom loop, allowlist, counters (rest)", 1, None),
    ("wake: slot.put -> control task resumes", 0, None),
    ("wake: slot.put -> control cycle starts", 0, None),
    ("estimator.update", 0, None),
    ("estimator.estimate", 0, None),
    ("_cycle total", 0, None),
    ("cycle: profile.command", 1, None),
    ("cycle: controller.step", 1, None),
    ("step: control_law (eqs. 11-15)", 2, "cycle: controller.step"),
    ("step: force_to_setpoint (x2)", 2, "cycle: controller.step"),
    ("step: model.tensions", 2, "cycle: controller.step"),
    ("step: rest (z, copies, integrators, errors, CycleOutput)", 2, "cycle: controller.step"),
    ("cycle: controller.step_setpoints (law, setpoints)", 1, None),
    ("step: control_law (eqs. 11-15)", 2, "cycle: controller.step_setpoints (law, setpoints)"),
    ("step: force_to_setpoint (x2)", 2, "cycle: controller.step_setpoints (law, setpoints)"),
    ("step: rest (z, copies, integrators)", 2, None),
    ("cycle: send_attitude_target (x2)", 1, None),
    ("send: pymavlink encode (message object)", 2, None),
    ("send: pymavlink pack (struct, crc, sign)", 2, None),
    ("send: pack SET_ATTITUDE_TARGET (struct, crc, sign)", 2, None),
    ("send: mavsdk MavlinkDirect send_message (json, C++)", 2, None),
    ("send: transport.sendto (incl. the syscall)", 2, None),
    ("send: tlog.write", 2, None),
    ("send: rest (counters, time_boot_ms, q floats)", 2, None),
    ("cycle: controller.step_finish (tensions, errors)", 1, None),
    ("step: model.tensions", 2, "cycle: controller.step_finish (tensions, errors)"),
    ("step: rest (cable lengths, errors, CycleOutput)", 2, None),
    ("cycle: _supervise", 1, None),
    ("supervise: _observations", 2, None),
    ("supervise: supervisor.update (rules)", 2, None),
    ("supervise: rest (deadline, decision, events)", 2, None),
    ("cycle: _control_record (log record)", 1, None),
    ("cycle: profile.plan_time", 1, None),
    ("cycle: encode the /control record (JSON)", 1, None),
    ("cycle: runtime.record (enqueue)", 1, None),
    ("cycle: rest (phase, stats, latency bookkeeping)", 1, None),
    ("PATH: _cycle entry -> both setpoints sent", 0, None),
    ("PATH: _readable entry -> both setpoints sent", 0, None),
)


def _med(vals: list[float]) -> float:
    return statistics.median(vals) if vals else float("nan")


def combine(tables: list[dict[str, Any]]) -> dict[str, Any]:
    """Median over runs of each stage's per-run figures."""
    per: dict[str, dict[str, list[float]]] = {}
    for tb in tables:
        for row in tb["per_cycle"]:
            d = per.setdefault(row["stage"], {})
            for k in ("median_us", "p90_us", "p99_us", "mean_us", "calls_per_cycle"):
                d.setdefault(k, []).append(float(row[k]))
    bg: dict[str, dict[str, list[float]]] = {}
    for tb in tables:
        for row in tb["background"]:
            d = bg.setdefault(row["stage"], {})
            for k, v in row.items():
                if k != "stage":
                    d.setdefault(k, []).append(float(v))
    full_gc = [tb["full_gc"] for tb in tables if "full_gc" in tb]
    culprits: dict[str, int] = {}
    for tb in tables:
        for who, n in tb["culprits"].items():
            culprits[who] = culprits.get(who, 0) + int(n)
    return {
        "runs": len(tables),
        "cycles": [tb["cycles"] for tb in tables],
        "wrapper_ns": _med([tb["wrapper_ns"] for tb in tables if tb["wrapper_ns"] is not None]),
        "per_cycle": {k: {m: _med(v) for m, v in d.items()} for k, d in per.items()},
        "background": {k: {m: _med(v) for m, v in d.items()} for k, d in bg.items()},
        "wakeups": sum(tb["wakeups"] for tb in tables),
        "coalesced": sum(tb["coalesced"] for tb in tables),
        "coalesced_frames": sum(tb["coalesced_frames"] for tb in tables),
        "culprits": dict(sorted(culprits.items(), key=lambda kv: -kv[1])),
        "full_gc": {k: _med([float(g[k]) for g in full_gc]) for k in ("ms", "tracked", "frozen")}
        if full_gc
        else None,
    }


def print_table(c: dict[str, Any], title: str) -> None:
    print(f"\n# {title}")
    print(
        f"# {c['runs']} run(s), in-flight cycles per run {c['cycles']}; stage wrapper "
        f"~{c['wrapper_ns']:.0f} ns each; medians over runs of per-run figures"
    )
    print(f"{'stage (per cycle)':<62} {'median':>8} {'p90':>8} {'p99':>8} {'mean':>8} {'calls':>6}")
    known = {name for name, _, _ in ORDER}
    data = c["per_cycle"]
    rows = [
        (n, ind) for n, ind, parent in ORDER if n in data and (parent is None or parent in data)
    ]
    rows += [(n, 0) for n in data if n not in known and n != "_calibration"]
    for name, ind in rows:
        d = c["per_cycle"][name]
        calls = d.get("calls_per_cycle", 0.0)
        label = ("  " * ind) + name
        print(
            f"{label:<62} {d['median_us']:8.1f} {d['p90_us']:8.1f} {d['p99_us']:8.1f} "
            f"{d['mean_us']:8.1f} {f'{calls:.2f}' if calls else '':>6}"
        )
    print(
        f"\n{'off the cycle (per occurrence)':<56} {'n/s':>7} {'median':>8} {'p99':>8} "
        f"{'max':>8} {'ms/s':>6}"
    )
    for name, d in sorted(c["background"].items()):
        if "median_us" in d:
            print(
                f"{name:<56} {d['per_s']:7.1f} {d['median_us']:8.1f} {d['p99_us']:8.1f} "
                f"{d['max_us']:8.1f} {d['total_ms_per_s']:6.2f}"
            )
        else:
            print(f"{name:<56} median {d['median']:.0f}, max {d['max']:.0f}")
    print(
        f"\ncoalesced wake-ups (>= 2 frames queued, a skip each): {c['coalesced']} of "
        f"{c['wakeups']} mocap wake-ups ({c['coalesced_frames']} frames skipped); what ran in the "
        "1.5 periods before:"
    )
    for who, n in c["culprits"].items():
        print(f"  {n:5d}  {who}")
    g = c.get("full_gc")
    if g:
        print(
            f"\na full gc.collect() after the flight: {g['ms']:.1f} ms ({g['tracked']:.0f} objects "
            f"tracked, {g['frozen']:.0f} frozen by gc.freeze and not walked)"
        )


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
