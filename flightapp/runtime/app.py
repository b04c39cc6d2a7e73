"""The flight-execution application: one asyncio program, one task per concern (TaskGroup).

Tasks, started and cancelled together:
- one per vehicle link (receive, heartbeats)
- control: waits for the newest mocap frame, estimates, runs both vehicles' laws, sends both setpoints
  (the setpoints on the wire come from this loop only: when it stalls, they stop)
- vision: forwards each vehicle's mocap pose to its autopilot as external vision
- logger: drains a bounded queue of records into the MCAP file off the loop (in a worker thread)
- operator: hold / resume / land / abort / kill
- sequencer: connect -> preflight -> arm -> the motion profile -> land -> disarm; its end ends the app

Every way out goes through `_safe_end`, which leaves no vehicle armed without supervision: either both
are disarmed on the ground, or both are in their autopilot's own LAND mode and watched until they
disarm.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flightapp import frames
from flightapp.clock import Clock
from flightapp.config.loader import Mission
from flightapp.config.schema import SafetyConfig
from flightapp.core.analysis import analyze
from flightapp.core.model import tension_at_equilibrium as M_static_tensions
from flightapp.core.params import BarReference
from flightapp.flight.cycle import CycleOutput, FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import (
    FREEZE_FRAMES_LIVE,
    MocapEstimator,
    MocapGate,
    StateEstimate,
)
from flightapp.flight.profile import MotionProfile, Phase, ProfileTiming
from flightapp.flight.setpoints import AttitudeThrustSetpoint, force_to_setpoint
from flightapp.flight.trajectory import PoseTarget, ReferenceTrajectory, Transition
from flightapp.links.base import AutopilotStatus, VehicleLink
from flightapp.log.flightlog import FlightLogWriter
from flightapp.mavlink.modes import Flavour, ModeIntent
from flightapp.mocap.receiver import MocapObservation, MocapReceiver, find_body
from flightapp.mocap.wire import MocapFrame
from flightapp.runtime.events import EventKind, FlightEvent, FlightStats, FlightSummary
from flightapp.runtime.operator import Command, CommandInbox, OperatorCommand
from flightapp.runtime.snapshot import FlightSnapshot, VehicleSnapshot
from flightapp.safety import preflight
from flightapp.safety.supervisor import Limits, Observations, Response, Supervisor, VehicleObs

log = logging.getLogger(__name__)

MAV_LANDED_STATE_ON_GROUND = 1
GUID_OPTIONS_THRUST_BIT = 1 << 3  # ArduCopter: SET_ATTITUDE_TARGET thrust is thrust, not climb rate
PX4_SAFE_OFFBOARD_LOSS_ACTIONS = (1, 4)  # COM_OBL_RC_ACT: Altitude, Land
EV_CTRL_REQUIRED = 0b1011  # EKF2_EV_CTRL: horizontal position, vertical position, yaw
MOCAP_RATE_WINDOW_S = 1.0  # preflight measures each body's mocap rate over this window


ARDUPILOT_FS_GCS_LAND = 5  # FS_GCS_ENABLE: always Land
ARDUPILOT_MAX_FS_GCS_TIMEOUT_S = 5.0  # ArduCopter's default


class FlightOver(Exception):
    """Raised by the sequencer to end the TaskGroup once the flight reached its end state."""


@dataclass(frozen=True, slots=True)
class RuntimeOptions:
    assume_yes: bool = False  # skip the operator's confirmation (SITL tests only)
    control_rate_hz: float | None = None  # None: run at the mocap rate
    connect_timeout_s: float = 15.0
    mocap_timeout_s: float = 5.0
    vision_rate_hz: float = 30.0
    land_timeout_s: float = 30.0
    max_duration_s: float | None = None  # hard cap on the whole flight (SITL tests)
    confirm: Callable[[str], Awaitable[bool]] | None = None  # asks the operator; None: stdin prompt
    control_socket: Path | None = None  # local IPC for `flightapp abort` / `monitor` (None: off)
    confirm_via_inbox: bool = (
        False  # take-off confirmed by a CONFIRM command (dashboard), not stdin
    )


@dataclass(slots=True)
class _VehicleRuntime:
    vid: str
    link: VehicleLink
    flavour: Flavour
    yaw_offset: float = 0.0
    last_sp: AttitudeThrustSetpoint | None = None
    attitude_mode_seen: bool = False  # the autopilot's HEARTBEAT has shown the attitude mode


@dataclass(slots=True)
class _State:
    streaming: bool = False  # the control loop sends setpoints
    flying: bool = False  # armed and under our control
    aborted: bool = False
    abort_reason: str | None = None
    last_cycle: CycleOutput | None = None
    last_est: StateEstimate | None = None
    last_obs: MocapObservation | None = None
    # the mocap gate's verdict per body (bar, vehicle 1, vehicle 2) on the last frame
    last_verdicts: tuple[str | None, str | None, str | None] = (None, None, None)
    events: list[FlightEvent] = field(default_factory=list)


def plan_trajectory(mission: Mission) -> tuple[ReferenceTrajectory, float]:
    """The mission's plan as a reference trajectory on the plan's clock, and the plan's end time."""
    plan = mission.plan
    if plan is None:
        raise ValueError(f"{mission.path}: the mission has no plan to fly")
    steps = plan.timeline()
    targets: list[PoseTarget] = []
    end = 0.0
    initial: BarReference | None = None
    for st in steps:
        if st.kind == "land":
            end = st.start
            break
        ref = BarReference(tuple(st.target), math.radians(st.yaw_deg))  # type: ignore[arg-type]
        if initial is None:
            initial = ref
        trans = Transition.MINJERK if st.transition == "minjerk" else Transition.STEP
        label = f"{st.kind} ({ref.position[0]:.2f}, {ref.position[1]:.2f}, {ref.position[2]:.2f}) m, {st.yaw_deg:.0f} deg"
        targets.append(
            PoseTarget(st.start, ref.position, ref.yaw, trans, st.transition_time, label)
        )
        end = st.end if st.end is not None else st.start + st.transition_time
    if initial is None:
        raise ValueError(f"{mission.path}: the plan has no pose")
    return ReferenceTrajectory(initial, targets), end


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
    ) -> None:
        self.mission = mission
        self.clock = clock
        self.receiver = receiver
        self.log = flight_log
        self.opt = options
        self.inbox = inbox or CommandInbox()
        ids = mission.vehicle_ids
        vcfg = mission.config.vehicles
        self.vehicles = tuple(
            _VehicleRuntime(ids[i], links[i], Flavour(vcfg[i].link.flavour)) for i in (0, 1)
        )
        self.params = mission.system_params()
        self.ctrl_cfg = mission.controller_config()
        safety = mission.config.safety
        max_tilt = math.radians(safety.max_tilt_deg if safety is not None else 35.0)
        tms = mission.thrust_models()
        self.limits = (VehicleLimits(tms[0], max_tilt), VehicleLimits(tms[1], max_tilt))
        rate = mission.config.mocap.rate_hz if mission.config.mocap is not None else 100.0
        self.mocap_rate = rate
        self.estimator = MocapEstimator(
            rate_hz=rate, gate=MocapGate(freeze_frames=FREEZE_FRAMES_LIVE)
        )
        self.controller = FlightController(self.ctrl_cfg, self.limits)
        traj, end = plan_trajectory(mission)
        self.profile = MotionProfile(
            self.params, traj, end, timing or ProfileTiming(), m_hat=self.ctrl_cfg.m_hat
        )
        self.state = _State()
        self.stats = FlightStats()
        self._t0 = clock.now()
        self._log_q: asyncio.Queue[tuple[str, float, Any]] = asyncio.Queue(maxsize=20000)
        self.log_dropped = 0
        self._phase_seen: Phase | None = None
        self.control_server: Any = None  # flightapp.runtime.ipc.ControlServer while serving
        self.awaiting_confirmation = False
        self._confirmed_event = asyncio.Event()
        self._aborted_event = asyncio.Event()
        self._write_in_flight: asyncio.Future[None] | None = None
        self._latencies: deque[float] = deque(maxlen=250)
        self._done = False
        T = M_static_tensions(self.params)
        safety_cfg = mission.config.safety
        lo = getattr(safety_cfg, "tension_min_n", None) if safety_cfg is not None else None
        hi = getattr(safety_cfg, "tension_max_n", None) if safety_cfg is not None else None
        self.tension_limits = (
            float(lo) if lo is not None else 0.3 * min(T),
            float(hi) if hi is not None else 2.5 * max(T),
        )
        fence = safety_cfg.geofence if safety_cfg is not None else None
        lim = Limits(
            tension_min_n=self.tension_limits[0],
            tension_max_n=self.tension_limits[1],
            geofence_min=(fence.min[0], fence.min[1], fence.min[2]) if fence is not None else None,
            geofence_max=(fence.max[0], fence.max[1], fence.max[2]) if fence is not None else None,
        )
        if safety_cfg is not None:
            lim = replace(
                lim,
                max_bar_tilt_deg=safety_cfg.max_bar_tilt_deg,
                max_position_error_m=safety_cfg.max_position_error_m,
                land_position_error_m=safety_cfg.land_position_error_m,
                mocap_lost_s=safety_cfg.mocap_lost_s,
                link_lost_s=safety_cfg.link_lost_s,
                battery_land_pct=safety_cfg.battery_land_pct,
            )
        self.supervisor = Supervisor(lim)
        self._t_last_cycle: float | None = None
        self._warned: set[str] = set()
        self._frame_times: deque[float] = deque(maxlen=101)
        # set after each frame handled: the vision task sends right after a cycle, never into one
        self._cycle_done = asyncio.Event()

    # -- events and records ---------------------------------------------------------------
    @property
    def t0(self) -> float:
        """The flight's start on the injected clock: event times are relative to it."""
        return self._t0

    def t_rel(self) -> float:
        return self.clock.now() - self._t0

    def event(self, kind: EventKind, text: str) -> None:
        ev = FlightEvent(self.t_rel(), kind, text)
        self.state.events.append(ev)
        (log.warning if kind is EventKind.FAULT else log.info)(
            "[%7.2f] %s: %s", ev.t, kind.value, text
        )
        self.record("/event", ev.as_json())

    def record(self, topic: str, payload: Any) -> None:
        if self.log is None:
            return
        try:
            self._log_q.put_nowait((topic, self.t_rel(), payload))
        except asyncio.QueueFull:
            self.log_dropped += 1

    # -- the program --------------------------------------------------------------------------
    async def run(self) -> FlightSummary:
        # what a replay needs to show the flight as it was (docs/runtime.md, "Flight log")
        self.record(
            "/flight",
            {
                "mission": self.mission.name,
                "vehicle_ids": [v.vid for v in self.vehicles],
                "backends": [v.link.settings.backend.value for v in self.vehicles],
                "flavours": [v.flavour.value for v in self.vehicles],
                "tension_limits_n": list(self.tension_limits),
                "bar_mass_config_kg": self.params.m,
                "m_hat_kg": self.ctrl_cfg.m_hat,
                "cable_lengths_m": [vp.cable_length for vp in self.params.vehicles],
            },
        )
        try:
            async with asyncio.TaskGroup() as tg:
                for v in self.vehicles:
                    tg.create_task(v.link.run(), name=f"link-{v.vid}")
                tg.create_task(self._control_task(), name="control")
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
        try:
            await self._fly()
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # any failure path ends in the safe end, logged
            log.exception("sequencer failed")
            self._abort(f"internal error: {exc!r}")
            await self._safe_end()
        raise FlightOver

    async def _fly(self) -> None:
        self.event(EventKind.PHASE, "connect")
        try:
            await asyncio.gather(
                *(v.link.wait_connected(self.opt.connect_timeout_s) for v in self.vehicles)
            )
        except Exception as exc:
            self._abort(str(exc))
            return  # nothing armed
        self.event(EventKind.LINK, "both autopilots answered")
        failures = await self._preflight()
        if failures:
            self._abort("preflight failed: " + "; ".join(failures))
            return
        if not await self._confirm():
            self._abort("operator did not confirm")
            return
        # stream idle setpoints before asking for the attitude mode (PX4 wants >2 Hz beforehand)
        self.state.streaming = True
        await self.clock.sleep(1.0)
        for v in self.vehicles:
            res = await v.link.set_mode(ModeIntent.ATTITUDE)
            if not res:
                self._abort(f"{v.vid}: autopilot refused the attitude mode ({res.text})")
                await self._safe_end()
                return
        if not await self._confirmed(lambda st: st.in_attitude_mode, "attitude mode"):
            await self._safe_end()
            return
        for v in self.vehicles:
            v.attitude_mode_seen = True
        self.event(EventKind.LINK, "both autopilots in attitude mode")
        results = await asyncio.gather(*(v.link.arm() for v in self.vehicles))
        for v, res in zip(self.vehicles, results, strict=True):
            if not res:
                texts = "; ".join(v.link.status().statustexts[-2:])
                self._abort(f"{v.vid}: arming refused ({res.text}{': ' + texts if texts else ''})")
                await self._safe_end()
                return
        if not await self._confirmed(lambda st: st.armed, "armed state"):
            await self._safe_end()
            return
        self.state.flying = True
        self.event(EventKind.SAFE, "both vehicles armed")
        est = self.state.last_est
        assert est is not None  # preflight saw every body
        self.profile.begin_takeoff(self.clock.now(), est)
        # the control loop flies the profile; the sequencer watches for its end or an abort
        while not self.state.aborted and self.profile.phase is not Phase.LANDED:
            self._watch()
            await self.clock.sleep(0.05)
        await self._safe_end()

    async def _confirmed(
        self, pred: Callable[[AutopilotStatus], bool], what: str, within: float = 3.0
    ) -> bool:
        """An ACK is not the state: wait for the HEARTBEAT that shows it on both vehicles."""
        t_end = self.clock.now() + within
        while not all(pred(v.link.status()) for v in self.vehicles):
            if self.clock.now() > t_end:
                late = [v.vid for v in self.vehicles if not pred(v.link.status())]
                self._abort(
                    f"{', '.join(late)}: {what} acknowledged but not reported within {within:g} s"
                )
                return False
            await self.clock.sleep(0.02)
        return True

    # -- preflight ---------------------------------------------------------------------------
    async def _preflight(self) -> list[str]:
        self.event(EventKind.PHASE, "preflight")
        fails: list[str] = []
        t_end = self.clock.now() + self.opt.mocap_timeout_s
        while self.clock.now() < t_end:
            est = self.state.last_est
            if est is not None and est.valid:
                break
            await self.clock.sleep(0.05)
        est = self.state.last_est
        if est is None or not est.valid:
            names = [self.receiver.bodies.bar, *self.receiver.bodies.vehicles]
            missing = [n for n, b in zip(names, self._bodies(est), strict=True) if not b]
            fails.append(
                f"mocap: no fresh pose of {', '.join(missing) or 'any body'} within {self.opt.mocap_timeout_s:g} s"
            )
            return fails
        # the pure checks (flightapp/safety/preflight.py): each result has its value and limit
        lim = self._preflight_limits()
        results = await self._mocap_rate_checks(lim)
        est = self.state.last_est
        if est is None or not est.valid:  # lost during the rate window
            fails += [r.message for r in preflight.failures(results)]
            fails.append("mocap: poses went stale during preflight")
            for f in fails:
                self.event(EventKind.CHECK, f"FAILED {f}")
            return fails
        now = self.clock.now()
        for i, v in enumerate(self.vehicles):
            st = v.link.status()
            results.append(preflight.check_link(v.vid, st.connected, st.heartbeat_age(now), lim))
            results += preflight.check_ground_state(
                v.vid, st.armed, st.landed_state, st.system_status
            )
            results.append(preflight.check_battery(v.vid, st.battery_remaining, lim))
            att = preflight.check_attitude(v.vid, st.attitude_ned, est.vehicles[i].rotation, lim)
            results += att
            if st.attitude_ned is not None and all(r.passed for r in att if r.check == "heading"):
                # within the limit: the measured offset is applied to the setpoints
                v.yaw_offset = preflight.heading_offset(st.attitude_ned, est.vehicles[i].rotation)
        ids = (self.vehicles[0].vid, self.vehicles[1].vid)
        results += preflight.check_geometry(est, self.params, ids, lim)
        for i, v in enumerate(self.vehicles):
            share = float(
                self.ctrl_cfg.params.vehicles[i].mass * self.params.g + self._static_tension(i)
            )
            results.append(
                preflight.check_thrust_headroom(
                    v.vid, share, self.limits[i].thrust_model.max_thrust, lim
                )
            )
        for r in results:
            if r.passed:
                self.event(EventKind.CHECK, r.message)
        fails += [r.message for r in preflight.failures(results)]
        for v in self.vehicles:
            fails += await self._check_params(v)
            if v.flavour is Flavour.ARDUPILOT:
                opts = await v.link.read_param("GUID_OPTIONS")
                if opts is None:
                    fails.append(f"{v.vid}: GUID_OPTIONS could not be read")
                elif not int(opts) & GUID_OPTIONS_THRUST_BIT:
                    fails.append(
                        f"{v.vid}: GUID_OPTIONS={int(opts)} reads thrust as a climb rate; set bit 3 (thrust as thrust)"
                    )
        rep = analyze(
            self.params, self.ctrl_cfg.gains, self.ctrl_cfg.m_hat, self.mission.base_gains()
        )
        if not rep.stable:
            fails.append(f"stability certificate: not stable (slowest Re = {rep.margin:+.3f} 1/s)")
        else:
            self.event(
                EventKind.CHECK, f"stability certificate holds (slowest Re = {rep.margin:+.3f} 1/s)"
            )
        self.controller.yaw_offsets = (self.vehicles[0].yaw_offset, self.vehicles[1].yaw_offset)
        for f in fails:
            self.event(EventKind.CHECK, f"FAILED {f}")
        return fails

    def _preflight_limits(self) -> preflight.PreflightLimits:
        s = self.mission.config.safety or SafetyConfig()
        return preflight.PreflightLimits(
            max_heartbeat_age_s=s.link_lost_s,
            min_mocap_rate_fraction=s.min_mocap_rate_fraction,
            geometry_tol_m=s.preflight_geometry_tol_m,
            ground_height_m=s.preflight_ground_height_m,
            attitude_tol_deg=s.preflight_attitude_tol_deg,
            heading_tol_deg=s.preflight_heading_tol_deg,
            battery_arm_pct=s.battery_arm_pct,
            max_hover_thrust_fraction=s.max_hover_thrust_fraction,
        )

    async def _mocap_rate_checks(
        self, lim: preflight.PreflightLimits
    ) -> list[preflight.CheckResult]:
        """Count, over MOCAP_RATE_WINDOW_S, the frames in which each body is tracked (the
        receiver's frame hook, chained to any other listener and restored afterwards)."""
        names = self.receiver.bodies.names()
        seen: tuple[set[int], set[int], set[int]] = (set(), set(), set())
        prev = self.receiver.on_frame

        def count(frame: MocapFrame) -> None:
            for k, name in enumerate(names):
                b = find_body(frame.bodies, name)
                if b is not None and b.valid:
                    seen[k].add(frame.frame_number)  # a set: split (Vicon) frames count once
            if prev is not None:
                prev(frame)

        self.receiver.on_frame = count
        try:
            await self.clock.sleep(MOCAP_RATE_WINDOW_S)
        finally:
            self.receiver.on_frame = prev
        labels = (names[0], self.vehicles[0].vid, self.vehicles[1].vid)
        return [
            preflight.check_mocap_rate(
                labels[k], len(seen[k]), MOCAP_RATE_WINDOW_S, self.mocap_rate, lim
            )
            for k in range(3)
        ]

    async def _check_params(self, v: _VehicleRuntime) -> list[str]:
        """The autopilot's safety-relevant parameters, read back and judged (docs/field-kit.md)."""
        safety = self.mission.config.safety
        max_loss = safety.max_setpoint_loss_s if safety is not None else 1.0
        fails: list[str] = []

        async def read(name: str) -> float | None:
            val = await v.link.read_param(name)
            if val is None:
                fails.append(f"{v.vid}: {name} could not be read")
            return val

        if v.flavour is Flavour.PX4:
            loss = await read("COM_OF_LOSS_T")
            if loss is not None and loss > max_loss:
                fails.append(
                    f"{v.vid}: COM_OF_LOSS_T = {loss:g} s > {max_loss:g} s: the vehicle would follow a stale setpoint that long"
                )
            act = await read("COM_OBL_RC_ACT")
            if act is not None and int(act) not in PX4_SAFE_OFFBOARD_LOSS_ACTIONS:
                fails.append(
                    f"{v.vid}: COM_OBL_RC_ACT = {int(act)}: offboard loss must Land (4) or hold Altitude (1); "
                    "Position/Hold need the vision pose flightapp stops sending, Return drags the bar away"
                )
            ev = await read("EKF2_EV_CTRL")
            if ev is not None and (int(ev) & EV_CTRL_REQUIRED) != EV_CTRL_REQUIRED:
                fails.append(
                    f"{v.vid}: EKF2_EV_CTRL = {int(ev)}: must fuse vision position and yaw (bits 0, 1, 3 = 11)"
                )
        else:
            tmo = await read("GUID_TIMEOUT")
            if tmo is not None and tmo > max_loss:
                fails.append(
                    f"{v.vid}: GUID_TIMEOUT = {tmo:g} s > {max_loss:g} s: the vehicle would follow a stale attitude that long"
                )
            # If flightapp dies, GUID_TIMEOUT only levels the vehicle: it would hover on, blind, until
            # its battery failsafe. The GCS failsafe must land it, watching flightapp's heartbeats.
            fs = await read("FS_GCS_ENABLE")
            if fs is not None and int(fs) != ARDUPILOT_FS_GCS_LAND:
                fails.append(
                    f"{v.vid}: FS_GCS_ENABLE = {int(fs)}: must be 5 (Land), or the vehicle hovers on "
                    "when flightapp stops"
                )
            gcs = await read("SYSID_MYGCS")
            own = v.link.settings.own_system
            if gcs is not None and int(gcs) != own:
                fails.append(
                    f"{v.vid}: SYSID_MYGCS = {int(gcs)}: the GCS failsafe must watch flightapp's "
                    f"system id {own}"
                )
            fs_t = await read("FS_GCS_TIMEOUT")
            if fs_t is not None and fs_t > ARDUPILOT_MAX_FS_GCS_TIMEOUT_S:
                fails.append(
                    f"{v.vid}: FS_GCS_TIMEOUT = {fs_t:g} s > {ARDUPILOT_MAX_FS_GCS_TIMEOUT_S:g} s"
                )
        return fails

    def _static_tension(self, i: int) -> float:
        d1, d2 = self.params.d1, self.params.d2
        dj = d2 if i == 0 else d1
        di = d1 if i == 0 else d2
        return self.params.m * self.params.g * dj / (dj - di)

    @staticmethod
    def _bodies(est: StateEstimate | None) -> list[bool]:
        if est is None:
            return [False, False, False]
        return [est.bar.seen, est.vehicles[0].seen, est.vehicles[1].seen]

    async def _confirm(self) -> bool:
        if self.opt.assume_yes:
            self.event(EventKind.COMMAND, "take-off confirmed (--yes)")
            return True
        if self.opt.confirm_via_inbox:
            self.awaiting_confirmation = True
            self.event(EventKind.INFO, "preflight passed: waiting for the operator's confirmation")
            confirmed = asyncio.ensure_future(self._confirmed_event.wait())
            aborted = asyncio.ensure_future(self._aborted_event.wait())
            try:
                await asyncio.wait({confirmed, aborted}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                confirmed.cancel()
                aborted.cancel()
                self.awaiting_confirmation = False
            if self.state.aborted:
                return False
            self.event(EventKind.COMMAND, "take-off confirmed by the operator")
            return True
        ask = self.opt.confirm
        prompt = f"Mission {self.mission.name!r}: preflight passed. Type 'fly' to arm both vehicles and take off: "
        if ask is None:
            try:
                answer = await asyncio.to_thread(input, prompt)
            except EOFError:  # no terminal to ask: that is not a yes
                answer = ""
            ok = answer.strip().lower() == "fly"
        else:
            ok = await ask(prompt)
        self.event(
            EventKind.COMMAND, "take-off confirmed by the operator" if ok else "take-off declined"
        )
        return ok

    # -- in flight ---------------------------------------------------------------------------
    def _watch(self) -> None:
        """The supervisor's tick outside the control loop: what only shows when cycles stop."""
        self._supervise(self.clock.now())

    def _observations(self, now: float) -> Observations | None:
        est, out = self.state.last_est, self.state.last_cycle
        if est is None:
            return None
        phase = self.profile.phase
        in_plan = phase is Phase.PLAN
        n = est.n
        vobs = []
        for i, v in enumerate(self.vehicles):
            ls = v.link.status()
            sp = out.setpoints[i] if out is not None else None
            sat = out.saturation[i].any if out is not None else False
            vobs.append(
                VehicleObs(
                    link_age_s=ls.heartbeat_age(now),
                    armed=ls.armed,
                    in_attitude_mode=ls.in_attitude_mode,
                    attitude_mode_seen=v.attitude_mode_seen,
                    mocap_age_s=est.vehicles[i].age + (now - est.t),
                    cable_length_m=out.cable_length_measured[i]
                    if out is not None
                    else self.params.vehicles[i].cable_length,
                    cable_nominal_m=self.params.vehicles[i].cable_length,
                    tension_n=float(out.tensions[i]) if (out is not None and in_plan) else None,
                    saturated=bool(
                        sat or (sp is not None and (sp.tilt_limited or sp.thrust_saturated))
                    ),
                    battery_pct=ls.battery_remaining,
                    position=_t3(est.vehicles[i].position),
                    height_m=float(est.vehicles[i].position[2]) - self.profile.ground_height(i),
                    thrust_limited=sp is not None and sp.thrust_saturated,
                )
            )
        return Observations(
            t=now,
            airborne=self.state.flying and phase is not Phase.LANDED,
            bar_loaded=in_plan,
            bar_mocap_age_s=est.bar.age + (now - est.t),
            bar_position=_t3(est.bar.position),
            bar_tilt_deg=math.degrees(math.asin(max(-1.0, min(1.0, float(n[2]))))),
            bar_rate=float(np.linalg.norm(est.omega)),
            position_error_m=float(np.linalg.norm(out.position_error))
            if (out is not None and in_plan)
            else None,
            loop_gap_s=0.0 if self._t_last_cycle is None else now - self._t_last_cycle,
            vehicles=(vobs[0], vobs[1]),
            ids=(self.vehicles[0].vid, self.vehicles[1].vid),
        )

    def _supervise(self, now: float) -> None:
        """Feed the supervisor and carry out its decision for the pair."""
        if not self.state.flying or self.state.aborted:
            return
        deadline = None if self.opt.max_duration_s is None else self._t0 + self.opt.max_duration_s
        if deadline is not None and now > deadline:
            self._abort(f"flight exceeded {self.opt.max_duration_s:g} s")
            return
        obs = self._observations(now)
        if obs is None:
            return
        d = self.supervisor.update(obs)
        for name in d.active:
            if name not in self._warned:
                self._warned.add(name)
                self.event(EventKind.FAULT, f"supervisor: {name} active")
        self._warned &= set(d.active)
        if not d.new:
            return
        detected = (
            f" (detected {d.detected_at - self._t0:.2f} s)" if d.detected_at is not None else ""
        )
        if d.response == Response.AUTOLAND:
            self._abort(f"{d.cause}")
        elif d.response == Response.LAND:
            self.event(EventKind.FAULT, f"supervisor LAND: {d.cause}{detected}")
            self.profile.request_land(now, f"supervisor: {d.cause}")
        elif d.response == Response.HOLD:
            self.event(EventKind.FAULT, f"supervisor HOLD: {d.cause}{detected}")
            self.profile.hold(now)
        elif d.response == Response.WARN:
            self.event(EventKind.FAULT, f"supervisor WARN: {d.cause}")

    def _abort(self, reason: str) -> None:
        if self.state.aborted:
            return
        self.state.aborted = True
        self.state.abort_reason = reason
        self._aborted_event.set()
        self.event(EventKind.FAULT, f"abort: {reason}")

    async def _safe_end(self) -> None:
        """The single way out: both disarmed on the ground, or both landing under their autopilots."""
        armed = [v.link.status().armed for v in self.vehicles]
        if self.state.aborted and (self.state.flying or any(armed)):
            # the app can no longer be trusted to control: the autopilots' own landing, both at once
            self.state.streaming = False
            await asyncio.gather(*(v.link.set_mode(ModeIntent.LAND) for v in self.vehicles))
            self.event(EventKind.SAFE, "both autopilots commanded to LAND")
        elif self.state.flying:
            self.event(EventKind.PHASE, "landed: handing over to the autopilots' landing")
            await asyncio.gather(*(v.link.set_mode(ModeIntent.LAND) for v in self.vehicles))
            self.state.streaming = False
        else:
            self.state.streaming = False
        t_end = self.clock.now() + self.opt.land_timeout_s
        while any(v.link.status().armed for v in self.vehicles) and self.clock.now() < t_end:
            await self.clock.sleep(0.1)
        still = [v.vid for v in self.vehicles if v.link.status().armed]
        if still:
            on_ground = [
                v.vid
                for v in self.vehicles
                if v.link.status().armed
                and v.link.status().landed_state == MAV_LANDED_STATE_ON_GROUND
            ]
            for v in self.vehicles:
                if v.vid in on_ground:
                    await v.link.disarm()
            still = [v.vid for v in self.vehicles if v.link.status().armed]
        if still:
            self._abort(f"still armed after {self.opt.land_timeout_s:g} s: {', '.join(still)}")
            self.event(
                EventKind.FAULT,
                f"{', '.join(still)} still armed, left in the autopilot's LAND mode",
            )
        else:
            self.event(EventKind.SAFE, "both vehicles disarmed")
        self.state.flying = False

    # -- tasks -------------------------------------------------------------------------------
    async def _control_task(self) -> None:
        """Each newest frame: the estimator, then the cycle. They run in the receiver's own
        callback (NewestFrame.consumer), right after it drained its socket, instead of in a task
        it would wake: no event-loop iteration (and nothing else the loop has ready) between a
        frame and its setpoints. This task owns that consumer: an exception in a cycle is raised
        here, into the TaskGroup; cancelling the task removes the consumer, and cycles stop.

        Once the vehicles are armed, every object the program has made so far is frozen out of
        the garbage collector's reach (gc.freeze): a full collection would otherwise walk them
        all (tens of ms on this kind of host) in the middle of the flight; what the flight
        allocates is still collected."""
        import gc

        period = 0.0 if self.opt.control_rate_hz is None else 1.0 / self.opt.control_rate_hz
        t_last = -math.inf
        cycle_done = self._cycle_done
        slot = self.receiver.slot
        estimator, state, frame_times = self.estimator, self.state, self._frame_times
        failed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        frozen = False

        def on_frame() -> None:
            nonlocal t_last, frozen
            obs = slot.take_nowait()
            if obs is None or failed.done():
                return
            try:
                t = obs.t_arrival
                verdicts = estimator.update(t, obs.bar, obs.vehicles[0], obs.vehicles[1])
                state.last_obs = obs
                state.last_verdicts = verdicts
                if "reacquired" in verdicts:
                    self._note_reacquired(verdicts)
                frame_times.append(t)
                if t - t_last >= 0.9 * period:
                    t_last = t
                    est = estimator.estimate(t)
                    state.last_est = est
                    self._cycle(t, est, obs)
                cycle_done.set()  # the vision task sends right after a cycle, never into one
                if not frozen and state.flying:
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

    def _cycle(self, t: float, est: StateEstimate, obs: MocapObservation) -> None:
        """One control cycle. Synchronous on purpose: nothing here awaits, so nothing interleaves.

        The setpoints go out first: before them only what gates a send (a stale or incomplete
        estimate, not streaming, aborted) and what they are made of (the profile's command, the
        law, both setpoints); after them what only observers need (the rest of the cycle's output:
        tensions, cable lengths, errors; the statistics; the supervisor, whose decision gates the
        next cycle's send as it always did; the log record, encoded here on the loop so that no
        thread holds the interpreter while the next frame comes in)."""
        self.stats.cycles += 1
        st = self.state
        if not est.valid or not st.streaming:
            return
        profile = self.profile
        phase = profile.phase
        if phase is not self._phase_seen:
            self._phase_seen = phase
            if profile.transitions:
                self.event(EventKind.PHASE, f"{phase.value}: {profile.transitions[-1][2]}")
        cmd: MotionCommand | None
        if st.flying and not st.aborted:
            cmd = profile.command(t, est)
            sps = self.controller.step_setpoints(t, est, cmd)
        elif st.aborted:
            return  # the autopilots fly now; sending would fight them
        else:
            sps = self._idle_setpoints(est)
            cmd = None
        v0, v1 = self.vehicles
        v0.link.send_attitude_target(sps[0])
        v1.link.send_attitude_target(sps[1])
        latency = self.clock.now() - obs.t_arrival
        # -- both setpoints are on the wire: the rest is for observers ---------------------
        v0.last_sp, v1.last_sp = sps
        out = None
        if cmd is not None:
            out = self.controller.step_finish()
            st.last_cycle = out
            if phase is Phase.PLAN:  # bar airborne, cables taut: the tension formula holds
                tensions = out.tensions
                self.stats.tensions[0].add(float(tensions[0]))
                self.stats.tensions[1].add(float(tensions[1]))
                self.stats.add_error(
                    float(np.linalg.norm(out.position_error)), math.degrees(out.yaw_error)
                )
        self._latencies.append(latency)
        self._t_last_cycle = t
        self._supervise(t)
        if self.log is not None:
            rec = _control_record(
                t, profile.phase, obs, est, cmd, out, sps, latency, profile.plan_time(t)
            )
            self.record("/control", self.log.encode(rec))

    def _idle_setpoints(
        self, est: StateEstimate
    ) -> tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint]:
        """Level attitude, zero thrust, current heading: what is streamed on the ground."""
        out = []
        for i in (0, 1):
            out.append(
                force_to_setpoint(
                    np.array([0.0, 0.0, 1e-3]),
                    None,
                    est.vehicle_yaw(i),
                    self.limits[i].thrust_model,
                    self.limits[i].max_tilt,
                    self.vehicles[i].yaw_offset,
                )
            )
        return out[0], out[1]

    def _note_reacquired(self, verdicts: tuple[str | None, str | None, str | None]) -> None:
        names = (self.receiver.bodies.bar, *self.receiver.bodies.vehicles)
        for name, v in zip(names, verdicts, strict=True):
            if v == "reacquired":
                self.event(EventKind.FAULT, f"mocap: {name} jumped; re-acquired at its new pose")

    async def _vision_task(self) -> None:
        """At vision_rate_hz, each vehicle's newest mocap pose to its autopilot, sent right after
        a control cycle: the loop then has most of a frame period before the next frame, so these
        sends never stand between a frame and its setpoints."""
        period = 1.0 / self.opt.vision_rate_hz
        last_seq = 0
        cycle_done = self._cycle_done
        while True:
            await self.clock.sleep(period)
            cycle_done.clear()
            await cycle_done.wait()  # no frame, no cycle: nothing new to send either
            obs = self.state.last_obs
            if obs is None or obs.seq == last_seq:
                continue  # never re-send an old pose: a stale estimate is worse than none
            last_seq = obs.seq
            gate = self.state.last_verdicts[1:]
            for v, pose, verdict in zip(self.vehicles, obs.vehicles, gate, strict=True):
                if pose is None or verdict not in ("ok", "reacquired"):
                    continue  # the gate rejected it (a jump, a frozen pose): not the autopilot's
                R = frames.rot_enu_flu_to_ned_frd(frames.quat_to_rot(pose.q_wxyz))
                v.link.send_vision(frames.enu_to_ned(pose.position), frames.euler_zyx_from_rot(R))

    async def _logger_task(self) -> None:
        """Every 0.1 s (on the flight's clock), what the queue holds goes to the file in one
        worker-thread call: one hand-over per batch, not one per record (each wakes the loop and
        lets the thread take the interpreter while a frame may be coming in). The /control
        records arrive encoded; the thread only appends them to the MCAP file."""
        if self.log is None:
            await asyncio.Event().wait()
        q = self._log_q
        while True:
            await self.clock.sleep(0.1)  # a cancellation here takes nothing out of the queue
            if q.empty():
                continue
            batch: list[tuple[str, float, Any]] = []
            while not q.empty() and len(batch) < 5000:
                batch.append(q.get_nowait())
            # shielded: a cancellation must not abandon a batch half written in its thread
            self._write_in_flight = asyncio.ensure_future(
                asyncio.to_thread(self._write_batch, batch)
            )
            await asyncio.shield(self._write_in_flight)

    def _write_batch(self, batch: list[tuple[str, float, Any]]) -> None:
        assert self.log is not None
        for topic, t, payload in batch:
            self.log.write(topic, t, payload)

    async def _drain_log(self) -> None:
        if self.log is None:
            return
        if self._write_in_flight is not None:
            await self._write_in_flight  # the logger's last batch, then the rest in order
        batch = []
        while not self._log_q.empty():
            batch.append(self._log_q.get_nowait())
        names = (self.receiver.bodies.bar, *self.receiver.bodies.vehicles)
        self.record("/mocap/gate", self.estimator.gate_counts((names[0], names[1], names[2])))
        self.record("/summary", self._summary().as_json())
        while not self._log_q.empty():
            batch.append(self._log_q.get_nowait())
        await asyncio.to_thread(self._write_batch, batch)

    async def _operator_task(self) -> None:
        while True:
            cmd: OperatorCommand = await self.inbox.get()
            now = self.clock.now()
            self.event(EventKind.COMMAND, f"{cmd.command.value} (from {cmd.source})")
            if cmd.command is Command.CONFIRM:
                if self.awaiting_confirmation:
                    self._confirmed_event.set()
            elif cmd.command is Command.HOLD:
                self.profile.hold(now)
            elif cmd.command is Command.RESUME:
                if self.supervisor.response == Response.HOLD:
                    self.supervisor.operator_resume()
                self.profile.resume(now)
            elif cmd.command is Command.LAND:
                self.profile.request_land(now, f"operator: land (from {cmd.source})")
            elif cmd.command is Command.ABORT:
                self._abort(f"operator abort (from {cmd.source})")
            elif cmd.command is Command.KILL:
                self._abort(f"operator KILL (from {cmd.source})")
                self.state.streaming = False
                await asyncio.gather(*(v.link.disarm(force=True) for v in self.vehicles))
                self.event(EventKind.SAFE, "KILL: both vehicles force-disarmed")

    # -- observers ---------------------------------------------------------------------------
    def safety_state(self) -> tuple[str, str]:
        """(OK | WARN | HOLD | LANDING | ABORT, reason) for the operator."""
        st = self.state
        if st.aborted:
            return "ABORT", st.abort_reason or ""
        ph = self.profile.phase
        if self.profile.land_requested or ph in (
            Phase.LOWER,
            Phase.RELEASE,
            Phase.DESCEND,
            Phase.LANDED,
        ):
            if self.profile.land_requested:
                return "LANDING", "land requested"
            return "LANDING", "plan complete"
        if self.profile.holding:
            return "HOLD", "operator hold"
        out = st.last_cycle
        if out is not None:
            warn = [
                f"{v.vid}: {what}"
                for v, sp, sat in zip(self.vehicles, out.setpoints, out.saturation, strict=True)
                for what, on in (
                    ("tilt limited", sp.tilt_limited),
                    ("thrust saturated", sp.thrust_saturated),
                    ("law saturated", sat.any),
                )
                if on
            ]
            if warn:
                return "WARN", "; ".join(warn)
        return "OK", ""

    def bar_mass_estimate(self) -> float | None:
        """Eq. 15 turned around: m = m_hat - xi_i* k_iz^i m_i (d_j - d_i) / (g d_j), averaged over both
        vehicles (meaningful once the integrators have settled with the bar airborne)."""
        if self.profile.phase is not Phase.PLAN:
            return None
        p, g = self.params, self.ctrl_cfg.gains
        xi = self.controller.xi
        d = (p.d1, p.d2)
        est = []
        for i in (0, 1):
            di, dj = d[i], d[1 - i]
            est.append(
                self.ctrl_cfg.m_hat
                - xi[i] * g[i].ki_z * p.vehicles[i].mass * (dj - di) / (p.g * dj)
            )
        return 0.5 * (est[0] + est[1])

    def snapshot(self) -> FlightSnapshot:
        now = self.clock.now()
        est, out, st = self.state.last_est, self.state.last_cycle, self.state
        safety, reason = self.safety_state()
        plan_t = self.profile.plan_time(now)
        step, nxt = self.profile.step_labels(plan_t)
        vs = []
        for i, v in enumerate(self.vehicles):
            ls = v.link.status()
            sp = out.setpoints[i] if out is not None else None
            vs.append(
                VehicleSnapshot(
                    vehicle_id=v.vid,
                    backend=v.link.settings.backend.value,
                    flavour=v.flavour.value,
                    connected=ls.connected,
                    heartbeat_age_s=None if ls.last_heartbeat is None else now - ls.last_heartbeat,
                    mode=ls.mode_name,
                    armed=ls.armed,
                    in_attitude_mode=ls.in_attitude_mode,
                    battery_pct=ls.battery_remaining,
                    battery_v=ls.battery_voltage,
                    mocap_age_s=None
                    if est is None or not est.vehicles[i].seen
                    else est.vehicles[i].age + (now - est.t),
                    position=None if est is None else _t3(est.vehicles[i].position),
                    position_error_m=None if out is None else out.vehicle_errors[i],
                    thrust=None if sp is None else sp.thrust,
                    thrust_n=None if sp is None else sp.thrust_n,
                    thrust_saturated=bool(sp is not None and sp.thrust_saturated),
                    tilt_deg=None if sp is None else math.degrees(sp.tilt),
                    tilt_limited=bool(sp is not None and sp.tilt_limited),
                    xi=self.controller.xi[i],
                    yaw_offset_deg=math.degrees(v.yaw_offset),
                )
            )
        ref = self.profile.reference
        lat = sorted(self._latencies)
        ft = self._frame_times
        rate = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) > 2 and ft[-1] > ft[0] else None
        n = est.n if est is not None else None
        return FlightSnapshot(
            t=now - self._t0,
            mission=self.mission.name,
            phase=self.profile.phase.value,
            plan_t=plan_t,
            holding=self.profile.holding,
            safety_state=safety,
            safety_reason=reason,
            step=step,
            next_step=nxt,
            bar_position=None if est is None else _t3(est.bar.position),
            reference_position=ref.position if self.state.flying else None,
            bar_yaw_deg=None if n is None else math.degrees(math.atan2(float(n[1]), float(n[0]))),
            reference_yaw_deg=math.degrees(ref.yaw) if self.state.flying else None,
            bar_pitch_deg=None
            if n is None
            else math.degrees(math.asin(max(-1.0, min(1.0, float(n[2]))))),
            position_error_m=None if out is None else float(np.linalg.norm(out.position_error)),
            yaw_error_deg=None if out is None else math.degrees(out.yaw_error),
            tensions_n=None if out is None else (float(out.tensions[0]), float(out.tensions[1])),
            tension_limits_n=self.tension_limits,
            bar_mass_config_kg=self.params.m,
            bar_mass_estimate_kg=self.bar_mass_estimate(),
            latency_ms_p50=None if not lat else 1e3 * lat[len(lat) // 2],
            latency_ms_max=None if not lat else 1e3 * lat[-1],
            mocap_rate_hz=rate,
            vehicles=(vs[0], vs[1]),
            events=tuple((e.t, e.kind.value, e.text) for e in reversed(st.events[-50:])),
            done=self._done,
            awaiting_confirmation=self.awaiting_confirmation,
            armed_any=any(v.link.status().armed for v in self.vehicles),
        )

    # -- summary -----------------------------------------------------------------------------
    def _summary(self) -> FlightSummary:
        self._done = True
        ids = [v.vid for v in self.vehicles]
        tmin = {
            ids[i]: (r.lo if math.isfinite(r.lo) else None)
            for i, r in enumerate(self.stats.tensions)
        }
        tmax = {
            ids[i]: (r.hi if math.isfinite(r.hi) else None)
            for i, r in enumerate(self.stats.tensions)
        }
        # completed: the plan ran to its end and both landed (an early land is safe, not complete)
        completed = (
            (not self.state.aborted)
            and self.profile.phase is Phase.LANDED
            and self.profile.plan_done
        )
        return FlightSummary(
            completed=completed,
            aborted=self.state.aborted,
            abort_reason=self.state.abort_reason
            or (
                None
                if completed or self.profile.phase is not Phase.LANDED
                else "landed before the plan's end (land requested)"
            ),
            duration_s=self.t_rel(),
            bar_pos_err_rms_m=self.stats.rms,
            bar_pos_err_final_m=self.stats.final_pos_err,
            bar_yaw_err_final_deg=self.stats.final_yaw_err_deg,
            tension_min_N=tmin,
            tension_max_N=tmax,
            events=tuple(self.state.events),
            log=str(self.log.path) if self.log is not None else None,
        )


def _control_record(
    t: float,
    phase: Phase,
    obs: MocapObservation,
    est: StateEstimate,
    cmd: MotionCommand | None,
    out: CycleOutput | None,
    sps: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint],
    latency: float,
    plan_t: float | None = None,
) -> dict[str, Any]:
    """The /control record (docs/runtime.md), of plain types: arrays as lists, so that it encodes
    without a to_jsonable pass (the log's bytes are the same either way)."""
    ndarray = np.ndarray

    def _plain(a: Any) -> Any:  # a numpy array as a list of Python numbers
        return a.tolist() if type(a) is ndarray else a

    bar = est.bar
    vs = est.vehicles
    rec: dict[str, Any] = {
        "t": t,
        "phase": phase.value,
        "frame": obs.frame_number,
        "latency_s": latency,
        "bar": {
            "p": _plain(bar.position),
            "v": _plain(bar.velocity),
            "n": _plain(est.n),
            "w": _plain(est.omega),
            "age": bar.age,
        },
        "vehicles": [
            {
                "p": _plain(vs[i].position),
                "v": _plain(vs[i].velocity),
                "r": _plain(vs[i].rotation[:, 2]),
            }
            for i in (0, 1)
        ],
        "setpoints": [
            {
                "q": _plain(sp.q_ned_frd),
                "thrust": sp.thrust,
                "thrust_n": sp.thrust_n,
                "tilt": sp.tilt,
                "tilt_limited": sp.tilt_limited,
                "thrust_saturated": sp.thrust_saturated,
            }
            for sp in sps
        ],
    }
    if cmd is not None:
        rec["ref"] = {
            "p": cmd.reference.position,
            "yaw": cmd.reference.yaw,
            "load": cmd.load_fraction,
        }
    if out is not None:
        rec["u"] = _plain(out.u_world)
        rec["xi"] = out.xi
        rec["tensions"] = _plain(out.tensions)
        rec["cables"] = out.cable_length_measured
        rec["err"] = {"p": _plain(out.position_error), "yaw": out.yaw_error}
        rec["saturation"] = [
            {"x": s.x, "y": s.y, "z": s.z, "i": s.integral} for s in out.saturation
        ]
    rec["plan_t"] = plan_t
    return rec


def unix_time() -> float:
    return time.time()


def default_log_path(mission: Mission, root: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / f"{stamp}-{mission.name}.mcap"


def _t3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
