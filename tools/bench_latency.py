"""Mocap-to-setpoint latency of `flightapp fly` on loopback, against a bare Python UDP echo.

    .venv/bin/python tools/bench_latency.py [--rates 100 250 500] [--backends pymavlink mavsdk]
        [--seconds 20] [--warmup 3] [--runs 3] [--overload 1000] [--profile] [--no-echo]
        [--chrt PRIO | --app-rt PRIO] [--baseline-src DIR]

Three processes per configuration (tools/_benchpeer.py, tools/_benchapp.py):
- the *probe* streams mocap frames (wire format v1, static hover poses with 1 mm noise) at R Hz to
  the app's mocap port and relays the app's two MAVLink links to the mock autopilots; it stamps every
  SET_ATTITUDE_TARGET on arrival with the kernel's receive time (SO_TIMESTAMPNS), and every frame with
  time.time() just before its sendto(): one clock, one process;
- the *autopilots*: two MockAutopilots (the mission's PX4 / ArduPilot flavours) on static hover
  ports, so the app connects, runs its preflight, switches to the attitude mode and arms for real;
- the *app*: flightapp's runtime through its API (run_flight, not --sim, assume_yes), its links at
  udpin://127.0.0.1:PORT and its mocap receiver pointed at the probe by --set overrides.

Latency of control cycle j = (arrival of the later of its two setpoints) - (send time of the frame it
used). Cycle j's frame number is the flight log's /control record j (`frame`); the j-th record and
the j-th SET_ATTITUDE_TARGET of each vehicle are the same cycle (one pair per record; the bench checks
the counts). Only cycles in flight (armed, phase != ground) after --warmup seconds count. A *skip* is a
frame sent in that window that no cycle used; a *stale take* is a cycle whose frame was older than one
that had already arrived when the previous cycle's setpoints went out (newest-wins violated).

The floor: the same probe against a bare asyncio echo (_benchpeer.py echo) that answers each mocap
datagram with two SET_ATTITUDE_TARGET-sized datagrams, one per vehicle socket; measured identically.
Each figure is the median over --runs runs (the machine is shared and noisy); max is the max of all.

--baseline-src DIR measures, in the same run, the app of another source tree (a checkout of an
older commit): the app process gets DIR first on its PYTHONPATH and runs DIR's own
tools/_benchapp.py (it matches DIR's runtime); the probe and the autopilots stay this tree's. Runs
alternate this tree / DIR; each configuration prints both rows and the ratio this / DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from flightapp.mavlink.udp import free_udp_port

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchrun import (  # tools/_benchrun.py: the shared pieces
    DEFAULT_MISSION,
    PREFIX,
    PY,
    ROOT,
    TOOLS,
    RunStats,
    combine,
    pct,
    print_table,
    run_app_retry,
    start_process,
    stop_process,
    wait_ready,
)


def run_echo(rate: float, seconds: float, warmup: float, workdir: Path, mission: Path) -> RunStats:
    m, a0, a1 = (free_udp_port() for _ in range(3))
    out_json = workdir / f"echo-{rate:g}.json"
    errlog = open(workdir / "stderr.log", "a")  # noqa: SIM115 - closed below
    echo = start_process(
        [
            PY,
            str(TOOLS / "_benchpeer.py"),
            "echo",
            "--port",
            str(m),
            "--reply-ports",
            str(a0),
            str(a1),
        ],
        errlog,
    )
    try:
        wait_ready(echo, "echo")
        probe = subprocess.run(
            [
                *PREFIX,
                PY,
                str(TOOLS / "_benchpeer.py"),
                "probe",
                "--mission",
                str(mission),
                "--rate",
                f"{rate:g}",
                "--seconds",
                f"{seconds + warmup:g}",
                "--mocap-port",
                str(m),
                "--reply-ports",
                str(a0),
                str(a1),
                "--echo",
                "--out",
                str(out_json),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=seconds + warmup + 60,
        )
        errlog.write(probe.stderr)
    finally:
        stop_process(echo)
        errlog.close()
    d = json.loads(out_json.read_text())
    ft = np.asarray(d["frames"])
    e0, e1 = np.asarray(d["setpoints"][0]), np.asarray(d["setpoints"][1])
    n = min(ft.size, e0.size, e1.size)
    notes = (
        []
        if e0.size == e1.size == ft.size
        else [f"echo count mismatch: {ft.size} frames, replies {e0.size}/{e1.size}"]
    )
    sel = np.flatnonzero(ft[:n] >= ft[0] + warmup)
    lat = (np.maximum(e0[:n], e1[:n])[sel] - ft[sel]) * 1e6
    return RunStats(
        f"echo {rate:g} Hz",
        int(sel.size),
        pct(lat, 50),
        pct(lat, 99),
        float(lat.max()),
        int(ft.size - n),
        int(ft.size),
        notes=notes,
    )


def _median_stats(runs: list[RunStats]) -> RunStats:
    r0 = runs[0]
    lag: dict[int, int] = {}
    for r in runs:
        for k, v in r.lag_hist.items():
            lag[k] = lag.get(k, 0) + v
    app = [r.app_latency_p50_us for r in runs if r.app_latency_p50_us is not None]
    return RunStats(
        r0.label,
        int(statistics.median(r.cycles for r in runs)),
        statistics.median(r.p50_us for r in runs),
        statistics.median(r.p99_us for r in runs),
        max(r.max_us for r in runs),
        sum(r.skipped for r in runs),
        sum(r.frames for r in runs),
        sum(r.stale_takes for r in runs),
        max(r.max_backlog for r in runs),
        dict(sorted(lag.items())),
        statistics.median(app) if app else None,
        [n for r in runs for n in r.notes],
        sum(r.burst_skips for r in runs),
        _median_pair([r.vehicle_p50_us for r in runs]),
    )


def _median_pair(pairs: list[tuple[float, float] | None]) -> tuple[float, float] | None:
    got = [p for p in pairs if p is not None]
    if not got:
        return None
    return statistics.median(p[0] for p in got), statistics.median(p[1] for p in got)


TARGET_P99_US = 1000.0  # the flight-application issue's targets, at 250 Hz mocap
TARGET_RATE = 250.0
TARGET_RATIO = 3.0  # aim: p50 within 3x the echo floor


def verdicts(
    results: dict[tuple[str, float], RunStats],
    floors: dict[float, RunStats],
    overload: RunStats | None,
) -> list[str]:
    """The issue's latency targets against this run's figures, one line each."""
    out = []
    for (backend, rate), s in results.items():
        if rate != TARGET_RATE:
            continue
        ok = "met" if s.p99_us <= TARGET_P99_US else "NOT met"
        out.append(f"p99 <= 1 ms at 250 Hz, {backend}: {ok} ({s.p99_us:.0f} us)")
        ok = "met" if s.skipped == 0 else "NOT met"
        out.append(
            f"no frame skipped at 250 Hz, {backend}: {ok} ({s.skipped} of {s.frames}, "
            f"{s.burst_skips} of them with the source itself late)"
        )
        fl = floors.get(rate)
        if fl is not None:
            r = s.p50_us / fl.p50_us
            ok = "met" if r <= TARGET_RATIO else "NOT met"
            out.append(f"p50 within 3x the echo floor at 250 Hz, {backend}: {ok} ({r:.1f}x)")
    if overload is not None:
        ok = "met" if overload.stale_takes == 0 else "NOT met"
        out.append(
            f"newest frame always used when overloaded: {ok} ({overload.stale_takes} stale takes "
            f"in {overload.cycles} cycles)"
        )
    return out


def _row(s: RunStats, floor: RunStats | None) -> str:
    ratio = (
        "" if floor is None else f"{s.p50_us / floor.p50_us:5.1f}x {s.p99_us / floor.p99_us:5.1f}x"
    )
    app = "" if s.app_latency_p50_us is None else f"{s.app_latency_p50_us:7.0f}"
    veh = "" if s.vehicle_p50_us is None else "{:.0f}/{:.0f}".format(*s.vehicle_p50_us)
    return (
        f"{s.label:<20} {s.cycles:>7} {s.p50_us:>8.0f} {s.p99_us:>8.0f} {s.max_us:>8.0f} "
        f"{s.skipped:>6}/{s.frames:<7} {s.burst_skips:>6} {s.stale_takes:>5} {app:>8} "
        f"{veh:>9}  {ratio}"
    )


def ratio_line(new: RunStats, old: RunStats, what: str = "this tree / baseline") -> str:
    """new / old of each latency figure (below 1: the new tree is faster)."""

    def r(a: float | None, b: float | None) -> str:
        return "n/a" if a is None or b is None or b == 0 else f"{a / b:.2f}"

    return (
        f"ratio {what}: p50 {r(new.p50_us, old.p50_us)}, p99 "
        f"{r(new.p99_us, old.p99_us)}, max {r(new.max_us, old.max_us)}, app p50 "
        f"{r(new.app_latency_p50_us, old.app_latency_p50_us)}; skipped {new.skipped} vs "
        f"{old.skipped}"
    )


HEADER = (
    f"{'config':<20} {'cycles':>7} {'p50 us':>8} {'p99 us':>8} {'max us':>8} "
    f"{'skipped/frames':>14} {'late':>6} {'stale':>5} {'app p50':>8} {'v1/v2 p50':>9}  "
    "vs echo p50 p99"
)


FOXGLOVE = Path("<foxglove>")  # the side of a --foxglove comparison that serves live


@contextmanager
def foxglove_client(enabled: bool, where: str = "process") -> Iterator[tuple[str, ...]]:
    """With `enabled`: a Foxglove client connecting from before the app's take-off and reading
    every channel; yields the app's extra arguments (serve live on a free port) and, after the
    flight, prints what the client received. Else yields (). `where`: "process", the client in a
    process of its own at nice 19 (tools/_benchfoxclient.py: a viewer on another machine, whose
    CPU is not the flight host's); "thread", in this process (it takes its share of the 2 cores
    from the app and the peer)."""
    if not enabled:
        yield ()
        return
    import socket

    with socket.socket() as s:  # a free TCP port from the OS (freed for the app to bind)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    if where == "process":
        proc = subprocess.Popen(
            [sys.executable, str(ROOT / "tools" / "_benchfoxclient.py"), str(port)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            yield ("--foxglove", str(port))
        finally:
            out, _ = proc.communicate("", timeout=30)
        got = json.loads(out.strip().splitlines()[-1]) if out.strip() else {"received": 0}
        err = f" (client error: {got['error']})" if got.get("error") else ""
        print(f"  foxglove: the client (own process, nice 19) received {got['received']} "
              f"messages{err}", flush=True)  # fmt: skip
        return
    sys.path.insert(0, str(ROOT))
    from tests.viz.wsclient import FoxgloveClient  # the tests' protocol client, SDK-independent

    client = FoxgloveClient(port, None, connect_within_s=60.0)
    client.start()
    try:
        yield ("--foxglove", str(port))
    finally:
        client.stop()
    err = f" (client error: {client.error!r})" if client.error is not None else ""
    print(f"  foxglove: the client (in the bench's process) received {len(client.received)} "
          f"messages{err}", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mission", type=Path, default=DEFAULT_MISSION)
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 250.0, 500.0])
    ap.add_argument("--backends", nargs="+", default=["pymavlink", "mavsdk"])
    ap.add_argument("--seconds", type=float, default=20.0, help="measured seconds per run")
    ap.add_argument("--warmup", type=float, default=3.0, help="in-flight seconds not measured")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--overload", type=float, default=None, help="also run pymavlink at this rate")
    ap.add_argument("--profile", action="store_true", help="also profile one 250 Hz flight")
    ap.add_argument("--no-echo", action="store_true")
    ap.add_argument(
        "--chrt",
        type=int,
        default=None,
        metavar="PRIO",
        help="run the app, the peer and the echo under SCHED_FIFO PRIO (chrt -f)",
    )
    ap.add_argument(
        "--app-rt",
        type=int,
        default=None,
        metavar="PRIO",
        help="fly the app with `--rt-priority PRIO` (SCHED_FIFO for the app only; the probe, the "
        "autopilots and the echo stay at the normal policy)",
    )
    ap.add_argument(
        "--app-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for tools/_benchapp.py (diagnostics: --switch-interval "
        "0.0005, --gc-off); repeat for each token",
    )
    ap.add_argument(
        "--foxglove",
        action="store_true",
        help="also fly each configuration serving Foxglove live (fly --foxglove) with a client "
        "connected and reading every channel, runs alternating without / with; a line gives the "
        "ratio with / without of each figure",
    )
    ap.add_argument(
        "--foxglove-client",
        choices=("process", "thread"),
        default="process",
        help="with --foxglove: the client in its own process at nice 19 (default; a viewer on "
        "another machine) or in a thread of this process (its CPU shared with the app's host)",
    )
    ap.add_argument("--keep", action="store_true", help="keep the work directory (logs, stamps)")
    ap.add_argument(
        "--pythonpath",
        default=None,
        metavar="DIR",
        help="run the app and its peers on the flightapp in DIR (an A/B against "
        "another copy of the tree; the tools stay these)",
    )
    ap.add_argument(
        "--baseline-src",
        type=Path,
        default=None,
        metavar="DIR",
        help="also measure the app of the source tree DIR (e.g. a checkout of an older commit), "
        "in the same run: its flightapp first on PYTHONPATH, its own tools/_benchapp.py; runs "
        "alternate this tree / DIR and a line gives the ratio this / DIR of each figure",
    )
    ap.add_argument(
        "--this-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="an extra tools/_benchapp.py argument for this tree's app only, not the baseline's "
        "(e.g. --baseline-src WORKTREE-OF-THIS-COMMIT --this-arg=--busy-poll --this-arg=0.5: this code with and "
        "without an option, alternating); repeat for each token",
    )
    args = ap.parse_args(argv)
    if args.foxglove and args.baseline_src is not None:
        ap.error("--foxglove and --baseline-src: one comparison at a time")
    if (
        args.baseline_src is not None
        and not (args.baseline_src / "tools" / "_benchapp.py").is_file()
    ):
        ap.error(f"--baseline-src {args.baseline_src}: no tools/_benchapp.py there")
    if args.pythonpath:
        os.environ["PYTHONPATH"] = args.pythonpath
    work = Path(tempfile.mkdtemp(prefix="bench_latency-"))
    if args.chrt is not None:
        PREFIX[:] = ["chrt", "-f", str(args.chrt)]
    app_args = tuple(args.app_arg)
    if args.app_rt is not None:
        app_args += ("--rt-priority", str(args.app_rt))
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}; work dir {work}"
        + (f"; SCHED_FIFO {args.chrt}" if args.chrt is not None else "")
        + (f"; app at SCHED_FIFO {args.app_rt}" if args.app_rt is not None else "")
    )
    print(HEADER)
    floors: dict[float, RunStats] = {}
    results: dict[tuple[str, float], RunStats] = {}
    over: RunStats | None = None
    if not args.no_echo:
        for rate in args.rates:
            runs = [
                run_echo(rate, args.seconds, args.warmup, work, args.mission)
                for _ in range(args.runs)
            ]
            floors[rate] = _median_stats(runs)
            print(_row(floors[rate], None), flush=True)
    base = args.baseline_src.resolve() if args.baseline_src is not None else None
    # with a baseline: this tree and the baseline's, alternating run by run (new, old, new, ...)
    # so that both see the same drift of a shared machine's load
    sides: list[Path | None] = [None] if base is None else [ROOT, base]
    if args.foxglove:
        sides = [None, FOXGLOVE]
    for backend in args.backends:
        for rate in args.rates:
            by_src: dict[Path | None, list[RunStats]] = {src: [] for src in sides}
            cpu: dict[Path | None, list[float]] = {src: [] for src in sides}
            polled: list[float] = []
            for _ in range(args.runs):
                for src in sides:
                    is_base = base is not None and src is base
                    own = () if is_base else tuple(args.this_arg)
                    with foxglove_client(src is FOXGLOVE, args.foxglove_client) as extra:
                        st, info = run_app_retry(
                            args.mission,
                            backend,
                            rate,
                            args.seconds,
                            args.warmup,
                            work,
                            app_args=(*app_args, *own, *extra),
                            src=None if src is FOXGLOVE else src,
                        )
                    if "cpu_s" in info:  # an older tree's _benchapp does not say
                        cpu[src].append(float(info["cpu_s"]) / float(info["wall_s"]))
                    if info.get("busy_poll"):
                        polled.append(float(info["busy_poll"]["share_of_flight"]))
                    if src is FOXGLOVE:
                        print(f"  foxglove: the app published {info['foxglove_published']}")
                    if st.notes or "exceeded" not in str(info["abort_reason"]):
                        print(f"  note: {st.notes} abort: {info['abort_reason']}")
                    by_src[src].append(st)
            results[(backend, rate)] = _median_stats(by_src[sides[0]])
            print(_row(results[(backend, rate)], floors.get(rate)), flush=True)
            if args.foxglove:
                fox = _median_stats(by_src[FOXGLOVE])
                fox.label = f"{fox.label} (foxglove, client)"
                print(_row(fox, floors.get(rate)), flush=True)
                print(
                    "  " + ratio_line(fox, results[(backend, rate)], "with / without"), flush=True
                )
                for name, side in (("without", None), ("with", FOXGLOVE)):
                    runs = by_src[side]
                    print(
                        f"  runs {name}: p50 {[round(x.p50_us) for x in runs]} us, p99 "
                        f"{[round(x.p99_us) for x in runs]} us",
                        flush=True,
                    )
            if base is not None:
                old = _median_stats(by_src[base])
                old.label = f"{old.label} (baseline)"
                print(_row(old, floors.get(rate)), flush=True)
                print("  " + ratio_line(results[(backend, rate)], old), flush=True)
            shares = {
                ("baseline" if base is not None and src is base else "this tree"): (
                    statistics.median(v)
                )
                for src, v in cpu.items()
                if v
            }
            if shares:
                print(
                    "  app CPU (process time / wall time, start-up included): "
                    + ", ".join(f"{k} {v:.0%} of a core" for k, v in shares.items())
                    + (
                        f"; busy-poll: polling {statistics.median(polled):.0%} of the flight"
                        if polled
                        else ""
                    ),
                    flush=True,
                )
    if args.overload:
        st, info = run_app_retry(
            args.mission,
            "pymavlink",
            args.overload,
            args.seconds,
            args.warmup,
            work,
            app_args=app_args,
        )
        over = st
        print(_row(st, None))
        print(
            f"  overload {args.overload:g} Hz: receiver {info['receiver']}; frames newer than "
            f"the one used when the setpoints went out: {st.lag_hist}; stale takes "
            f"{st.stale_takes} (max backlog {st.max_backlog} frames)"
        )
    if args.profile:
        st, info = run_app_retry(
            args.mission, "pymavlink", 250.0, args.seconds, args.warmup, work, profile="stages"
        )
        print_table(combine([info["stages"]]), "where the time goes (pymavlink, 250 Hz, in flight)")
        st, info = run_app_retry(
            args.mission, "pymavlink", 250.0, args.seconds, args.warmup, work, profile="cprofile"
        )
        print("\n# cProfile of the in-flight estimator + _cycle calls (pymavlink, 250 Hz)")
        print(info["cprofile_tottime"])
    lines = verdicts(results, floors, over)
    if lines:
        print("\n# against the targets (this run, this machine)")
        for ln in lines:
            print("  " + ln)
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
