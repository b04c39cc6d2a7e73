"""Helper of tools/bench_latency.py: the flight app in its own process, through flightapp's API.

    python tools/_benchapp.py --mission M.yaml --set PATH=VALUE ... --seconds S --log-dir DIR
                              [--backends pymavlink pymavlink] [--profile sections|stages|cprofile]
                              [--switch-interval S] [--gc-off]

Runs `flightapp.runtime.launch.run_flight` (not --sim: real UDP links and a real mocap receiver,
pointed by the --set overrides at the bench's peer) with assume_yes, ends the flight after S seconds
(RuntimeOptions.max_duration_s) and prints one line `BENCHAPP {json}`: the log path, the receiver's
counters and, with --profile, where one control cycle's time goes (in flight only):
- sections: time.perf_counter_ns around each stage, per cycle (median, p99 in microseconds);
- stages: the finer per-stage table of tools/profile_cycle.py (per cycle: the receive path, the
  wake-up, the estimator, each part of `_cycle`, each part of the two sends; off the cycle: gc
  pauses, the logger thread's batches, the vision and supervisor ticks, the links' receive
  callbacks, long loop callbacks) and what ran while frames coalesced (a skip);
- cprofile: cProfile enabled only around the in-flight estimator + `_cycle` calls; top functions.
Profiling wraps the runtime's methods from outside (nothing in flightapp is edited); the wrappers
cost ~1 us per stage, so latency figures come from runs without --profile.
"""

from __future__ import annotations

import argparse
import array
import asyncio
import cProfile
import gc
import io
import json
import pstats
import statistics
import sys
import time
from collections import defaultdict, deque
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
    PymavlinkLink.send_attitude_target = _timed(
        "link.send_attitude_target (x2)", PymavlinkLink.send_attitude_target
    )  # type: ignore[method-assign]
    MavsdkLink.send_attitude_target = _timed(
        "link.send_attitude_target (x2)", MavsdkLink.send_attitude_target
    )  # type: ignore[method-assign]
    app_mod._control_record = _timed(
        "_control_record (build the log record)", app_mod._control_record
    )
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


# ---------------------------------------------------------------------------- --profile stages
# Per cycle: each stage's time is summed over the cycle (the receive path that fed it included) and
# the table gives the median over in-flight cycles of those sums. Off the cycle: per occurrence.
_NS = time.perf_counter_ns
_WRAPPER_NS: list[float] = []  # calibrated cost of one stage wrapper (ns)


class _Stages:
    def __init__(self) -> None:
        self.period_ns = 4_000_000
        self.acc: dict[str, int] = defaultdict(int)  # the cycle being assembled
        self.cnt: dict[str, int] = defaultdict(int)
        # per stage, one value per recorded cycle (arrays: no gc-tracked objects per cycle)
        self.sums: dict[str, array.array[int]] = {}
        self.calls: dict[str, array.array[int]] = {}
        self.ncycles = 0
        self.bg: dict[str, list[int]] = defaultdict(list)  # background work, per occurrence
        self.bg_info: dict[str, list[int]] = defaultdict(list)  # e.g. records per logger batch
        self.in_cycle = False
        self.sends = 0
        self.t_rx: int | None = None  # _readable entry of the wake-up that published the frame
        self.t_put: int | None = None
        self.frames_this_read = 0
        self.t_last_read_end = 0
        # (t0, t1, label) of recent work, for what ran while frames coalesced
        self.recent: deque[tuple[int, int, str]] = deque(maxlen=4096)
        self.coalesced: list[tuple[int, int, str, int]] = []  # (t, frames, culprit, overlap ns)
        self.wakeups = 0
        self.t_started: int | None = None
        self.t_stopped: int | None = None
        self.t_cycle0 = 0

    def add(self, name: str, dt: int) -> None:
        self.acc[name] += dt
        self.cnt[name] += 1

    def push(self) -> None:
        """Close the cycle being assembled: one value per stage (0 when it did not run)."""
        for name in self.acc:
            if name not in self.sums:
                self.sums[name] = array.array("q", bytes(8 * self.ncycles))
                self.calls[name] = array.array("q", bytes(8 * self.ncycles))
        for name, arr in self.sums.items():
            arr.append(self.acc.get(name, 0))
            self.calls[name].append(self.cnt.get(name, 0))
        self.ncycles += 1
        self.acc.clear()
        self.cnt.clear()


_ST = _Stages()


def _stage(name: str, fn: Callable[..., Any], *, only_in_cycle: bool = False) -> Callable[..., Any]:
    st = _ST

    def wrapper(*a: Any, **kw: Any) -> Any:
        if only_in_cycle and not st.in_cycle:
            return fn(*a, **kw)
        t0 = _NS()
        try:
            return fn(*a, **kw)
        finally:
            st.acc[name] += _NS() - t0
            st.cnt[name] += 1

    wrapper.__wrapped__ = fn  # type: ignore[attr-defined]
    return wrapper


def _background(name: str, fn: Callable[..., Any], label: str | None = None) -> Callable[..., Any]:
    st = _ST

    def wrapper(*a: Any, **kw: Any) -> Any:
        if not _flying():
            return fn(*a, **kw)
        t0 = _NS()
        try:
            return fn(*a, **kw)
        finally:
            t1 = _NS()
            st.bg[name].append(t1 - t0)
            if label is not None:
                st.recent.append((t0, t1, label))

    return wrapper


def _patch(owner: Any, attr: str, make: Callable[[Callable[..., Any]], Callable[..., Any]]) -> None:
    fn = getattr(owner, attr, None)
    if fn is not None:
        setattr(owner, attr, make(fn))


def _calibrate() -> None:
    def nop() -> None:
        return None

    w = _stage("_calibration", nop)
    n = 20000
    t0 = _NS()
    for _ in range(n):
        nop()
    t1 = _NS()
    for _ in range(n):
        w()
    t2 = _NS()
    _WRAPPER_NS.append(max(0.0, ((t2 - t1) - (t1 - t0)) / n))
    _ST.acc.clear()
    _ST.cnt.clear()


def _install_stages(rate_hz: float) -> None:
    import asyncio.events
    import asyncio.selector_events

    from flightapp.core import model as model_mod
    from flightapp.flight import cycle as cycle_mod
    from flightapp.flight.cycle import FlightController
    from flightapp.flight.estimator import MocapEstimator
    from flightapp.flight.profile import MotionProfile
    from flightapp.links import mavsdk_link, pymavlink_link
    from flightapp.log import flightlog
    from flightapp.mocap import receiver as rx_mod
    from flightapp.runtime import app as app_mod

    st = _ST
    st.period_ns = int(1e9 / rate_hz)
    _calibrate()
    R = rx_mod.MocapReceiver

    # -- the receive path: one _readable per wake-up of the loop on the mocap socket
    readable_orig = R._readable

    def readable(self: Any) -> None:
        if not _flying():
            readable_orig(self)
            return
        t0 = _NS()
        st.frames_this_read = 0
        # the drain alone: a consumer (the control cycle, called by _readable after its drain
        # when the runtime installed one) is called here after it, in the same order
        slot = self.slot
        consumer = getattr(slot, "consumer", None)
        if consumer is not None:
            slot.consumer = None
        try:
            readable_orig(self)
        finally:
            if consumer is not None:
                slot.consumer = consumer
        t1 = _NS()
        st.add("rx: _readable (recvfrom until EAGAIN, decode, accept)", t1 - t0)
        st.wakeups += 1
        if st.frames_this_read:
            st.t_rx = t0
        if st.frames_this_read > 1:
            st.coalesced.append((t0, st.frames_this_read, *_culprit(t0)))
        st.t_last_read_end = t1
        if consumer is not None:
            consumer()

    readable.__qualname__ = "MocapReceiver._readable (with the control cycle it runs)"
    R._readable = readable  # type: ignore[method-assign]
    init_orig = R.__init__

    def init(self: Any, *a: Any, **kw: Any) -> None:
        init_orig(self, *a, **kw)
        self.decoder = _stage("rx: decode_frame", self.decoder)

    R.__init__ = init  # type: ignore[method-assign]
    accept_orig = R.accept

    def accept(self: Any, frame: Any, partial: bool = False) -> bool:
        t0 = _NS()
        ok = accept_orig(self, frame, partial)
        st.add("rx: accept (checks, poses, observation, put)", _NS() - t0)
        if ok:
            st.frames_this_read += 1
        return bool(ok)

    R.accept = accept  # type: ignore[method-assign]
    put_orig = rx_mod.NewestFrame.put

    def put(self: Any, obs: Any) -> None:
        put_orig(self, obs)
        st.t_put = _NS()

    rx_mod.NewestFrame.put = put  # type: ignore[method-assign]

    # -- the control task: wake-up, estimator, the cycle
    upd_orig = MocapEstimator.update

    def update(self: Any, *a: Any, **kw: Any) -> Any:
        t0 = _NS()
        if st.t_put is not None:
            st.add("wake: slot.put -> control cycle starts", t0 - st.t_put)
            st.t_put = None
        try:
            return upd_orig(self, *a, **kw)
        finally:
            st.add("estimator.update", _NS() - t0)

    MocapEstimator.update = update  # type: ignore[method-assign]
    MocapEstimator.estimate = _stage("estimator.estimate", MocapEstimator.estimate)  # type: ignore[method-assign]
    MotionProfile.command = _stage(
        "cycle: profile.command", MotionProfile.command, only_in_cycle=True
    )  # type: ignore[method-assign]
    MotionProfile.plan_time = _stage(
        "cycle: profile.plan_time", MotionProfile.plan_time, only_in_cycle=True
    )  # type: ignore[method-assign]
    FlightController.step = _stage("cycle: controller.step", FlightController.step)  # type: ignore[method-assign]
    _patch(
        FlightController,
        "step_setpoints",
        lambda f: _stage("cycle: controller.step_setpoints (law, setpoints)", f),
    )
    _patch(
        FlightController,
        "step_finish",
        lambda f: _stage("cycle: controller.step_finish (tensions, errors)", f),
    )
    _patch(cycle_mod, "control_law", lambda f: _stage("step: control_law (eqs. 11-15)", f))
    _patch(cycle_mod, "force_to_setpoint", lambda f: _stage("step: force_to_setpoint (x2)", f))
    _patch(model_mod, "tensions", lambda f: _stage("step: model.tensions", f, only_in_cycle=True))
    _patch(cycle_mod, "_tensions", lambda f: _stage("step: model.tensions", f, only_in_cycle=True))

    for L in (pymavlink_link.PymavlinkLink, mavsdk_link.MavsdkLink):
        sat_orig = L.send_attitude_target

        def send(self: Any, sp: Any, _orig: Callable[..., Any] = sat_orig) -> None:
            t0 = _NS()
            _orig(self, sp)
            t1 = _NS()
            st.add("cycle: send_attitude_target (x2)", t1 - t0)
            if st.in_cycle:
                st.sends += 1
                if st.sends == 2:
                    if st.t_rx is not None:
                        st.add("PATH: _readable entry -> both setpoints sent", t1 - st.t_rx)
                    st.add("PATH: _cycle entry -> both setpoints sent", t1 - st.t_cycle0)

        L.send_attitude_target = send  # type: ignore[method-assign]
    mav_mod = pymavlink_link.mavlink
    _patch(
        mav_mod.MAVLink,
        "set_attitude_target_encode",
        lambda f: _stage("send: pymavlink encode (message object)", f, only_in_cycle=True),
    )
    _patch(
        mav_mod.MAVLink_set_attitude_target_message,
        "pack",
        lambda f: _stage("send: pymavlink pack (struct, crc, sign)", f, only_in_cycle=True),
    )
    _patch(
        pymavlink_link.PymavlinkLink,
        "_pack_attitude_target",
        lambda f: _stage(
            "send: pack SET_ATTITUDE_TARGET (struct, crc, sign)", f, only_in_cycle=True
        ),
    )
    _patch(
        mavsdk_link.MavsdkLink,
        "_send",
        lambda f: _stage(
            "send: mavsdk MavlinkDirect send_message (json, C++)", f, only_in_cycle=True
        ),
    )
    _patch(
        flightlog.TlogWriter, "write", lambda f: _stage("send: tlog.write", f, only_in_cycle=True)
    )
    _patch(
        asyncio.selector_events._SelectorDatagramTransport,
        "sendto",
        lambda f: _stage("send: transport.sendto (incl. the syscall)", f, only_in_cycle=True),
    )
    _patch(
        app_mod.FlightRuntime,
        "_supervise",
        lambda f: _stage("cycle: _supervise", f, only_in_cycle=True),
    )
    _patch(
        app_mod.FlightRuntime,
        "_observations",
        lambda f: _stage("supervise: _observations", f, only_in_cycle=True),
    )
    from flightapp.safety.supervisor import Supervisor

    Supervisor.update = _stage(
        "supervise: supervisor.update (rules)", Supervisor.update, only_in_cycle=True
    )  # type: ignore[method-assign]
    app_mod._control_record = _stage("cycle: _control_record (log record)", app_mod._control_record)
    _patch(app_mod, "_control_payload", lambda f: _stage("cycle: _control_record (log record)", f))
    enc = getattr(flightlog.FlightLogWriter, "encode", None)
    if enc is not None:
        flightlog.FlightLogWriter.encode = staticmethod(  # type: ignore[method-assign,assignment]
            _stage("cycle: encode the /control record (JSON)", enc, only_in_cycle=True)
        )
    app_mod.FlightRuntime.record = _stage(
        "cycle: runtime.record (enqueue)", app_mod.FlightRuntime.record, only_in_cycle=True
    )  # type: ignore[method-assign]

    cyc_orig = app_mod.FlightRuntime._cycle

    def cycle(self: Any, t: float, est: Any, obs: Any) -> None:
        if not _flying():
            cyc_orig(self, t, est, obs)
            st.acc.clear()
            st.cnt.clear()
            return
        if st.t_started is None:
            st.t_started = _NS()
        t0 = _NS()
        st.t_cycle0 = t0
        st.in_cycle = True
        st.sends = 0
        try:
            cyc_orig(self, t, est, obs)
        finally:
            st.in_cycle = False
            t1 = _NS()
            st.add("_cycle total", t1 - t0)
            st.recent.append((t0, t1, "control cycle"))
            st.push()
            st.t_rx = None
            st.t_stopped = t1

    app_mod.FlightRuntime._cycle = cycle  # type: ignore[method-assign]

    # -- off the cycle
    app_mod.FlightRuntime._write_batch = _logger_batch(app_mod.FlightRuntime._write_batch)  # type: ignore[method-assign]
    _patch(
        flightlog.FlightLogWriter,
        "write",
        lambda f: _background("logger thread: FlightLogWriter.write, per record", f),
    )
    _patch(
        flightlog.FlightLogWriter,
        "flush",
        lambda f: _background("logger thread: MCAP chunk flush (zstd)", f),
    )
    _patch(
        flightlog,
        "encode_control",
        lambda f: _background("logger thread: build + JSON of a /control record", f),
    )
    _patch(
        app_mod.FlightRuntime,
        "_watch",
        lambda f: _background("supervisor tick (_watch, 20 Hz)", f, "supervisor tick"),
    )
    for L in (pymavlink_link.PymavlinkLink, mavsdk_link.MavsdkLink):
        _patch(
            L, "send_vision", lambda f: _background("vision: send_vision, per vehicle", f, "vision")
        )
    _patch(
        pymavlink_link.PymavlinkLink,
        "_on_datagram",
        lambda f: _background("link rx: _on_datagram (parse, status), per datagram", f, "link rx"),
    )
    _patch(
        mavsdk_link.MavsdkLink,
        "_on_message",
        lambda f: _background("link rx: _on_message (json, status), per message", f, "link rx"),
    )

    # gc pauses (any generation), with the time they happened
    gc_t0: list[int] = [0]

    def gc_cb(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            gc_t0[0] = _NS()
        elif _flying():
            t1 = _NS()
            st.bg[f"gc pause, generation {info['generation']}"].append(t1 - gc_t0[0])
            st.recent.append((gc_t0[0], t1, f"gc gen {info['generation']}"))

    gc.callbacks.append(gc_cb)

    # every loop callback longer than 0.3 ms, named, for the coalesced-frame attribution
    run_orig = asyncio.events.Handle._run

    def run(self: Any) -> None:
        t0 = _NS()
        run_orig(self)
        t1 = _NS()
        if t1 - t0 > 300_000 and _flying():
            st.recent.append((t0, t1, "loop: " + _callback_name(self._callback)))

    asyncio.events.Handle._run = run  # type: ignore[method-assign]


def _callback_name(cb: Any) -> str:
    owner = getattr(cb, "__self__", None)
    if isinstance(owner, asyncio.Task):
        name = owner.get_name()
        if name.startswith("Task-"):  # unnamed: say what it runs
            name = "<" + str(getattr(owner.get_coro(), "__qualname__", "?")) + ">"
        return f"task {name}"
    return str(getattr(cb, "__qualname__", type(cb).__name__))


def _logger_batch(fn: Callable[..., Any]) -> Callable[..., Any]:
    st = _ST

    def wrapper(self: Any, batch: list[Any]) -> None:
        if not _flying():
            fn(self, batch)
            return
        t0 = _NS()
        fn(self, batch)
        t1 = _NS()
        st.bg["logger thread: _write_batch, per batch"].append(t1 - t0)
        st.bg_info["records per logger batch"].append(len(batch))
        st.recent.append((t0, t1, "logger thread batch (holds the GIL)"))

    return wrapper


def _culprit(t: int) -> tuple[str, int]:
    """What ran in the 1.5 periods before a wake-up that found two or more frames queued."""
    lo = t - int(1.5 * _ST.period_ns)
    best, best_ov = "nothing of the app's (not scheduled, or the source sent a burst)", 0
    per: dict[str, int] = defaultdict(int)
    for t0, t1, label in reversed(_ST.recent):
        if t1 < lo - 50_000_000:
            break
        ov = min(t1, t) - max(t0, lo)
        if ov > 0:
            per[label] += ov
    for label, ov in per.items():
        if ov > best_ov and label != "control cycle":
            best, best_ov = label, ov
    if best_ov < 200_000 and per.get("control cycle", 0) > best_ov:
        best, best_ov = "the previous control cycle (ran long)", per["control cycle"]
    if best_ov < 200_000:
        best = "nothing of the app's (not scheduled, or the source sent a burst)"
    return best, best_ov


# derived per-cycle stages: parent minus its measured children
_DERIVED = (
    (
        "rx: recvfrom loop, allowlist, counters (rest)",
        "rx: _readable (recvfrom until EAGAIN, decode, accept)",
        ("rx: decode_frame", "rx: accept (checks, poses, observation, put)"),
    ),
    (
        "step: rest (z, copies, integrators, errors, CycleOutput)",
        "cycle: controller.step",
        ("step: control_law (eqs. 11-15)", "step: force_to_setpoint (x2)", "step: model.tensions"),
    ),
    (
        "step: rest (z, copies, integrators)",
        "cycle: controller.step_setpoints (law, setpoints)",
        ("step: control_law (eqs. 11-15)", "step: force_to_setpoint (x2)"),
    ),
    (
        "step: rest (cable lengths, errors, CycleOutput)",
        "cycle: controller.step_finish (tensions, errors)",
        ("step: model.tensions",),
    ),
    (
        "send: rest (counters, time_boot_ms, q floats)",
        "cycle: send_attitude_target (x2)",
        (
            "send: pymavlink encode (message object)",
            "send: pymavlink pack (struct, crc, sign)",
            "send: pack SET_ATTITUDE_TARGET (struct, crc, sign)",
            "send: mavsdk MavlinkDirect send_message (json, C++)",
            "send: tlog.write",
            "send: transport.sendto (incl. the syscall)",
        ),
    ),
    (
        "supervise: rest (deadline, decision, events)",
        "cycle: _supervise",
        ("supervise: _observations", "supervise: supervisor.update (rules)"),
    ),
    (
        "cycle: rest (phase, stats, latency bookkeeping)",
        "_cycle total",
        (
            "cycle: profile.command",
            "cycle: controller.step",
            "cycle: send_attitude_target (x2)",
            "cycle: controller.step_setpoints (law, setpoints)",
            "cycle: controller.step_finish (tensions, errors)",
            "cycle: _supervise",
            "cycle: _control_record (log record)",
            "cycle: profile.plan_time",
            "cycle: encode the /control record (JSON)",
            "cycle: runtime.record (enqueue)",
        ),
    ),
)


def _stage_table() -> dict[str, Any]:
    st = _ST
    n = st.ncycles
    sums: dict[str, list[int]] = {k: list(v) for k, v in st.sums.items()}
    for name, parent, children in _DERIVED:
        if parent in sums:
            kids = [sums[c] for c in children if c in sums]
            sums[name] = [v - sum(k[j] for k in kids) for j, v in enumerate(sums[parent])]
    out = []
    for name, raw in sums.items():
        vals = sorted(raw)
        calls = sum(st.calls[name]) if name in st.calls else 0
        out.append(
            {
                "stage": name,
                "cycles": n,
                "calls_per_cycle": calls / n if n else 0.0,
                "median_us": vals[n // 2] / 1e3 if n else float("nan"),
                "p90_us": vals[int(0.9 * n)] / 1e3 if n else float("nan"),
                "p99_us": vals[min(n - 1, int(0.99 * n))] / 1e3 if n else float("nan"),
                "mean_us": statistics.fmean(vals) / 1e3 if n else float("nan"),
            }
        )
    span_s = ((st.t_stopped or 0) - (st.t_started or 0)) / 1e9
    bg = []
    for name, vals in st.bg.items():
        s = sorted(vals)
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
    for name, vals in st.bg_info.items():
        s = sorted(vals)
        bg.append({"stage": name, "n": len(s), "median": statistics.median(s), "max": s[-1]})
    culprits: dict[str, int] = defaultdict(int)
    for _t, _n, who, _ov in st.coalesced:
        culprits[who] += 1
    return {
        "cycles": n,
        "span_s": span_s,
        "wrapper_ns": _WRAPPER_NS[0] if _WRAPPER_NS else None,
        "per_cycle": out,
        "background": bg,
        "wakeups": st.wakeups,
        "coalesced": len(st.coalesced),
        "coalesced_frames": sum(k - 1 for _t, k, _w, _o in st.coalesced),
        "culprits": dict(sorted(culprits.items(), key=lambda kv: -kv[1])),
    }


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
    ap.add_argument("--profile", choices=["sections", "stages", "cprofile"])
    ap.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="diagnostic: sys.setswitchinterval (GIL hand-over to the loop thread)",
    )
    ap.add_argument("--gc-off", action="store_true", help="diagnostic: gc.disable() after start-up")
    ap.add_argument(
        "--rt-priority", type=int, default=None, help="fly under SCHED_FIFO (flightapp fly's option)"
    )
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
    if args.profile == "stages":
        _install_stages(mission.config.mocap.rate_hz)
    opts = LaunchOptions(
        sim=False,
        log_dir=Path(args.log_dir),
        runtime=RuntimeOptions(
            assume_yes=True, max_duration_s=args.seconds, land_timeout_s=1.0, connect_timeout_s=20.0
        ),
        backends=tuple(args.backends) if args.backends else None,
        rt_priority=args.rt_priority,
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
    if args.profile == "stages":
        out["stages"] = _stage_table()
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
