"""The flight-execution application: one asyncio program, one task per concern (TaskGroup).

This module is the wiring: it maps the mission onto the runtime's parts, and says who talks to
whom. The parts, one module each:
- sequencer.py: the flight's state machine (connect -> preflight -> confirm -> arm -> the motion
  profile -> land -> disarm), the operator's commands, the safe end
- checks.py: preflight orchestration (the measurements; the pure checks are flightapp.safety's)
- control.py: the control loop: newest frame -> estimator -> law -> both setpoints, a typed
  result per cycle
- supervision.py: the supervisor's observations (a pure function of a cycle's result, the links,
  the phase and the time) and its decisions carried out
- projections.py: what observers see (safety state, snapshot, summary)
- probe.py: the instrumentation seam (the log's records are flightapp.log.records)

Tasks, started and cancelled together: one per vehicle link (receive, heartbeats); control;
vision (each vehicle's mocap pose to its autopilot, right after a cycle); logger (a bounded queue
of records into the MCAP file, in a worker thread); operator; the control socket (when asked);
the sequencer, whose end ends the app.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightapp import frames
from flightapp.clock import Clock
from flightapp.config.limits import limits_from_mission
from flightapp.config.linkbudget import link_budgets
from flightapp.config.loader import Mission
from flightapp.flight.cycle import FlightController, VehicleLimits
from flightapp.flight.estimator import (
    FREEZE_FRAMES_LIVE,
    MocapEstimator,
    MocapGate,
    StateEstimate,
)
from flightapp.flight.profile import MotionProfile, Phase, ProfileTiming
from flightapp.links.base import VehicleLink
from flightapp.log.flightlog import FlightLogWriter
from flightapp.log.records import (
    ControlRecord,
    FlightRecord,
    GateRecord,
    control_record,
    event_record,
    monitor_record,
    summary_record,
)
from flightapp.mavlink.budget import VISION_RATE_HZ
from flightapp.mavlink.modes import Flavour
from flightapp.mocap.receiver import MocapReceiver
from flightapp.runtime import projections
from flightapp.runtime.checks import Preflight
from flightapp.runtime.control import ControlLoop, CycleResult, Verdicts
from flightapp.runtime.events import EventKind, FlightEnd, FlightEvent, FlightStats, FlightSummary
from flightapp.runtime.linkstats import LinkMeter
from flightapp.runtime.monitor import EndMonitor, fastest
from flightapp.runtime.operator import CommandInbox, OperatorCommand
from flightapp.runtime.probe import NULL_PROBE, Probe
from flightapp.runtime.sequencer import (
    FlightState,
    SequencedVehicle,
    Sequencer,
    SequencerOptions,
)
from flightapp.runtime.snapshot import FlightSnapshot
from flightapp.runtime.supervision import Geometry, SupervisorFeed, observe
from flightapp.safety.supervisor import Observations, Supervisor

__all__ = [
    "FlightOver",
    "FlightRuntime",
    "RuntimeOptions",
    "default_log_path",
]

if TYPE_CHECKING:
    from flightapp.viz.foxglove_log import FoxgloveSink

log = logging.getLogger(__name__)


class FlightOver(Exception):
    """Raised by the sequencer's task to end the TaskGroup once the flight reached its end state."""


@dataclass(frozen=True, slots=True)
class RuntimeOptions:
    assume_yes: bool = False  # skip the operator's confirmation (SITL tests only)
    control_rate_hz: float | None = None  # None: run at the mocap rate
    connect_timeout_s: float = 15.0
    mocap_timeout_s: float = 5.0
    vision_rate_hz: float = VISION_RATE_HZ  # the link budget counts it (mavlink.budget)
    land_timeout_s: float = 30.0
    max_duration_s: float | None = None  # hard cap on the whole flight (SITL tests)
    confirm: Callable[[str], Awaitable[bool]] | None = None  # asks the operator; None: stdin prompt
    control_socket: Path | None = None  # local IPC for `flightapp abort` / `monitor` (None: off)
    confirm_via_inbox: bool = (
        False  # take-off confirmed by a CONFIRM command (dashboard), not stdin
    )
    foxglove: FoxgloveSink | None = None  # the live server (viz.foxglove_live), started by the CLI
    foxglove_rate_hz: float = 20.0  # the 3D channels' rate, in the log and live [Hz of log time]
    # the log's batches in a worker thread (real time: the loop goes on meanwhile); False on
    # lockstep time (launch sets it), where the thread's completion would wake the loop at a
    # wall-clock moment: asyncio then runs timers within its 1 ns resolution of that moment
    # early, and two runs of one flight differed in the last bits of the frames' times, then
    # more (measured: identical estimator inputs over 3 runs without the thread, not with it)
    log_in_thread: bool = True


class FlightRuntime:
    def __init__(
        self,
        mission: Mission,
        clock: Clock,
        links: tuple[VehicleLink, VehicleLink],
        receiver: MocapReceiver,
        flight_log: FlightLogWriter | None,
        options: RuntimeOptions,
        inbox: CommandInbox | None = None,
        timing: ProfileTiming | None = None,
        probe: Probe = NULL_PROBE,
    ) -> None:
        self.mission = mission
        self.clock = clock
        self.receiver = receiver
        self.log = flight_log
        self.opt = options
        self.inbox = inbox or CommandInbox()
        self.probe = probe
        ids = mission.vehicle_ids
        vcfg = mission.config.vehicles
        self.vehicles = (
            SequencedVehicle(ids[0], links[0], Flavour(vcfg[0].link.flavour)),
            SequencedVehicle(ids[1], links[1], Flavour(vcfg[1].link.flavour)),
        )
        self.params = mission.system_params()
        self.ctrl_cfg = mission.controller_config()
        max_tilt = math.radians(mission.config.safety.max_tilt_deg)
        tms = mission.thrust_models()
        self.limits = (VehicleLimits(tms[0], max_tilt), VehicleLimits(tms[1], max_tilt))
        rate = mission.config.mocap.rate_hz
        self.mocap_rate = rate
        self.estimator = MocapEstimator(
            rate_hz=rate, gate=MocapGate(freeze_frames=FREEZE_FRAMES_LIVE)
        )
        self.controller = FlightController(self.ctrl_cfg, self.limits)
        traj, end = mission.trajectory()
        self.profile = MotionProfile(
            self.params, traj, end, timing or ProfileTiming(), m_hat=self.ctrl_cfg.m_hat
        )
        self.stats = FlightStats()
        self.events: list[FlightEvent] = []
        self._t0 = clock.now()
        self._log_q: asyncio.Queue[tuple[str, float, Any]] = asyncio.Queue(maxsize=20000)
        self.log_dropped = 0
        self.control_server: Any = None  # flightapp.runtime.ipc.ControlServer while serving
        self._write_in_flight: asyncio.Future[None] | None = None
        lim = limits_from_mission(mission).supervisor
        self.tension_limits = (lim.tension_min_n, lim.tension_max_n)
        self.supervisor = Supervisor(lim)
        self.link_meter = LinkMeter(link_budgets(mission.config))  # /link at 1 Hz (linkstats.py)
        if (
            flight_log is not None
        ):  # the Foxglove 3D channels, into the same file (docs/foxglove.md)
            from flightapp.viz.foxglove_log import attach_to_log, scene_geometry

            attach_to_log(
                flight_log,
                scene_geometry(mission, self.tension_limits),
                options.foxglove,
                options.foxglove_rate_hz,
            )

        # -- who talks to whom ----------------------------------------------------------------
        links2 = (self.vehicles[0].link, self.vehicles[1].link)
        self.control = ControlLoop(
            clock,
            receiver,
            self.estimator,
            self.controller,
            self.profile,
            links2,
            self.limits,
            self.stats,
            lambda: self.sequencer.state,
            options.control_rate_hz,
            probe,
        )
        self.preflight = Preflight(
            mission,
            clock,
            receiver,
            self.vehicles,
            self.limits,
            rate,
            options.mocap_timeout_s,
            self._latest_estimate,
            self.event,
        )
        self.sequencer = Sequencer(
            clock,
            self.vehicles,
            self.profile,
            self.supervisor,
            SequencerOptions(
                connect_timeout_s=options.connect_timeout_s,
                land_timeout_s=options.land_timeout_s,
                assume_yes=options.assume_yes,
                confirm_via_inbox=options.confirm_via_inbox,
                confirm=options.confirm,
                prompt=f"Mission {mission.name!r}: preflight passed. Type 'fly' to arm both "
                "vehicles and take off: ",
            ),
            self.event,
            self._run_preflight,
            self._latest_estimate,
            self._watch,
            fastest=lambda: fastest(self._latest_estimate()),
        )
        self.feed = SupervisorFeed(
            self.supervisor,
            self.profile,
            self._t0,
            options.max_duration_s,
            self.event,
            self.sequencer.abort,
        )
        self._geometry = Geometry(self.params, (self.vehicles[0].vid, self.vehicles[1].vid))
        self.control.on_phase = self._phase_event
        self.control.on_reacquired = self._note_reacquired
        self.control.supervise = self._supervise_cycle
        # every cycle that sent builds its /control record: the log stores it, and the live
        # snapshot shows it through the same view as a replay (runtime.snapshot.cycle_view)
        self.control.on_record = self._record_cycle
        self.last_record: ControlRecord | None = None
        # after the control stopped: each frame to /monitor until at rest (runtime.monitor)
        self.end_monitor = EndMonitor()
        self.control.on_monitor = self._record_monitor

    # -- events and records ---------------------------------------------------------------
    @property
    def t0(self) -> float:
        """The flight's start on the injected clock: event times are relative to it."""
        return self._t0

    def t_rel(self) -> float:
        return self.clock.now() - self._t0

    def event(self, kind: EventKind, text: str) -> None:
        # the profile's transitions first: an event of the sequencer (the hand-over) or the end
        # may come before the next control cycle would have announced them
        self.control.flush_transitions()
        self._append_event(kind, text)

    def _append_event(self, kind: EventKind, text: str) -> None:
        ev = FlightEvent(self.t_rel(), kind, text)
        self.events.append(ev)
        (log.warning if kind is EventKind.FAULT else log.info)(
            "[%7.2f] %s: %s", ev.t, kind.value, text
        )
        self.record("/event", event_record(ev))

    def record(self, topic: str, payload: Any) -> None:
        if self.log is None:
            return
        try:
            self._log_q.put_nowait((topic, self.t_rel(), payload))
        except asyncio.QueueFull:
            self.log_dropped += 1

    # -- the program --------------------------------------------------------------------------
    async def run(self) -> FlightSummary:
        self.probe.flight_started(self)
        # what a replay needs to show the flight as it was (docs/flight-log.md)
        v0, v1 = self.vehicles
        cables = self.params.vehicles[0].cable_length, self.params.vehicles[1].cable_length
        self.record(
            "/flight",
            FlightRecord(
                mission=self.mission.name,
                vehicle_ids=(v0.vid, v1.vid),
                backends=(v0.link.settings.backend.value, v1.link.settings.backend.value),
                flavours=(v0.flavour.value, v1.flavour.value),
                tension_limits_n=self.tension_limits,
                bar_mass_config_kg=self.params.m,
                m_hat_kg=self.ctrl_cfg.m_hat,
                cable_lengths_m=cables,
            ),
        )
        try:
            async with asyncio.TaskGroup() as tg:
                for v in self.vehicles:
                    tg.create_task(v.link.run(), name=f"link-{v.vid}")
                tg.create_task(self.control.run(), name="control")
                tg.create_task(self._vision_task(), name="vision")
                tg.create_task(self._logger_task(), name="logger")
                tg.create_task(self._operator_task(), name="operator")
                tg.create_task(self._sequencer_task(), name="sequencer")
                if self.opt.control_socket is not None:
                    from flightapp.runtime.ipc import ControlServer

                    self.control_server = ControlServer(
                        self.opt.control_socket, self.snapshot, self.inbox, self.clock
                    )
                    tg.create_task(self.control_server.serve(), name="control-socket")
        except* FlightOver:
            pass
        finally:
            await self._drain_log()
        return self._summary()

    async def _sequencer_task(self) -> None:
        await self.sequencer.run()
        if self.control_server is not None:
            # the final snapshot (outcome, reason, last events, armed flags) reaches every
            # observer before the TaskGroup closes the socket
            await self.control_server.finish()
        raise FlightOver

    async def _operator_task(self) -> None:
        while True:
            cmd: OperatorCommand = await self.inbox.get()
            self.event(EventKind.COMMAND, f"{cmd.command.value} (from {cmd.source})")
            await self.sequencer.command(cmd)

    async def _run_preflight(self) -> list[str]:
        outcome = await self.preflight.run()
        self.control.yaw_offsets = outcome.yaw_offsets
        self.controller.yaw_offsets = outcome.yaw_offsets
        return outcome.failures

    def _latest_estimate(self) -> StateEstimate | None:
        res = self.control.latest
        return res.est if res is not None else None

    # -- the supervisor, from the cycle and from the sequencer's tick -------------------------
    def _observations(self, result: CycleResult | None, now: float) -> Observations | None:
        st = self.sequencer.state
        phase = self.profile.phase
        return observe(
            result,
            (self.vehicles[0].link.status(), self.vehicles[1].link.status()),
            (self.vehicles[0].attitude_mode_seen, self.vehicles[1].attitude_mode_seen),
            phase,
            st.flying and phase is not Phase.LANDED,
            (self.profile.ground_height(0), self.profile.ground_height(1)),
            self._geometry,
            now,
        )

    def _supervise(self, result: CycleResult | None, now: float) -> None:
        if not self.sequencer.state.supervised:
            return
        self.feed.tick(now, lambda: self._observations(result, now))

    def _supervise_cycle(self, result: CycleResult) -> None:
        self._supervise(result, result.t)

    def _watch(self, now: float) -> None:
        """The supervisor's tick outside the control loop: what only shows when cycles stop."""
        probe = self.probe
        probe.watch_started()
        self._supervise(self.control.latest, now)
        probe.watch_done()

    # -- what the control loop reports -----------------------------------------------------
    def _phase_event(self, phase: Phase, why: str) -> None:
        self._append_event(EventKind.PHASE, f"{phase.value}: {why}")

    def _note_reacquired(self, verdicts: Verdicts) -> None:
        names = (self.receiver.bodies.bar, *self.receiver.bodies.vehicles)
        for name, v in zip(names, verdicts, strict=True):
            if v == "reacquired":
                self.event(EventKind.FAULT, f"mocap: {name} jumped; re-acquired at its new pose")

    def _record_cycle(self, r: CycleResult) -> None:
        assert r.setpoints is not None
        assert r.latency is not None
        profile = self.profile
        out = r.output if r.command is not None else None  # this cycle's law output only
        rec = control_record(
            r.t, profile.phase, r.obs, r.est, r.command, out, r.setpoints, r.latency,
            profile.plan_time(r.t),
        )  # fmt: skip
        self.last_record = rec
        if self.log is not None:
            self.record("/control", self.log.encode(rec))

    def _record_monitor(self, r: CycleResult, state: FlightState) -> None:
        self.end_monitor.add(r.est)
        if self.log is not None:
            statuses = (self.vehicles[0].link.status(), self.vehicles[1].link.status())
            rec = monitor_record(r.t, state.value, r.obs, r.est, statuses)
            self.record("/monitor", self.log.encode(rec))

    def _end(self) -> FlightEnd | None:
        """How the flight ended (None: nothing armed, nothing to measure)."""
        at_rest = self.sequencer.at_rest
        if at_rest is None:
            return None
        last = self.last_record
        ref = last.ref.p if last is not None and last.ref is not None else None
        return self.end_monitor.finish(at_rest, self.t_rel(), ref)

    # -- tasks -------------------------------------------------------------------------------
    async def _vision_task(self) -> None:
        """At vision_rate_hz, each vehicle's newest mocap pose to its autopilot, sent right after
        a control cycle: the loop then has most of a frame period before the next frame, so these
        sends never stand between a frame and its setpoints."""
        period = 1.0 / self.opt.vision_rate_hz
        last_seq = 0
        cycle_done = self.control.cycle_done
        probe = self.probe
        while True:
            await self.clock.sleep(period)
            cycle_done.clear()
            await cycle_done.wait()  # no frame, no cycle: nothing new to send either
            seen = self.control.frame
            if seen is None or seen.obs.seq == last_seq:
                continue  # never re-send an old pose: a stale estimate is worse than none
            obs = seen.obs
            last_seq = obs.seq
            gate = seen.verdicts[1:]
            for v, pose, verdict in zip(self.vehicles, obs.vehicles, gate, strict=True):
                if pose is None or verdict not in ("ok", "reacquired"):
                    continue  # the gate rejected it (a jump, a frozen pose): not the autopilot's
                probe.vision_started()
                R = frames.rot_enu_flu_to_ned_frd(frames.quat_to_rot(pose.q_wxyz))
                v.link.send_vision(frames.enu_to_ned(pose.position), frames.euler_zyx_from_rot(R))
                probe.vision_sent()

    async def _logger_task(self) -> None:
        """Every 0.1 s (on the flight's clock), what the queue holds goes to the file in one
        worker-thread call: one hand-over per batch, not one per record (each wakes the loop and
        lets the thread take the interpreter while a frame may be coming in). The /control
        records arrive encoded; the thread only appends them to the MCAP file."""
        q = self._log_q
        while True:
            await self.clock.sleep(0.1)  # a cancellation here takes nothing out of the queue
            self._sample_links(final=False)  # also without a log: the dashboard shows them
            if self.log is None or q.empty():
                continue
            batch: list[tuple[str, float, Any]] = []
            while not q.empty() and len(batch) < 5000:
                batch.append(q.get_nowait())
            if not self.opt.log_in_thread:
                self._write_batch(batch)  # virtual time stands still meanwhile
                continue
            # shielded: a cancellation must not abandon a batch half written in its thread
            self._write_in_flight = asyncio.ensure_future(
                asyncio.to_thread(self._write_batch, batch)
            )
            await asyncio.shield(self._write_in_flight)

    def _sample_links(self, final: bool) -> None:
        t = self.t_rel()
        if final or self.link_meter.due(t):
            v0, v1 = self.vehicles
            s0, s1 = v0.link.status(), v1.link.status()
            self.record(
                "/link",
                self.link_meter.sample(
                    t,
                    (v0.link.traffic(), v1.link.traffic()),
                    ((s0.mode_name, s0.armed), (s1.mode_name, s1.armed)),
                ),
            )

    def _write_batch(self, batch: list[tuple[str, float, Any]]) -> None:
        assert self.log is not None
        self.probe.log_batch_started()
        for topic, t, payload in batch:
            self.log.write(topic, t, payload)
        self.probe.log_batch_done(len(batch))

    async def _drain_log(self) -> None:
        if self.log is None:
            return
        if self._write_in_flight is not None:
            await self._write_in_flight  # the logger's last batch, then the rest in order
        batch = []
        while not self._log_q.empty():
            batch.append(self._log_q.get_nowait())
        names = (self.receiver.bodies.bar, *self.receiver.bodies.vehicles)
        counts = self.estimator.gate_counts((names[0], names[1], names[2]))
        self._sample_links(final=True)
        self.record("/mocap/gate", GateRecord.of_counts(counts))
        self.record("/summary", summary_record(self._summary()))
        while not self._log_q.empty():
            batch.append(self._log_q.get_nowait())
        if self.opt.log_in_thread:
            await asyncio.to_thread(self._write_batch, batch)
        else:
            self._write_batch(batch)

    # -- observers ---------------------------------------------------------------------------
    def safety_state(self) -> tuple[str, str]:
        """(OK | WARN | HOLD | LANDING | ABORT, reason) for the operator."""
        return projections.safety_state(self)

    def bar_mass_estimate(self) -> float | None:
        return projections.bar_mass_estimate(self)

    def snapshot(self) -> FlightSnapshot:
        return projections.snapshot(self)

    def _summary(self) -> FlightSummary:
        self.sequencer.finish()
        return projections.summary(
            self.sequencer,
            self.profile,
            self.stats,
            self.vehicles,
            self.events,
            self.t_rel(),
            str(self.log.path) if self.log is not None else None,
            self.receiver.summary(self.estimator.gate_counts(self.receiver.bodies.names())),
            self._end(),
        )


def default_log_path(mission: Mission, root: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / f"{stamp}-{mission.name}.mcap"
