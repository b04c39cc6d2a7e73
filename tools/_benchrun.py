"""Shared pieces of the latency tools (tools/bench_latency.py, tools/profile_cycle.py): one
benchmarked flight (the probe, the mock autopilots, the app, three processes) and its analysis,
and the per-stage table of tools/_benchapp.py --profile stages. Not a user tool.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from flightapp.flight.profile import Phase
from flightapp.log.flightlog import read_channel
from flightapp.log.records import CONTROL
from flightapp.mavlink.udp import free_udp_port

ROOT = Path(__file__).resolve().parent.parent
TOOLS = ROOT / "tools"
PY = sys.executable
DEFAULT_MISSION = ROOT / "missions" / "paper_experiment.yaml"
PREFIX: list[str] = []  # e.g. ["chrt", "-f", "10"] (--chrt): run every bench process at RT priority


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


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def start_process(cmd: list[str], log: IO[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*PREFIX, *cmd],
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
        cwd=ROOT,
        start_new_session=True,
    )


def wait_ready(p: subprocess.Popen[str], what: str, within: float = 30.0) -> None:
    assert p.stdout is not None
    t_end = time.monotonic() + within
    while time.monotonic() < t_end:
        line = p.stdout.readline()
        if line.strip() == "ready":
            return
        if not line and p.poll() is not None:
            raise RuntimeError(f"{what} exited with {p.returncode} before it was ready")
    raise RuntimeError(f"{what}: not ready within {within:g} s")


def stop_process(p: subprocess.Popen[str], within: float = 10.0) -> str:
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
    src: Path | None = None,
) -> tuple[RunStats, dict[str, Any]]:
    """One benchmarked flight. `src`: run the app on the flightapp of that source tree (first on
    its PYTHONPATH, with that tree's own tools/_benchapp.py, which matches its runtime); the probe
    and the autopilots stay this tree's, so both sides of a comparison meet the same peers."""
    mission = mission.resolve()  # the app may run in another tree's directory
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
    probe = start_process(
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
        wait_ready(probe, "probe")
        aps = start_process(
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
        wait_ready(aps, "autopilots")
        app_tools = TOOLS if src is None else src / "tools"
        env = None
        if src is not None:
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(
                [str(src), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])]
            )
        cmd = [
            PY,
            str(app_tools / "_benchapp.py"),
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
            cwd=ROOT if src is None else src,
            env=env,
            timeout=seconds + warmup + 120,
        )
        errlog.write(app.stderr)
    finally:
        stop_process(probe)
        if aps is not None:
            stop_process(aps)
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
        pct(lat, 50),
        pct(lat, 99),
        float(lat.max()),
        skipped,
        f_hi - f_lo + 1,
        stale,
        backlog_max,
        dict(sorted(lag_hist.items())),
        pct(app_lat[win] * 1e6, 50),
        notes,
        burst,
        (
            pct((sp[0][:n][win] - sent[win]) * 1e6, 50),
            pct((sp[1][:n][win] - sent[win]) * 1e6, 50),
        ),
    )


ORDER = (  # (stage, indent, the parent it is shown under: the row is shown when that exists)
    ("wake: receiver accepted the frame -> control loop takes it", 0, None),
    ("estimator (update, estimate)", 0, None),
    ("_cycle total", 0, None),
    ("cycle: gate, phase", 1, None),
    ("cycle: profile.command, law, both setpoints", 1, None),
    ("cycle: send_attitude_target, vehicle 1", 1, None),
    ("cycle: send_attitude_target, vehicle 2", 1, None),
    ("cycle: law output (tensions, errors), statistics", 1, None),
    ("cycle: supervisor (observations, rules)", 1, None),
    ("cycle: /control record (build, encode, enqueue)", 1, None),
    ("cycle: rest (result, hand-over)", 1, None),
    ("PATH: frame taken -> both setpoints sent", 0, None),
    ("PATH: frame arrival -> both setpoints sent", 0, None),
)


def median(vals: list[float]) -> float:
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
        "wrapper_ns": median([tb["wrapper_ns"] for tb in tables if tb["wrapper_ns"] is not None]),
        "per_cycle": {k: {m: median(v) for m, v in d.items()} for k, d in per.items()},
        "background": {k: {m: median(v) for m, v in d.items()} for k, d in bg.items()},
        "wakeups": sum(tb["wakeups"] for tb in tables),
        "coalesced": sum(tb["coalesced"] for tb in tables),
        "coalesced_frames": sum(tb["coalesced_frames"] for tb in tables),
        "culprits": dict(sorted(culprits.items(), key=lambda kv: -kv[1])),
        "full_gc": {k: median([float(g[k]) for g in full_gc]) for k in ("ms", "tracked", "frozen")}
        if full_gc
        else None,
    }


def print_table(c: dict[str, Any], title: str) -> None:
    print(f"\n# {title}")
    print(
        f"# {c['runs']} run(s), in-flight cycles per run {c['cycles']}; probe hook "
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
