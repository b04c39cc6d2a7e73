"""The control loop: each newest mocap frame -> the estimator -> the law -> both setpoints on the
wire, and a typed result per cycle (`CycleResult`) for everything that only observes.

The setpoints on the wire come from this loop only: when it stalls, they stop. What the loop does
with a frame depends on the sequencer's state alone (`FlightState.streams_idle` /
`streams_profile`): nothing before the operator's confirmation or once aborted.
"""

from __future__ import annotations

import asyncio
import gc
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightapp.clock import Clock
from flightapp.flight.cycle import CycleOutput, FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, StateEstimate
from flightapp.flight.profile import MotionProfile, Phase
from flightapp.flight.setpoints import AttitudeThrustSetpoint, force_to_setpoint
from flightapp.links.base import VehicleLink
from flightapp.mocap.receiver import MocapObservation, MocapReceiver
from flightapp.runtime.events import FlightStats
from flightapp.runtime.probe import NULL_PROBE, Probe
from flightapp.runtime.sequencer import FlightState

Verdicts = tuple[str | None, str | None, str | None]
SetpointPair = tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint]
_LEVEL = np.array([0.0, 0.0, 1e-3])


@dataclass(frozen=True, slots=True)
class CycleResult:
    """What one cycle did, and the latest of what observers need from the loop.

    `setpoints`/`command`/`latency` are this cycle's (None when it sent nothing); `output` is the
    law's latest output and `t_last_sent` the latest cycle that sent (carried from the previous
    result when this cycle ran no law / sent nothing), so that one result says all the supervisor
    and the dashboard observe of the loop."""

    t: float
    obs: MocapObservation
    est: StateEstimate
    phase: Phase  # the profile's phase after the cycle
    command: MotionCommand | None
    setpoints: SetpointPair | None
    latency: float | None  # frame arrival -> both setpoints handed to the links [s]
    output: CycleOutput | None
    t_last_sent: float | None


@dataclass(frozen=True, slots=True)
class FrameSeen:
    """The newest frame the estimator took and the mocap gate's verdict per body."""

    obs: MocapObservation
    verdicts: Verdicts


class ControlLoop:
    def __init__(
        self,
        clock: Clock,
        receiver: MocapReceiver,
        estimator: MocapEstimator,
        controller: FlightController,
        profile: MotionProfile,
        links: tuple[VehicleLink, VehicleLink],
        limits: tuple[VehicleLimits, VehicleLimits],
        stats: FlightStats,
        state: Callable[[], FlightState],
        control_rate_hz: float | None,
        probe: Probe = NULL_PROBE,
    ) -> None:
        self.clock = clock
        self.receiver = receiver
        self.estimator = estimator
        self.controller = controller
        self.profile = profile
        self.links = links
        self.limits = limits
        self.stats = stats
        self.state = state
        self.period = 0.0 if control_rate_hz is None else 1.0 / control_rate_hz
        self.probe = probe
        self.yaw_offsets = (0.0, 0.0)  # measured by the preflight, applied to the setpoints
        self.latest: CycleResult | None = None  # the newest cycle's result
        self.frame: FrameSeen | None = None  # the newest frame taken
        self.latencies: deque[float] = deque(maxlen=250)
        # the source's capture times of the recent frames (its frame rate: arrival times bunch)
        self.frame_times: deque[float] = deque(maxlen=101)
        # set after each frame handled: the vision task sends right after a cycle, never into one
        self.cycle_done = asyncio.Event()
        # observers of each cycle, in order: the phase events, the supervisor, the log record
        self.on_phase: Callable[[Phase, str], None] = lambda ph, why: None
        self.on_reacquired: Callable[[Verdicts], None] = lambda v: None
        self.supervise: Callable[[CycleResult], None] = lambda r: None
        self.on_record: Callable[[CycleResult], None] | None = None
        # each frame after our control stopped, until the sequencer saw everything at rest
        self.on_monitor: Callable[[CycleResult, FlightState], None] | None = None
        self._transitions_seen = 0  # the profile's transitions already announced (on_phase)

    async def run(self) -> None:
        """Each newest frame: the estimator, then the cycle. They run in the receiver's own
        callback (NewestFrame.consumer), right after it drained its socket, instead of in a task
        it would wake: no event-loop iteration (and nothing else the loop has ready) between a
        frame and its setpoints. This task owns that consumer: an exception in a cycle is raised
        here, into the TaskGroup; cancelling the task removes the consumer, and cycles stop.

        Once the vehicles are armed, every object the program has made so far is frozen out of
        the garbage collector's reach (gc.freeze): a full collection would otherwise walk them
        all (tens of ms on this kind of host) in the middle of the flight; what the flight
        allocates is still collected."""
        period = self.period
        t_last = -math.inf
        cycle_done = self.cycle_done
        slot = self.receiver.slot
        estimator, frame_times, probe = self.estimator, self.frame_times, self.probe
        failed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        frozen = False

        def on_frame() -> None:
            nonlocal t_last, frozen
            obs = slot.take_nowait()
            if obs is None or failed.done():
                return
            try:
                probe.frame_taken(obs)
                t = obs.t_arrival
                verdicts = estimator.update(t, obs.bar, obs.vehicles[0], obs.vehicles[1])
                self.frame = FrameSeen(obs, verdicts)
                if "reacquired" in verdicts:
                    self.on_reacquired(verdicts)
                frame_times.append(obs.t_source)
                result = None
                if t - t_last >= 0.9 * period:
                    t_last = t
                    est = estimator.estimate(t)
                    probe.frame_estimated()
                    result = self.latest = self.cycle(t, est, obs)
                else:
                    probe.frame_estimated()
                probe.frame_done(result)
                cycle_done.set()  # the vision task sends right after a cycle, never into one
                if not frozen and self.state().flying:
                    gc.freeze()
                    frozen = True
            except Exception as exc:
                slot.consumer = None
                failed.set_exception(exc)

        slot.consumer = on_frame
        try:
            on_frame()  # a frame already waiting
            await failed
        finally:
            if slot.consumer is on_frame:
                slot.consumer = None

    def cycle(self, t: float, est: StateEstimate, obs: MocapObservation) -> CycleResult:
        """One control cycle. Synchronous on purpose: nothing here awaits, so nothing interleaves.

        The setpoints go out first: before them only what gates a send (a stale or incomplete
        estimate, the sequencer's state) and what they are made of (the profile's command, the
        law, both setpoints); after them what only observers need (the rest of the cycle's output:
        tensions, cable lengths, errors; the statistics; the supervisor, whose decision gates the
        next cycle's send as it always did; the log record, encoded here on the loop so that no
        thread holds the interpreter while the next frame comes in)."""
        self.stats.cycles += 1
        prev = self.latest
        out_prev = prev.output if prev is not None else None
        t_sent_prev = prev.t_last_sent if prev is not None else None
        profile = self.profile
        state = self.state()
        if not est.valid or not (state.streams_idle or state.streams_profile):
            idle = CycleResult(t, obs, est, profile.phase, None, None, None, out_prev, t_sent_prev)
            if state.monitored and self.on_monitor is not None:
                self.on_monitor(idle, state)
            return idle
        probe = self.probe
        probe.cycle_started()
        phase = profile.phase
        cmd: MotionCommand | None
        if phase is Phase.PLAN and state.streams_profile:
            self.stats.plan_gaps.sent(t)
        else:
            self.stats.plan_gaps.pause()
        if state.streams_profile:
            cmd = profile.command(t, est)
            sps = self.controller.step_setpoints(t, est, cmd)
        else:
            sps = self.idle_setpoints(est)
            cmd = None
        probe.law_done()
        l0, l1 = self.links
        l0.send_attitude_target(sps[0])
        probe.setpoint_sent(0)
        l1.send_attitude_target(sps[1])
        probe.setpoint_sent(1)
        latency = self.clock.now() - obs.t_arrival
        # -- both setpoints are on the wire: the rest is for observers ---------------------
        if len(profile.transitions) != self._transitions_seen:
            self.flush_transitions()
        out = out_prev
        if cmd is not None:
            out = self.controller.step_finish()
            if phase is Phase.PLAN:  # bar airborne, cables taut: the tension formula holds
                tensions = out.tensions
                self.stats.tensions[0].add(float(tensions[0]))
                self.stats.tensions[1].add(float(tensions[1]))
                self.stats.add_error(
                    float(np.linalg.norm(out.position_error)), math.degrees(out.yaw_error)
                )
        self.latencies.append(latency)
        probe.output_done()
        result = CycleResult(t, obs, est, phase, cmd, sps, latency, out, t)
        self.latest = result  # what the supervisor (and the sequencer's tick) observe from now
        self.supervise(result)
        probe.supervised()
        if self.on_record is not None:
            self.on_record(result)
            probe.record_built()
        return result

    def flush_transitions(self) -> None:
        """Announce the profile's transitions not announced yet, each once and in order: after a
        cycle's sends (never before them), and by the runtime before any other event, so that
        none is lost when no cycle follows it (the hand-over right after the profile landed)."""
        tr = self.profile.transitions
        while self._transitions_seen < len(tr):
            _, phase, why = tr[self._transitions_seen]
            self._transitions_seen += 1
            self.on_phase(phase, why)

    def idle_setpoints(self, est: StateEstimate) -> SetpointPair:
        """Level attitude, zero thrust, current heading: what is streamed on the ground."""
        out = []
        for i in (0, 1):
            out.append(
                force_to_setpoint(
                    _LEVEL,
                    None,
                    est.vehicle_yaw(i),
                    self.limits[i].thrust_model,
                    self.limits[i].max_tilt,
                    self.yaw_offsets[i],
                )
            )
        return out[0], out[1]
