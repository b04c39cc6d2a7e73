"""Helper of tools/bench_latency.py: the flight app in its own process, through flightapp's API.

    python tools/_benchapp.py --mission M.yaml --set PATH=VALUE ... --seconds S --log-dir DIR
                              [--backends pymavlink pymavlink] [--profile sections|cprofile]
                      [--switch-interval S] [--gc-off]

Runs `flightapp.runtime.launch.run_flight` (not --sim: real UDP links and a real mocap receiver,
pointed by the --set overrides at the bench's peer) with assume_yes, ends the flight after S seconds
(RuntimeOptions.max_duration_s) and prints one line `BENCHAPP {json}`: the log path, the receiver's
counters and, with --profile, where one control cycle's time goes (in flight only):
- sections: time.perf_counter_ns around each stage, per cycle (median, p99 in microseconds);
- cprofile: cProfile enabled only around the in-flight estimator + `_cycle` calls; top functions.
Profiling wraps the runtime's methods from outside (nothing in flightapp is edited); the wrappers
cost ~1 us per stage, so latency figures come from runs without --profile.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import json
import pstats
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightapp.config import load_mission
from flightapp.runtime.app import FlightRuntime, RuntimeOptions
from flightapp.runtime.launch import LaunchOptions, run_flight

_RT: list[FlightRuntime] = []
_SECTIONS: dict[str, list[int]] = defaultdict(list)
_RX_T: dict[int, int] = {}  # receiver seq -> perf_counter_ns at datagram_received entry
_PROF: list[cProfile.Profile] = []


def _flying() -> bool:
    return bool(_RT) and _RT[0].state.flying and not _RT[0].state.aborted


def _timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*a: Any, **kw: Any) -> Any:
        if not _flying():
            return fn(*a, **kw)
        t0 = time.perf_counter_ns()
        try:
            return fn(*a, **kw)
        finally:
            _SECTIONS[name].append(time.perf_counter_ns() - t0)

    return wrapper


def _install_sections() -> None:
    from flightapp.flight.cycle import FlightController
    from flightapp.flight.estimator import MocapEstimator
    from flightapp.flight.profile import MotionProfile
    from flightapp.links.mavsdk_link import MavsdkLink
    from flightapp.links.pymavlink_link import PymavlinkLink
    from flightapp.mocap.receiver import MocapReceiver
    from flightapp.runtime import app as app_mod

    rx_orig = MocapReceiver.datagram_received

    def rx(self: MocapReceiver, data: bytes, addr: tuple[str | int, ...]) -> None:
        t0 = time.perf_counter_ns()
        rx_orig(self, data, addr)
        if _flying():
            _SECTIONS["receiver.datagram_received (decode, put)"].append(
                time.perf_counter_ns() - t0
            )
            obs = self.slot.peek()
            if obs is not None:
                _RX_T[obs.seq] = t0
                if len(_RX_T) > 4096:
                    for s in list(_RX_T)[:2048]:
                        del _RX_T[s]

    MocapReceiver.datagram_received = rx  # type: ignore[method-assign]
    MocapEstimator.update = _timed("estimator.update", MocapEstimator.update)  # type: ignore[method-assign]
    MocapEstimator.estimate = _timed("estimator.estimate", MocapEstimator.estimate)  # type: ignore[method-assign]
    MotionProfile.command = _timed("profile.command", MotionProfile.command)  # type: ignore[method-assign]
    FlightController.step = _timed("controller.step (eqs. 11-15, setpoints)", FlightController.step)  # type: ignore[method-assign]
    PymavlinkLink.send_attitude_target = _timed("link.send_attitude_target (x2)", PymavlinkLink.send_attitude_target)  # type: ignore[method-assign]
    MavsdkLink.send_attitude_target = _timed("link.send_attitude_target (x2)", MavsdkLink.send_attitude_target)  # type: ignore[method-assign]
    app_mod._control_record = _timed("_control_record (build the log record)", app_mod._control_record)
    FlightRuntime.record = _timed("runtime.record (enqueue)", FlightRuntime.record)  # type: ignore[method-assign]

    cyc_orig = FlightRuntime._cycle

    def cycle(self: FlightRuntime, t: float, est: Any, obs: Any) -> None:
        if not _flying():
            cyc_orig(self, t, est, obs)
            return
        t0 = time.perf_counter_ns()
        t_rx = _RX_T.get(obs.seq)
        if t_rx is not None:
            _SECTIONS["wake: datagram_received -> _cycle start"].append(t0 - t_rx)
        cyc_orig(self, t, est, obs)
        t1 = time.perf_counter_ns()
        _SECTIONS["_cycle total"].append(t1 - t0)
        if t_rx is not None:
            _SECTIONS["datagram_received entry -> setpoints sent"].append(t1 - t_rx)

    FlightRuntime._cycle = cycle  # type: ignore[method-assign]


def _install_cprofile() -> None:
    from flightapp.flight.estimator import MocapEstimator

    prof = cProfile.Profile()
    _PROF.append(prof)

    def profiled(fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*a: Any, **kw: Any) -> Any:
            if not _flying():
                return fn(*a, **kw)
            prof.enable()
            try:
                return fn(*a, **kw)
            finally:
                prof.disable()

        return wrapper

    MocapEstimator.update = profiled(MocapEstimator.update)  # type: ignore[method-assign]
    MocapEstimator.estimate = profiled(MocapEstimator.estimate)  # type: ignore[method-assign]
    FlightRuntime._cycle = profiled(FlightRuntime._cycle)  # type: ignore[method-assign]


def _capture_runtime() -> None:
    init = FlightRuntime.__init__

    def capture(self: FlightRuntime, *a: Any, **kw: Any) -> None:
        init(self, *a, **kw)
        _RT.append(self)

    FlightRuntime.__init__ = capture  # type: ignore[method-assign]


def _section_table() -> list[dict[str, Any]]:
    rows = []
    for name, vals in _SECTIONS.items():
        if not vals:
            continue
        s = sorted(vals)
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mission", required=True)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--log-dir", required=True)
    ap.add_argument("--backends", nargs=2)
    ap.add_argument("--profile", choices=["sections", "cprofile"])
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="diagnostic: sys.setswitchinterval (GIL hand-over to the loop thread)")
    ap.add_argument("--gc-off", action="store_true", help="diagnostic: gc.disable() after start-up")
    args = ap.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    if args.gc_off:
        gc.disable()
    _capture_runtime()
    if args.profile == "sections":
        _install_sections()
    elif args.profile == "cprofile":
        _install_cprofile()
    mission = load_mission(args.mission, args.set)
    opts = LaunchOptions(
        sim=False,
        log_dir=Path(args.log_dir),
        runtime=RuntimeOptions(
            assume_yes=True, max_duration_s=args.seconds, land_timeout_s=1.0, connect_timeout_s=20.0
        ),
        backends=tuple(args.backends) if args.backends else None,
    )
    summary = run_flight(mission, opts)
    rt = _RT[0]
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
        "cycles": rt.stats.cycles,
        "events": [f"{e.t:7.2f} {e.kind.value}: {e.text}" for e in summary.events],
    }
    if args.profile == "sections":
        out["sections"] = _section_table()
    if args.profile == "cprofile":
        buf = io.StringIO()
        st = pstats.Stats(_PROF[0], stream=buf)
        st.sort_stats("tottime").print_stats(25)
        out["cprofile_tottime"] = buf.getvalue()
        buf = io.StringIO()
        st = pstats.Stats(_PROF[0], stream=buf)
        st.sort_stats("cumulative").print_stats(30)
        out["cprofile_cumulative"] = buf.getvalue()
    print("BENCHAPP " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
