"""Helper of tools/bench_latency.py: the flight app in its own process, through flightapp's API.

    python tools/_benchapp.py --mission M.yaml --set PATH=VALUE ... --seconds S --log-dir DIR
                              [--backends pymavlink pymavlink] [--profile sections|stages|cprofile]
                              [--switch-interval S] [--gc-off] [--rt-priority N]

Runs `flightapp.runtime.launch.run_flight` (not --sim: real UDP links and a real mocap receiver,
pointed by the --set overrides at the bench's peer) with assume_yes, ends the flight after S seconds
(RuntimeOptions.max_duration_s) and prints one line `BENCHAPP {json}`: the log path, the receiver's
counters and, with --profile, where one control cycle's time goes (in flight only):
- sections: each stage of the cycle, per cycle (median, p99 in microseconds);
- stages: the per-stage table of tools/profile_cycle.py (per cycle: the wake-up, the estimator,
  the law, each send, the law's output, the supervisor, the log record; off the cycle: gc pauses,
  the logger thread's batches, the vision sends and the supervisor ticks) and what ran while
  frames coalesced (a skip);
- cprofile: cProfile enabled only while the control loop handles a frame in flight.
All of it goes through the runtime's probe (flightapp/runtime/probe.py: stage hooks, injected
through LaunchOptions.probe); nothing here replaces a name in flightapp. A hook that time-stamps
costs ~0.3 us (calibrated, printed), so latency figures come from runs without --profile.
"""

from __future__ import annotations

import argparse
import array
import cProfile
import gc
import io
import json
import pstats
import statistics
import sys
import time
from collections import defaultdict, deque
from pathlib import Path
from typing import Any

from flightapp.config import load_mission
from flightapp.mocap.receiver import MocapObservation
from flightapp.runtime.app import FlightRuntime, RuntimeOptions
from flightapp.runtime.control import CycleResult
from flightapp.runtime.launch import FLIGHT_SWITCH_INTERVAL_S, LaunchOptions, run_flight
from flightapp.runtime.probe import Probe

T_START = time.monotonic()  # the process's start, for its CPU share
_NS = time.perf_counter_ns

# the stages of one cycle: (name, the hook that starts it, the hook that ends it)
CYCLE_STAGES = (
    ("estimator (update, estimate)", "taken", "estimated"),
    ("cycle: gate, phase", "estimated", "started"),
    ("cycle: profile.command, law, both setpoints", "started", "law"),
    ("cycle: send_attitude_target, vehicle 1", "law", "sent0"),
    ("cycle: send_attitude_target, vehicle 2", "sent0", "sent1"),
    ("cycle: law output (tensions, errors), statistics", "sent1", "output"),
    ("cycle: supervisor (observations, rules)", "output", "supervised"),
    ("cycle: /control record (build, encode, enqueue)", "supervised", "record"),
    ("cycle: rest (result, hand-over)", "record", "done"),
    ("_cycle total", "started", "done"),
    ("PATH: frame taken -> both setpoints sent", "taken", "sent1"),
)


class RuntimeHandle(Probe):
    """The runtime, kept when it starts (for its counters at the end); in flight = supervised."""

    def __init__(self) -> None:
        self.rt: FlightRuntime | None = None

    def flight_started(self, runtime: Any) -> None:
        self.rt = runtime

    def flying(self) -> bool:
        return self.rt is not None and self.rt.sequencer.state.supervised


class StageProbe(RuntimeHandle):
    """perf_counter_ns at each hook; per in-flight cycle, the time between hooks."""

    def __init__(self, rate_hz: float) -> None:
        super().__init__()
        self.period_ns = int(1e9 / rate_hz)
        self.marks: dict[str, int] = {}
        self.arrival_ns = 0  # the frame's arrival, on perf_counter_ns
        # per stage, one value per recorded cycle (arrays: no gc-tracked objects per cycle)
        self.sums: dict[str, array.array[int]] = {
            name: array.array("q") for name, *_ in CYCLE_STAGES
        }
        self.sums["wake: receiver accepted the frame -> control loop takes it"] = array.array("q")
        self.sums["PATH: frame arrival -> both setpoints sent"] = array.array("q")
        self.ncycles = 0
        self.bg: dict[str, list[int]] = defaultdict(list)  # background work, per occurrence
        self.bg_info: dict[str, list[int]] = defaultdict(list)  # e.g. records per logger batch
        self.recent: deque[tuple[int, int, str]] = deque(maxlen=4096)  # (t0, t1, what)
        self.coalesced: list[tuple[int, int, str, int]] = []  # (t, frames, culprit, overlap ns)
        self.wakeups = 0
        self.last_frame: int | None = None
        self.t_started: int | None = None
        self.t_stopped: int | None = None
        self._t: dict[str, int] = {}
        self.hook_ns = 0.0

    # -- the cycle ---------------------------------------------------------------------------
    def frame_taken(self, obs: MocapObservation) -> None:
        t = _NS()
        m = self.marks
        m.clear()
        m["taken"] = t
        # the receiver stamps t_arrival on the flight's clock (WallClock: time.monotonic)
        self.arrival_ns = t - int((time.monotonic() - obs.t_arrival) * 1e9)
        if not self.flying():
            self.last_frame = obs.frame_number
            return
        self.wakeups += 1
        if self.last_frame is not None and obs.frame_number > self.last_frame + 1:
            k = obs.frame_number - self.last_frame
            self.coalesced.append((t, k, *self._culprit(t)))
        self.last_frame = obs.frame_number

    def frame_estimated(self) -> None:
        self.marks["estimated"] = _NS()

    def cycle_started(self) -> None:
        self.marks["started"] = _NS()

    def law_done(self) -> None:
        self.marks["law"] = _NS()

    def setpoint_sent(self, i: int) -> None:
        self.marks["sent0" if i == 0 else "sent1"] = _NS()

    def output_done(self) -> None:
        self.marks["output"] = _NS()

    def supervised(self) -> None:
        self.marks["supervised"] = _NS()

    def record_built(self) -> None:
        self.marks["record"] = _NS()

    def frame_done(self, result: CycleResult | None) -> None:
        t1 = _NS()
        m = self.marks
        m["done"] = t1
        if not self.flying() or "sent1" not in m:
            return
        if self.t_started is None:
            self.t_started = m["taken"]
        self.t_stopped = t1
        m.setdefault("record", m["supervised"])  # no flight log: no record stage
        for name, a, b in CYCLE_STAGES:
            self.sums[name].append(m[b] - m[a])
        self.sums["wake: receiver accepted the frame -> control loop takes it"].append(
            m["taken"] - self.arrival_ns
        )
        self.sums["PATH: frame arrival -> both setpoints sent"].append(m["sent1"] - self.arrival_ns)
        self.ncycles += 1
        self.recent.append((m["taken"], t1, "control cycle"))

    # -- off the cycle -------------------------------------------------------------------------
    def _bg_start(self, key: str) -> None:
        self._t[key] = _NS()

    def _bg_end(self, key: str, name: str, label: str | None) -> None:
        t0 = self._t.pop(key, None)
        if t0 is None or not self.flying():
            return
        t1 = _NS()
        self.bg[name].append(t1 - t0)
        if label is not None:
            self.recent.append((t0, t1, label))

    def watch_started(self) -> None:
        self._bg_start("watch")

    def watch_done(self) -> None:
        self._bg_end("watch", "supervisor tick (sequencer, 20 Hz)", "supervisor tick")

    def vision_started(self) -> None:
        self._bg_start("vision")

    def vision_sent(self) -> None:
        self._bg_end("vision", "vision: send_vision, per vehicle", "vision")

    def log_batch_started(self) -> None:
        self._bg_start("log")

    def log_batch_done(self, records: int) -> None:
        if self.flying() and "log" in self._t:
            self.bg_info["records per logger batch"].append(records)
        self._bg_end(
            "log", "logger thread: _write_batch, per batch", "logger thread batch (holds the GIL)"
        )

    def gc_callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._bg_start("gc")
        else:
            g = info["generation"]
            self._bg_end("gc", f"gc pause, generation {g}", f"gc gen {g}")

    def _culprit(self, t: int) -> tuple[str, int]:
        """What ran in the 1.5 periods before a frame that came after one or more skipped."""
        nothing = "nothing of the app's (not scheduled, or the source sent a burst)"
        lo = t - int(1.5 * self.period_ns)
        per: dict[str, int] = defaultdict(int)
        for t0, t1, label in reversed(self.recent):
            if t1 < lo - 50_000_000:
                break
            ov = min(t1, t) - max(t0, lo)
            if ov > 0:
                per[label] += ov
        best, best_ov = nothing, 0
        for label, ov in per.items():
            if ov > best_ov and label != "control cycle":
                best, best_ov = label, ov
        if best_ov < 200_000 and per.get("control cycle", 0) > best_ov:
            best, best_ov = "the previous control cycle (ran long)", per["control cycle"]
        if best_ov < 200_000:
            best = nothing
        return best, best_ov

    def calibrate(self) -> None:
        """The cost of one time-stamping hook (what each stage's figure carries extra)."""
        n = 20000
        t0 = _NS()
        for _ in range(n):
            self.frame_estimated()
        self.hook_ns = (_NS() - t0) / n
        self.marks.clear()

    # -- the tables --------------------------------------------------------------------------
    def stage_table(self) -> dict[str, Any]:
        n = self.ncycles
        out = []
        for name, raw in self.sums.items():
            vals = sorted(raw)
            if not vals:
                continue
            out.append(
                {
                    "stage": name,
                    "cycles": n,
                    "calls_per_cycle": 1.0,
                    "median_us": vals[n // 2] / 1e3,
                    "p90_us": vals[int(0.9 * n)] / 1e3,
                    "p99_us": vals[min(n - 1, int(0.99 * n))] / 1e3,
                    "mean_us": statistics.fmean(vals) / 1e3,
                }
            )
        span_s = ((self.t_stopped or 0) - (self.t_started or 0)) / 1e9
        bg: list[dict[str, Any]] = []
        for name, vs in self.bg.items():
            s = sorted(vs)
            bg.append(
                {
                    "stage": name,
                    "n": len(s),
                    "per_s": len(s) / span_s if span_s > 0 else float("nan"),
                    "median_us": statistics.median(s) / 1e3,
                    "p99_us": s[min(len(s) - 1, int(0.99 * len(s)))] / 1e3,
                    "max_us": s[-1] / 1e3,
                    "total_ms_per_s": sum(s) / 1e6 / span_s if span_s > 0 else float("nan"),
                }
            )
        for name, vs in self.bg_info.items():
            s = sorted(vs)
            bg.append({"stage": name, "n": len(s), "median": statistics.median(s), "max": s[-1]})
        culprits: dict[str, int] = defaultdict(int)
        for _t, _n, who, _ov in self.coalesced:
            culprits[who] += 1
        return {
            "cycles": n,
            "span_s": span_s,
            "wrapper_ns": self.hook_ns,
            "per_cycle": out,
            "background": bg,
            "wakeups": self.wakeups,
            "coalesced": len(self.coalesced),
            "coalesced_frames": sum(k - 1 for _t, k, _w, _o in self.coalesced),
            "culprits": dict(sorted(culprits.items(), key=lambda kv: -kv[1])),
        }

    def section_table(self) -> list[dict[str, Any]]:
        rows = []
        for name, raw in self.sums.items():
            s = sorted(raw)
            if not s:
                continue
            rows.append(
                {
                    "section": name,
                    "n": len(s),
                    "median_us": statistics.median(s) / 1e3,
                    "p99_us": s[min(len(s) - 1, int(0.99 * len(s)))] / 1e3,
                    "mean_us": statistics.fmean(s) / 1e3,
                }
            )
        return rows


class ProfilerProbe(RuntimeHandle):
    """cProfile on only while the control loop handles a frame in flight."""

    def __init__(self) -> None:
        super().__init__()
        self.prof = cProfile.Profile()
        self._on = False

    def frame_taken(self, obs: MocapObservation) -> None:
        if self.flying():
            self.prof.enable()
            self._on = True

    def frame_done(self, result: CycleResult | None) -> None:
        if self._on:
            self.prof.disable()
            self._on = False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mission", required=True)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--log-dir", required=True)
    ap.add_argument("--backends", nargs=2)
    ap.add_argument("--profile", choices=["sections", "stages", "cprofile"])
    ap.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="diagnostic: sys.setswitchinterval (GIL hand-over to the loop thread)",
    )
    ap.add_argument("--gc-off", action="store_true", help="diagnostic: gc.disable() after start-up")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="fly under SCHED_FIFO (flightapp fly's option)",
    )
    ap.add_argument(
        "--busy-poll",
        type=float,
        default=None,
        metavar="MS",
        help="poll from MS ms before each frame is due (flightapp fly's option)",
    )
    ap.add_argument(
        "--foxglove",
        type=int,
        default=None,
        metavar="PORT",
        help="serve the flight live on 127.0.0.1:PORT (fly --foxglove; the bench's client connects)",
    )
    args = ap.parse_args(argv)
    if args.gc_off:
        gc.disable()
    mission = load_mission(args.mission, args.set)
    probe: RuntimeHandle
    if args.profile in ("sections", "stages"):
        stages = StageProbe(mission.config.mocap.rate_hz)
        stages.calibrate()
        gc.callbacks.append(stages.gc_callback)
        probe = stages
    elif args.profile == "cprofile":
        probe = ProfilerProbe()
    else:
        probe = RuntimeHandle()
    live = None
    if args.foxglove is not None:
        from flightapp.viz.foxglove_live import FoxgloveAddress, LiveServer
        from flightapp.viz.foxglove_log import channel_specs

        live = LiveServer(
            FoxgloveAddress("127.0.0.1", args.foxglove), channel_specs(mission.vehicle_ids)
        )
    opts = LaunchOptions(
        sim=False,
        log_dir=Path(args.log_dir),
        runtime=RuntimeOptions(
            assume_yes=True,
            max_duration_s=args.seconds,
            land_timeout_s=1.0,
            connect_timeout_s=20.0,
            foxglove=live,
        ),
        backends=tuple(args.backends) if args.backends else None,
        rt_priority=args.rt_priority,
        busy_poll_s=args.busy_poll * 1e-3 if args.busy_poll is not None else None,
        # what `flightapp fly` sets, unless the diagnostic asks for another
        switch_interval_s=(
            args.switch_interval if args.switch_interval is not None else FLIGHT_SWITCH_INTERVAL_S
        ),
        probe=probe,
    )
    try:
        summary = run_flight(mission, opts)
    finally:
        if live is not None:
            live.close()
    rt = probe.rt
    assert rt is not None
    c = rt.receiver.counters
    out: dict[str, Any] = {
        "log": summary.log,
        "aborted": summary.aborted,
        "abort_reason": summary.abort_reason,
        "receiver": {
            "datagrams": c.datagrams,
            "accepted": c.accepted,
            "skipped": c.skipped,
            "stale": c.stale,
        },
        "log_dropped": rt.log_dropped,
        "foxglove_published": None if live is None else live.published,
        "cycles": rt.stats.cycles,
        # the process's CPU time (every thread: MAVSDK's too) over its wall time, start-up included
        "cpu_s": time.process_time(),
        "busy_poll": summary.busy_poll.as_json() if summary.busy_poll is not None else None,
        "wall_s": time.monotonic() - T_START,
        "events": [f"{e.t:7.2f} {e.kind.value}: {e.text}" for e in summary.events],
    }
    if isinstance(probe, StageProbe) and args.profile == "sections":
        out["sections"] = probe.section_table()
    if isinstance(probe, StageProbe) and args.profile == "stages":
        out["stages"] = probe.stage_table()
        # what a full (generation 2) collection costs in this process now: objects frozen by
        # gc.freeze (the runtime freezes them at take-off) are not walked
        tracked, frozen = len(gc.get_objects()), gc.get_freeze_count()
        t0 = time.perf_counter_ns()
        gc.collect()
        out["stages"]["full_gc"] = {
            "ms": (time.perf_counter_ns() - t0) / 1e6,
            "tracked": tracked,
            "frozen": frozen,
        }
    if isinstance(probe, ProfilerProbe):
        buf = io.StringIO()
        st = pstats.Stats(probe.prof, stream=buf)
        st.sort_stats("tottime").print_stats(25)
        out["cprofile_tottime"] = buf.getvalue()
        buf = io.StringIO()
        st = pstats.Stats(probe.prof, stream=buf)
        st.sort_stats("cumulative").print_stats(30)
        out["cprofile_cumulative"] = buf.getvalue()
    print("BENCHAPP " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
