"""The sequencer: the flight's one state machine, its operator commands and its safe end.

    CONNECTING -> PREFLIGHT -> CONFIRMING | AWAITING_CONFIRMATION -> STARTING -> FLYING
        -> HANDING_OVER -> LANDING -> ENDED -> DONE
    any state before ENDED --abort--> ABORTING (nothing of ours in the air)
                                    | ABORTING_IN_FLIGHT (armed under our control)
    ABORTING* --safe end--> ENDED
    (the safe end of anything that armed waits, LANDING / ABORTING*, until both are disarmed and
    every body is at rest, or a timeout: the control loop logs each frame meanwhile, /monitor)

What each state lets the rest of the runtime do is a property of the state (`FlightState`): the
control loop streams idle setpoints in STARTING and flies the profile in FLYING and HANDING_OVER;
the supervisor acts while FLYING or HANDING_OVER; nothing is sent once aborted (the autopilots fly
then, and sending would fight them).

Every way out goes through `safe_end`, which leaves no vehicle armed without supervision: either
both are disarmed on the ground, or both are in their autopilot's own LAND mode and watched until
they disarm. The sequencer talks to the links only through `flightapp.links.base.VehicleLink`, to
time only through the injected clock: its tests (tests/runtime/test_sequencer.py) run it on a
`ManualClock` against fake links, without sockets.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

from flightapp.clock import Clock
from flightapp.flight.estimator import StateEstimate
from flightapp.flight.profile import Phase
from flightapp.links.base import AutopilotStatus, VehicleLink
from flightapp.mavlink.modes import Flavour, ModeIntent
from flightapp.runtime.events import EventKind
from flightapp.runtime.operator import Command, OperatorCommand, prompt_line
from flightapp.safety.supervisor import Response

log = logging.getLogger(__name__)

MAV_LANDED_STATE_ON_GROUND = 1


class FlightState(Enum):
    CONNECTING = "connecting"
    PREFLIGHT = "preflight"
    CONFIRMING = "confirming"  # asking the operator on stdin (or the confirm callback)
    AWAITING_CONFIRMATION = "awaiting confirmation"  # asking the dashboard: a CONFIRM command
    STARTING = "starting"  # idle setpoints streamed; attitude mode, arming
    FLYING = "flying"  # armed, the motion profile flown
    HANDING_OVER = "handing over"  # the profile landed: the autopilots' LAND being commanded
    LANDING = "landing"  # in the autopilots' LAND, watched until they disarm
    ABORTING = "aborting"  # aborted with nothing of ours under control in the air
    ABORTING_IN_FLIGHT = "aborting in flight"  # aborted while armed under our control
    ENDED = "ended"  # the safe end is over
    DONE = "done"  # the summary is written

    @property
    def streams_idle(self) -> bool:
        """The control loop sends level, zero-thrust setpoints (on the ground, before arming)."""
        return self is FlightState.STARTING

    @property
    def streams_profile(self) -> bool:
        """The control loop sends the profile's setpoints."""
        return self in (FlightState.FLYING, FlightState.HANDING_OVER)

    @property
    def flying(self) -> bool:
        """Armed and under our control (until the safe end is over)."""
        return self in (
            FlightState.FLYING,
            FlightState.HANDING_OVER,
            FlightState.LANDING,
            FlightState.ABORTING_IN_FLIGHT,
        )

    @property
    def aborting(self) -> bool:
        return self in (FlightState.ABORTING, FlightState.ABORTING_IN_FLIGHT)

    @property
    def supervised(self) -> bool:
        """The supervisor's decisions are carried out (flying, not aborted)."""
        return self.flying and not self.aborting

    @property
    def monitored(self) -> bool:
        """Our control stopped but the vehicles may still move (their LAND, a fall): the control
        loop logs each frame (/monitor) until the sequencer saw everything at rest."""
        return self in (
            FlightState.LANDING,
            FlightState.ABORTING,
            FlightState.ABORTING_IN_FLIGHT,
        )

    @property
    def over(self) -> bool:
        return self in (FlightState.ENDED, FlightState.DONE)


class Profile(Protocol):
    """What the sequencer needs of the motion profile (flightapp.flight.profile.MotionProfile)."""

    phase: Phase

    def begin_takeoff(self, t: float, est: StateEstimate) -> None: ...
    def hold(self, t: float) -> None: ...
    def resume(self, t: float) -> None: ...
    def request_land(self, t: float, why: str = ...) -> None: ...


class SupervisorControl(Protocol):
    @property
    def response(self) -> Response: ...
    def operator_resume(self) -> object: ...


@dataclass(frozen=True, slots=True)
class SequencerOptions:
    connect_timeout_s: float = 15.0
    land_timeout_s: float = 30.0
    assume_yes: bool = False
    confirm_via_inbox: bool = False
    confirm: Callable[[str], Awaitable[bool]] | None = None  # None: the stdin prompt
    prompt: str = "Type 'fly' to arm both vehicles and take off: "
    # at rest: every body (bar, vehicles) slower than rest_speed_mps for rest_dwell_s, both
    # disarmed; the bar settles on the ground within a second or two of its touchdown
    rest_speed_mps: float = 0.05
    rest_dwell_s: float = 1.0
    rest_timeout_s: float = 10.0  # after both disarmed (or the land timeout): logged, then over


@dataclass(slots=True)
class SequencedVehicle:
    vid: str
    link: VehicleLink
    flavour: Flavour
    attitude_mode_seen: bool = False  # the autopilot's HEARTBEAT has shown the attitude mode


Emit = Callable[[EventKind, str], None]


class Sequencer:
    def __init__(
        self,
        clock: Clock,
        vehicles: tuple[SequencedVehicle, SequencedVehicle],
        profile: Profile,
        supervisor: SupervisorControl,
        options: SequencerOptions,
        emit: Emit,
        preflight: Callable[[], Awaitable[list[str]]],
        latest_estimate: Callable[[], StateEstimate | None],
        watch: Callable[[float], None],
        fastest: Callable[[], float | None] | None = None,
    ) -> None:
        self.clock = clock
        self.vehicles = vehicles
        self.profile = profile
        self.supervisor = supervisor
        self.opt = options
        self.emit = emit
        self.preflight = preflight
        self.latest_estimate = latest_estimate
        self.watch = watch  # the supervisor's tick outside the control loop
        # the fastest body's speed now [m/s] (None: not measured); None: no wait for the rest
        self.fastest = fastest
        self.at_rest: bool | None = None  # after the safe end: None when nothing had armed
        self.state = FlightState.CONNECTING
        self.transitions: list[tuple[float, FlightState]] = [(clock.now(), self.state)]
        self.abort_reason: str | None = None
        self._confirmed = asyncio.Event()
        self._aborted = asyncio.Event()

    # -- what the rest of the runtime reads ---------------------------------------------------
    @property
    def aborted(self) -> bool:
        return self.abort_reason is not None

    @property
    def awaiting_confirmation(self) -> bool:
        return self.state is FlightState.AWAITING_CONFIRMATION

    def _to(self, state: FlightState) -> None:
        if self.state is state:
            return
        # once aborted, the only way on is the end: nothing may arm or stream again
        assert not self.state.aborting or state.over, f"{self.state} -> {state}"
        log.debug("sequencer: %s -> %s", self.state.value, state.value)
        self.state = state
        self.transitions.append((self.clock.now(), state))

    # -- the flight ------------------------------------------------------------------------
    async def run(self) -> None:
        """The flight from connect to its end state; any failure ends in the safe end, logged."""
        try:
            await self._fly()
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.exception("sequencer failed")
            self.abort(f"internal error: {exc!r}")
            await self.safe_end()
        if not self.state.over:  # aborted before anything armed: the safe end had nothing to do
            self._to(FlightState.ENDED)

    async def _fly(self) -> None:
        self.emit(EventKind.PHASE, "connect")
        try:
            await asyncio.gather(
                *(v.link.wait_connected(self.opt.connect_timeout_s) for v in self.vehicles)
            )
        except Exception as exc:
            self.abort(str(exc))
            return  # nothing armed
        if self.aborted:  # an operator's abort while connecting
            return
        self.emit(EventKind.LINK, "both autopilots answered")
        self._to(FlightState.PREFLIGHT)
        failures = await self.preflight()
        if failures:
            self.abort("preflight failed: " + "; ".join(failures))
            return
        if self.aborted:  # an operator's abort during the preflight
            return
        if not await self._confirm():
            self.abort("operator did not confirm")  # (no-op when an abort ended the question)
            return
        # stream idle setpoints before asking for the attitude mode (PX4 wants >2 Hz beforehand)
        self._to(FlightState.STARTING)
        await self.clock.sleep(1.0)
        if self.aborted:
            await self.safe_end()
            return
        for v in self.vehicles:
            res = await v.link.set_mode(ModeIntent.ATTITUDE)
            if self.aborted:
                await self.safe_end()
                return
            if not res:
                self.abort(f"{v.vid}: autopilot refused the attitude mode ({res.text})")
                await self.safe_end()
                return
        if not await self._reported(lambda st: st.in_attitude_mode, "attitude mode"):
            await self.safe_end()
            return
        for v in self.vehicles:
            v.attitude_mode_seen = True
        self.emit(EventKind.LINK, "both autopilots in attitude mode")
        results = await asyncio.gather(*(v.link.arm() for v in self.vehicles))
        if self.aborted:  # an operator's abort (or KILL) while arming
            await self.safe_end()
            return
        for v, res in zip(self.vehicles, results, strict=True):
            if not res:
                texts = "; ".join(v.link.status().statustexts[-2:])
                self.abort(f"{v.vid}: arming refused ({res.text}{': ' + texts if texts else ''})")
                await self.safe_end()
                return
        if not await self._reported(lambda st: st.armed, "armed state"):
            await self.safe_end()
            return
        self._to(FlightState.FLYING)
        self.emit(EventKind.SAFE, "both vehicles armed")
        est = self.latest_estimate()
        assert est is not None  # preflight saw every body
        self.profile.begin_takeoff(self.clock.now(), est)
        # the control loop flies the profile; the sequencer watches for its end or an abort
        while not self.aborted and self.profile.phase is not Phase.LANDED:
            self.watch(self.clock.now())
            await self.clock.sleep(0.05)
        await self.safe_end()

    async def _reported(
        self, pred: Callable[[AutopilotStatus], bool], what: str, within: float = 3.0
    ) -> bool:
        """An ACK is not the state: wait for the HEARTBEAT that shows it on both vehicles."""
        t_end = self.clock.now() + within
        while not all(pred(v.link.status()) for v in self.vehicles):
            if self.aborted:
                return False
            if self.clock.now() > t_end:
                late = [v.vid for v in self.vehicles if not pred(v.link.status())]
                self.abort(
                    f"{', '.join(late)}: {what} acknowledged but not reported within {within:g} s"
                )
                return False
            await self.clock.sleep(0.02)
        return True

    async def _confirm(self) -> bool:
        if self.opt.assume_yes:
            self.emit(EventKind.COMMAND, "take-off confirmed (--yes)")
            return True
        if self.opt.confirm_via_inbox:
            self._to(FlightState.AWAITING_CONFIRMATION)
            self.emit(EventKind.INFO, "preflight passed: waiting for the operator's confirmation")
            confirmed = asyncio.ensure_future(self._confirmed.wait())
            aborted = asyncio.ensure_future(self._aborted.wait())
            try:
                await asyncio.wait({confirmed, aborted}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                confirmed.cancel()
                aborted.cancel()
            if self.aborted:
                return False
            self.emit(EventKind.COMMAND, "take-off confirmed by the operator")
            return True
        self._to(FlightState.CONFIRMING)
        ask = self.opt.confirm
        prompt = self.opt.prompt
        if ask is None:
            # None: aborted meanwhile (Ctrl-C); "": no terminal to ask. Neither is a yes.
            answer = await prompt_line(prompt, self._aborted)
            ok = answer is not None and answer.strip().lower() == "fly"
        else:
            ok = await ask(prompt)
        self.emit(
            EventKind.COMMAND, "take-off confirmed by the operator" if ok else "take-off declined"
        )
        if self.aborted:  # aborted while the question was open
            return False
        return ok

    # -- aborts and the safe end -------------------------------------------------------------
    def abort(self, reason: str) -> None:
        """The app no longer flies: from now on nothing is sent, the safe end lands both."""
        if self.aborted:
            return
        self.abort_reason = reason
        self._aborted.set()
        if not self.state.over:
            self._to(FlightState.ABORTING_IN_FLIGHT if self.state.flying else FlightState.ABORTING)
        self.emit(EventKind.FAULT, f"abort: {reason}")

    async def safe_end(self) -> None:
        """The single way out: both disarmed on the ground, or both landing under their autopilots."""
        armed = [v.link.status().armed for v in self.vehicles]
        flew = any(armed) or self.state.flying
        if self.state is FlightState.ABORTING_IN_FLIGHT or (self.aborted and any(armed)):
            # the app can no longer be trusted to control: the autopilots' own landing, both at once
            await asyncio.gather(*(v.link.set_mode(ModeIntent.LAND) for v in self.vehicles))
            self.emit(EventKind.SAFE, "both autopilots commanded to LAND")
        elif self.state.streams_profile:
            self._to(FlightState.HANDING_OVER)
            self.emit(EventKind.PHASE, "landed: handing over to the autopilots' landing")
            await asyncio.gather(*(v.link.set_mode(ModeIntent.LAND) for v in self.vehicles))
            if self.state is FlightState.HANDING_OVER:  # not aborted meanwhile
                self._to(FlightState.LANDING)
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
            self.abort(f"still armed after {self.opt.land_timeout_s:g} s: {', '.join(still)}")
            self.emit(
                EventKind.FAULT,
                f"{', '.join(still)} still armed, left in the autopilot's LAND mode",
            )
        else:
            self.emit(EventKind.SAFE, "both vehicles disarmed")
        if flew and self.fastest is not None:
            await self._until_at_rest(self.fastest)
        self._to(FlightState.ENDED)

    async def _until_at_rest(self, fastest: Callable[[], float | None]) -> None:
        """Disarmed is not still: a bar handed to the autopilots' LAND is still coming down. The
        flight goes on being logged until both are disarmed and every body is still for the
        dwell, or the timeout (logged): the log then holds the whole descent."""
        opt = self.opt
        t_end = self.clock.now() + opt.rest_timeout_s
        still_since: float | None = None
        unmeasured_since: float | None = None
        speed: float | None = None
        while True:
            now = self.clock.now()
            speed = fastest()
            armed = any(v.link.status().armed for v in self.vehicles)
            if speed is None:  # no valid estimate (mocap lost): nothing to log, nothing to wait for
                unmeasured_since = now if unmeasured_since is None else unmeasured_since
                if now - unmeasured_since >= opt.rest_dwell_s:
                    break
            else:
                unmeasured_since = None
            if not armed and speed is not None and speed < opt.rest_speed_mps:
                still_since = now if still_since is None else still_since
                if now - still_since >= opt.rest_dwell_s:
                    self.at_rest = True
                    self.emit(
                        EventKind.SAFE,
                        f"at rest: both disarmed, every body below {opt.rest_speed_mps:g} m/s "
                        f"for {opt.rest_dwell_s:g} s",
                    )
                    return
            else:
                still_since = None
            if now >= t_end:
                break
            await self.clock.sleep(0.05)
        self.at_rest = False
        if speed is None:
            what = f"rest not measured: no valid mocap estimate for {opt.rest_dwell_s:g} s"
        else:
            what = (
                f"not at rest {opt.rest_timeout_s:g} s after the safe end "
                f"(fastest body {speed:.2f} m/s)"
            )
        self.emit(
            EventKind.FAULT,
            f"{what} ({'armed' if armed else 'disarmed'}): the log stops here",
        )

    def finish(self) -> None:
        """The summary is written: the flight is DONE (what the dashboard waits for to quit)."""
        self._to(FlightState.DONE)

    # -- the operator ------------------------------------------------------------------------
    async def command(self, cmd: OperatorCommand) -> None:
        """One operator command (the event naming it is the caller's)."""
        now = self.clock.now()
        if cmd.command is Command.CONFIRM:
            if self.awaiting_confirmation:
                self._confirmed.set()
        elif cmd.command is Command.HOLD:
            self.profile.hold(now)
        elif cmd.command is Command.RESUME:
            if self.supervisor.response == Response.HOLD:
                self.supervisor.operator_resume()
            self.profile.resume(now)
        elif cmd.command is Command.LAND:
            self.profile.request_land(now, f"operator: land (from {cmd.source})")
        elif cmd.command is Command.ABORT:
            self.abort(f"operator abort (from {cmd.source})")
        elif cmd.command is Command.KILL:
            self.abort(f"operator KILL (from {cmd.source})")
            await asyncio.gather(*(v.link.disarm(force=True) for v in self.vehicles))
            self.emit(EventKind.SAFE, "KILL: both vehicles force-disarmed")
