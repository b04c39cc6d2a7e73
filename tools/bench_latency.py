"""Mocap-to-setpoint latency of `flightapp fly` on loopback, against a bare Python UDP echo.

    .venv/bin/python tools/bench_latency.py [--rates 100 250 500] [--backends pymavlink mavsdk]
        [--seconds 20] [--warmup 3] [--runs 3] [--overload 1000] [--profile] [--no-echo]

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
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from flightapp.flight.profile import Phase
from flightapp.log.flightlog import read_channel
from flightapp.log.records import CONTROL

ROOT = Path(__file__).resolve().parent.parent
TOOLS = ROOT / "tools"
PY = sys.executable
DEFAULT_MISSION = ROOT / "missions" / "paper_experiment.yaml"
PREFIX: list[str] = []  # e.g. ["chrt", "-f", "10"] (--chrt): run every bench process at RT priority


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class RunStats:
    label: str
    cycles: int
    p50_us: float
    p99_us: float
    max_us: float
    skipped: int
    frames: int
    stale_takes: int = 0
    max_backlog: int = 0
    lag_hist: dict[int, int] = field(default_factory=dict)
    app_latency_p50_us: float | None = None  # the app's own figure: receive callback -> sent
    notes: list[str] = field(default_factory=list)
    burst_skips: int = 0  # skips where the source sent the next frame < 0.6 period later
    # each vehicle's own setpoint (frame sent -> that vehicle's SET_ATTITUDE_TARGET arrived), p50
    vehicle_p50_us: tuple[float, float] | None = None


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def _start(cmd: list[str], log: IO[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*PREFIX, *cmd],
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
        cwd=ROOT,
        start_new_session=True,
    )


def _wait_ready(p: subprocess.Popen[str], what: str, within: float = 30.0) -> None:
    assert p.stdout is not None
    t_end = time.monotonic() + within
    while time.monotonic() < t_end:
        line = p.stdout.readline()
        if line.strip() == "ready":
            return
        if not line and p.poll() is not None:
            raise RuntimeError(f"{what} exited with {p.returncode} before it was ready")
    raise RuntimeError(f"{what}: not ready within {within:g} s")


def _stop(p: subprocess.Popen[str], within: float = 10.0) -> str:
    """SIGTERM the process we started (by its pid), collect its stdout."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p.pid, signal.SIGTERM)
    try:
        out, _ = p.communicate(timeout=within)
    except subprocess.TimeoutExpired:
        os.kill(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
    return out or ""


def run_app(
    mission: Path,
    backend: str,
    rate: float,
    seconds: float,
    warmup: float,
    workdir: Path,
    profile: str | None = None,
    app_args: tuple[str, ...] = (),
) -> tuple[RunStats, dict[str, Any]]:
    m, p0, p1, t0, t1, a0, a1 = (free_udp_port() for _ in range(7))
    sets = [
        f"vehicles[0].link.url=udpin://127.0.0.1:{p0}",
        f"vehicles[1].link.url=udpin://127.0.0.1:{p1}",
        "mocap.system=sim",  # the probe speaks the SITL wire format
        f"mocap.port={m}",
        f"mocap.rate_hz={rate:g}",
        "mocap.listen=127.0.0.1",
    ]
    setargs = [x for s in sets for x in ("--set", s)]
    out_json = workdir / f"probe-{backend}-{rate:g}.json"
    errlog = open(workdir / "stderr.log", "a")  # noqa: SIM115 - closed below
    probe = _start(
        [
            PY,
            str(TOOLS / "_benchpeer.py"),
            "probe",
            "--mission",
            str(mission),
            *setargs,
            "--rate",
            f"{rate:g}",
            "--seconds",
            f"{seconds + 120:g}",
            "--mocap-port",
            str(m),
            "--app-ports",
            str(p0),
            str(p1),
            "--reply-ports",
            str(a0),
            str(a1),
            "--tap-ports",
            str(t0),
            str(t1),
            "--out",
            str(out_json),
        ],
        errlog,
    )
    aps = None
    try:
        _wait_ready(probe, "probe")
        aps = _start(
            [
                PY,
                str(TOOLS / "_benchpeer.py"),
                "autopilots",
                "--mission",
                str(mission),
                *setargs,
                "--tap-ports",
                str(t0),
                str(t1),
            ],
            errlog,
        )
        _wait_ready(aps, "autopilots")
        cmd = [
            PY,
            str(TOOLS / "_benchapp.py"),
            "--mission",
            str(mission),
            *setargs,
            "--seconds",
            f"{seconds + warmup + 5:g}",
            "--log-dir",
            str(workdir / "logs"),
            "--backends",
            backend,
            backend,
        ]
        if profile:
            cmd += ["--profile", profile]
        cmd += list(app_args)
        app = subprocess.run(
            [*PREFIX, *cmd],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=seconds + warmup + 120,
        )
        errlog.write(app.stderr)
    finally:
        _stop(probe)
        if aps is not None:
            _stop(aps)
        errlog.close()
    line = next((ln for ln in app.stdout.splitlines() if ln.startswith("BENCHAPP ")), None)
    if line is None:
        raise RuntimeError(f"app run failed ({app.returncode}):\n{app.stderr[-3000:]}")
    info: dict[str, Any] = json.loads(line[len("BENCHAPP ") :])
    probe_out = json.loads(out_json.read_text())
    try:
        stats = analyse_app(f"{backend} {rate:g} Hz", probe_out, Path(info["log"]), warmup, seconds)
    except (RuntimeError, ValueError, IndexError) as exc:
        faults = [e for e in info.get("events", []) if "fault" in e or "FAILED" in e]
        raise FlightFailed(f"{exc}; the app's faults: {faults[:4]}") from exc
    return stats, info


class FlightFailed(RuntimeError):
    """The benchmarked flight did not fly (e.g. a preflight check failed on a loaded machine)."""


def run_app_retry(*args: Any, tries: int = 6, **kw: Any) -> tuple[RunStats, dict[str, Any]]:
    """run_app, again when the flight did not get airborne (said on stdout)."""
    for k in range(tries):
        try:
            return run_app(*args, **kw)
        except FlightFailed as exc:
            if k == tries - 1:
                raise
            print(f"  note: flight failed, retrying: {exc}", flush=True)
    raise AssertionError("unreachable")


def analyse_app(
    label: str, probe: dict[str, Any], log_path: Path, warmup: float, seconds: float
) -> RunStats:
    frame_t = np.asarray(probe["frames"])  # index k-1: frame k
    sp = [np.asarray(probe["setpoints"][0]), np.asarray(probe["setpoints"][1])]
    recs = [r for _, r in read_channel(log_path, CONTROL)]
    if not recs:
        raise RuntimeError(f"{label}: no /control record in the flight log")
    notes = []
    n = min(len(recs), sp[0].size, sp[1].size)
    if not len(recs) == sp[0].size == sp[1].size:
        notes.append(
            f"count mismatch: {len(recs)} /control records, setpoints {sp[0].size}/{sp[1].size}"
        )
    frames = np.array([r.frame for r in recs[:n]])
    flying = np.array([r.phase is not Phase.GROUND for r in recs[:n]])
    app_lat = np.array([r.latency_s for r in recs[:n]], dtype=float)  # None (not finite) -> NaN
    done = np.maximum(sp[0][:n], sp[1][:n])
    sent = frame_t[frames - 1]
    idx = np.flatnonzero(flying)
    if idx.size == 0:
        raise RuntimeError(f"{label}: no cycle in flight (see the app's events)")
    t_first = sent[idx[0]]
    win = idx[(sent[idx] >= t_first + warmup) & (sent[idx] < t_first + warmup + seconds)]
    lat = (done[win] - sent[win]) * 1e6
    # alignment check: record j's own clock stamp vs the arrival of setpoint pair j must keep a
    # constant offset (clock offset + latency); lost records mid-log would shift it by periods
    t_rec = np.array([r.t for r in recs[:n]])
    off = done[win] - t_rec[win]
    k = max(1, win.size // 10)
    drift = abs(float(np.median(off[-k:]) - np.median(off[:k])))
    if drift > 2e-3:
        notes.append(f"record/setpoint alignment suspect: offset drifts {drift * 1e3:.1f} ms")
    used = set(frames[win].tolist())
    f_lo, f_hi = int(frames[win].min()), int(frames[win].max())
    skipped_frames = [k for k in range(f_lo, f_hi + 1) if k not in used]
    skipped = len(skipped_frames)
    # a skip where the source itself ran late: the probe sends frames at least half a period
    # apart and catches up from there, so a next frame < 0.6 period later means the probe was
    # late by about half a period or more (the host did not run it either)
    # (the probe itself was late and caught up), so two frames met in the app's socket anyway
    period = float(np.median(np.diff(frame_t))) if frame_t.size > 1 else 0.0
    burst = sum(
        1 for k in skipped_frames if k < frame_t.size and frame_t[k] - frame_t[k - 1] < 0.6 * period
    )
    # newest-wins: frames already delivered when the previous cycle's setpoints went out
    stale = 0
    backlog_max = 0
    lag_hist: dict[int, int] = {}
    for j in win:
        if j == 0:
            continue
        avail = int(np.searchsorted(frame_t, done[j - 1] - 50e-6, side="right"))  # newest frame no.
        back = avail - int(frames[j])
        if back > 0:
            stale += 1
            backlog_max = max(backlog_max, back)
        newer = int(np.searchsorted(frame_t, done[j], side="right")) - int(frames[j])
        lag_hist[newer] = lag_hist.get(newer, 0) + 1
    return RunStats(
        label,
        int(win.size),
        _pct(lat, 50),
        _pct(lat, 99),
        float(lat.max()),
        skipped,
        f_hi - f_lo + 1,
        stale,
        backlog_max,
        dict(sorted(lag_hist.items())),
        _pct(app_lat[win] * 1e6, 50),
        notes,
        burst,
        (
            _pct((sp[0][:n][win] - sent[win]) * 1e6, 50),
            _pct((sp[1][:n][win] - sent[win]) * 1e6, 50),
        ),
    )


def run_echo(rate: float, seconds: float, warmup: float, workdir: Path, mission: Path) -> RunStats:
    m, a0, a1 = (free_udp_port() for _ in range(3))
    out_json = workdir / f"echo-{rate:g}.json"
    errlog = open(workdir / "stderr.log", "a")  # noqa: SIM115 - closed below
    echo = _start(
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
        _wait_ready(echo, "echo")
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
        _stop(echo)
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
        _pct(lat, 50),
        _pct(lat, 99),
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


HEADER = (
    f"{'config':<20} {'cycles':>7} {'p50 us':>8} {'p99 us':>8} {'max us':>8} "
    f"{'skipped/frames':>14} {'late':>6} {'stale':>5} {'app p50':>8} {'v1/v2 p50':>9}  "
    "vs echo p50 p99"
)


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
    ap.add_argument("--keep", action="store_true", help="keep the work directory (logs, stamps)")
    ap.add_argument(
        "--pythonpath",
        default=None,
        metavar="DIR",
        help="run the app and its peers on the flightapp in DIR (an A/B against "
        "another copy of the tree; the tools stay these)",
    )
    args = ap.parse_args(argv)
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
    for backend in args.backends:
        for rate in args.rates:
            runs = []
            for _ in range(args.runs):
                st, info = run_app_retry(
                    args.mission,
                    backend,
                    rate,
                    args.seconds,
                    args.warmup,
                    work,
                    app_args=app_args,
                )
                if st.notes or "exceeded" not in str(info["abort_reason"]):
                    print(f"  note: {st.notes} abort: {info['abort_reason']}")
                runs.append(st)
            results[(backend, rate)] = _median_stats(runs)
            print(_row(results[(backend, rate)], floors.get(rate)), flush=True)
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
        from profile_cycle import combine, print_table  # tools/profile_cycle.py, its table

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
