"""The sequencer's state machine (flightapp.runtime.sequencer) on a ManualClock against fake links,
without sockets: every transition, every operator command in every state, every safe end."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace

import pytest

from flightapp.clock import ManualClock
from flightapp.flight.profile import Phase
from flightapp.links.base import AutopilotStatus, Backend, CommandResult, LinkSettings
from flightapp.mavlink.modes import Flavour, ModeIntent
from flightapp.runtime.events import EventKind
from flightapp.runtime.operator import Command, OperatorCommand
from flightapp.runtime.sequencer import (
    MAV_LANDED_STATE_ON_GROUND,
    FlightState,
    SequencedVehicle,
    Sequencer,
    SequencerOptions,
)
from flightapp.safety.supervisor import Response

S = FlightState
pytestmark = pytest.mark.timeout(20)


class Gate:
    """A point where a fake waits until the test opens it (open by default)."""

    def __init__(self, closed: bool = False) -> None:
        self.ev = asyncio.Event()
        if not closed:
            self.ev.set()

    async def wait(self) -> None:
        await self.ev.wait()

    def open(self) -> None:
        self.ev.set()


class FakeLink:
    """An autopilot that answers from its status; what it reports is the test's to choose."""

    def __init__(self, clock: ManualClock, name: str) -> None:
        self.clock = clock
        self.settings = LinkSettings(name, Backend.PYMAVLINK, Flavour.PX4, "udpin://fake:0", 1)
        self.st = AutopilotStatus(connected=True, landed_state=MAV_LANDED_STATE_ON_GROUND)
        self.calls: list[str] = []
        self.connect_error: Exception | None = None
        self.connect_gate = Gate()
        self.mode_gate = Gate()  # ATTITUDE
        self.land_gate = Gate()  # LAND
        self.refuse_mode = False
        self.refuse_arm = False
        self.report_mode = True  # the HEARTBEAT shows the attitude mode once acknowledged
        self.report_armed = True
        self.land_disarms_after: float | None = 2.0  # LAND: disarmed (landed) this long after
        self._land_at: float | None = None

    def status(self) -> AutopilotStatus:
        if self._land_at is not None and self.clock.now() >= self._land_at and self.st.armed:
            self.st = replace(self.st, armed=False, landed_state=MAV_LANDED_STATE_ON_GROUND)
        return self.st

    async def wait_connected(self, within: float) -> None:
        self.calls.append("connect")
        await self.connect_gate.wait()
        if self.connect_error is not None:
            raise self.connect_error

    async def set_mode(self, intent: ModeIntent) -> CommandResult:
        self.calls.append(f"mode {intent.value}")
        if intent is ModeIntent.LAND:
            await self.land_gate.wait()
            if self.land_disarms_after is not None:
                self._land_at = self.clock.now() + self.land_disarms_after
            return CommandResult(True, 0, "accepted")
        await self.mode_gate.wait()
        if self.refuse_mode:
            return CommandResult(False, 4, "denied")
        if self.report_mode:
            self.st = replace(self.st, in_attitude_mode=True)
        return CommandResult(True, 0, "accepted")

    async def arm(self, force: bool = False) -> CommandResult:
        self.calls.append("arm")
        await asyncio.sleep(0)
        if self.refuse_arm:
            return CommandResult(False, 4, "denied")
        if self.report_armed:
            self.st = replace(self.st, armed=True, landed_state=2)
        return CommandResult(True, 0, "accepted")

    async def disarm(self, force: bool = False) -> CommandResult:
        self.calls.append("disarm force" if force else "disarm")
        await asyncio.sleep(0)
        self.st = replace(self.st, armed=False)
        return CommandResult(True, 0, "accepted")


@dataclass
class FakeProfile:
    phase: Phase = Phase.GROUND
    calls: list[str] = field(default_factory=list)

    def begin_takeoff(self, t: float, est: object) -> None:
        self.calls.append("takeoff")
        self.phase = Phase.TAKEOFF

    def hold(self, t: float) -> None:
        self.calls.append("hold")

    def resume(self, t: float) -> None:
        self.calls.append("resume")

    def request_land(self, t: float, why: str = "land requested") -> None:
        self.calls.append("land")


@dataclass
class FakeSupervisor:
    response: Response = Response.OK
    resumed: int = 0

    def operator_resume(self) -> bool:
        self.resumed += 1
        return True


class Rig:
    def __init__(self, **opts: object) -> None:
        self.clock = ManualClock(100.0)
        self.links = (FakeLink(self.clock, "a"), FakeLink(self.clock, "b"))
        self.profile = FakeProfile()
        self.supervisor = FakeSupervisor()
        self.events: list[tuple[EventKind, str]] = []
        self.preflight_failures: list[str] = []
        self.preflight_gate = Gate()
        self.preflight_error: Exception | None = None
        self.confirm_gate = Gate()
        self.confirm_answer = True
        self.flight_ticks = 10  # watch ticks until the profile reports LANDED
        self.watch_times: list[float] = []
        self.estimate: object | None = object()
        o: dict[str, object] = {"assume_yes": True, "land_timeout_s": 30.0}
        o.update(opts)
        self.seq = Sequencer(
            self.clock,
            (
                SequencedVehicle("a", self.links[0], Flavour.PX4),  # type: ignore[arg-type]
                SequencedVehicle("b", self.links[1], Flavour.ARDUPILOT),  # type: ignore[arg-type]
            ),
            self.profile,
            self.supervisor,
            SequencerOptions(confirm=self._confirm, **o),  # type: ignore[arg-type]
            lambda k, t: self.events.append((k, t)),
            self._preflight,
            lambda: self.estimate,  # type: ignore[arg-type,return-value]
            self._watch,
        )

    async def _preflight(self) -> list[str]:
        await self.preflight_gate.wait()
        await self.clock.sleep(1.0)
        if self.preflight_error is not None:
            raise self.preflight_error
        return self.preflight_failures

    async def _confirm(self, prompt: str) -> bool:
        await self.confirm_gate.wait()
        return self.confirm_answer

    def _watch(self, now: float) -> None:
        self.watch_times.append(now)
        if len(self.watch_times) >= self.flight_ticks:
            self.profile.phase = Phase.LANDED

    def measure(self, speed: Callable[[float], float | None]) -> Rig:
        """The fastest body's speed at t on the rig's clock: the sequencer waits for the rest."""
        self.seq.fastest = lambda: speed(self.clock.now())
        return self

    def states(self) -> list[FlightState]:
        return [s for _, s in self.seq.transitions]

    def texts(self, kind: EventKind | None = None) -> list[str]:
        return [t for k, t in self.events if kind is None or k is kind]

    def calls(self) -> list[str]:
        return self.links[0].calls

    def armed(self) -> bool:
        return any(lk.status().armed for lk in self.links)

    async def run(self) -> None:
        await asyncio.wait_for(self.seq.run(), 10.0)

    async def run_until(self, state: FlightState) -> asyncio.Task[None]:
        task = asyncio.ensure_future(self.seq.run())
        for _ in range(100000):
            if self.seq.state is state or task.done():
                break
            await asyncio.sleep(0)
        assert self.seq.state is state, f"never reached {state} (at {self.seq.state})"
        return task


NORMAL = [S.CONNECTING, S.PREFLIGHT, S.STARTING, S.FLYING, S.HANDING_OVER, S.LANDING, S.ENDED]


# -- the transitions ---------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_a_normal_flight_goes_through_every_state_in_order() -> None:
    rig = Rig()
    await rig.run()
    assert rig.states() == NORMAL
    assert not rig.seq.aborted
    assert rig.calls() == ["connect", "mode attitude", "arm", "mode land"]
    assert not rig.armed()
    assert rig.texts(EventKind.SAFE) == ["both vehicles armed", "both vehicles disarmed"]
    assert "landed: handing over to the autopilots' landing" in rig.texts(EventKind.PHASE)
    assert rig.profile.calls == ["takeoff"]
    # idle setpoints streamed 1 s before the attitude mode was asked (PX4 wants them first)
    t = dict((s, t) for t, s in rig.seq.transitions)
    assert t[S.FLYING] - t[S.STARTING] == pytest.approx(1.0, abs=0.1)
    # the supervisor's tick every 0.05 s while flying
    gaps = {round(b - a, 6) for a, b in itertools.pairwise(rig.watch_times)}
    assert gaps == {0.05}
    rig.seq.finish()
    assert rig.seq.state is S.DONE


@pytest.mark.parametrize(
    ("state", "streams_idle", "streams_profile", "flying", "supervised"),
    [
        (S.CONNECTING, False, False, False, False),
        (S.PREFLIGHT, False, False, False, False),
        (S.CONFIRMING, False, False, False, False),
        (S.AWAITING_CONFIRMATION, False, False, False, False),
        (S.STARTING, True, False, False, False),
        (S.FLYING, False, True, True, True),
        (S.HANDING_OVER, False, True, True, True),
        (S.LANDING, False, False, True, True),
        (S.ABORTING, False, False, False, False),
        (S.ABORTING_IN_FLIGHT, False, False, True, False),
        (S.ENDED, False, False, False, False),
        (S.DONE, False, False, False, False),
    ],
)
def test_what_each_state_lets_the_runtime_do(
    state: FlightState, streams_idle: bool, streams_profile: bool, flying: bool, supervised: bool
) -> None:
    assert state.streams_idle is streams_idle
    assert state.streams_profile is streams_profile
    assert state.flying is flying
    assert state.supervised is supervised


@pytest.mark.asyncio
async def test_no_connection_aborts_with_nothing_armed() -> None:
    rig = Rig()
    for lk in rig.links:
        lk.connect_error = TimeoutError("a: no HEARTBEAT within 15 s")
    await rig.run()
    assert rig.states() == [S.CONNECTING, S.ABORTING, S.ENDED]
    assert rig.seq.abort_reason == "a: no HEARTBEAT within 15 s"
    assert rig.calls() == ["connect"]


@pytest.mark.asyncio
async def test_a_failed_preflight_aborts_before_anything_arms() -> None:
    rig = Rig()
    rig.preflight_failures = ["mocap: x", "b: GUID_TIMEOUT = 3 s > 1 s"]
    await rig.run()
    assert rig.states() == [S.CONNECTING, S.PREFLIGHT, S.ABORTING, S.ENDED]
    assert rig.seq.abort_reason == "preflight failed: mocap: x; b: GUID_TIMEOUT = 3 s > 1 s"
    assert rig.calls() == ["connect"]


@pytest.mark.asyncio
async def test_an_exception_in_the_flight_ends_in_the_safe_end() -> None:
    rig = Rig()
    rig.preflight_error = RuntimeError("boom")
    await rig.run()
    assert rig.seq.abort_reason == "internal error: RuntimeError('boom')"
    assert rig.states()[-2:] == [S.ABORTING, S.ENDED]


@pytest.mark.parametrize("answer", [True, False])
@pytest.mark.asyncio
async def test_the_operators_answer_on_the_prompt(answer: bool) -> None:
    rig = Rig(assume_yes=False)
    rig.confirm_answer = answer
    await rig.run()
    if answer:
        assert rig.states() == [S.CONNECTING, S.PREFLIGHT, S.CONFIRMING, *NORMAL[2:]]
        assert "take-off confirmed by the operator" in rig.texts(EventKind.COMMAND)
    else:
        assert rig.states() == [S.CONNECTING, S.PREFLIGHT, S.CONFIRMING, S.ABORTING, S.ENDED]
        assert rig.seq.abort_reason == "operator did not confirm"
        assert "take-off declined" in rig.texts(EventKind.COMMAND)
        assert "arm" not in rig.calls()


@pytest.mark.asyncio
async def test_the_dashboards_confirm_command() -> None:
    rig = Rig(assume_yes=False, confirm_via_inbox=True)
    task = await rig.run_until(S.AWAITING_CONFIRMATION)
    assert rig.seq.awaiting_confirmation
    await rig.seq.command(OperatorCommand(Command.CONFIRM, "test"))
    await asyncio.wait_for(task, 10.0)
    assert rig.states() == [S.CONNECTING, S.PREFLIGHT, S.AWAITING_CONFIRMATION, *NORMAL[2:]]
    assert not rig.seq.aborted


@pytest.mark.asyncio
async def test_a_refused_attitude_mode_aborts_and_nothing_was_armed() -> None:
    rig = Rig()
    rig.links[1].refuse_mode = True
    await rig.run()
    assert rig.seq.abort_reason == "b: autopilot refused the attitude mode (denied)"
    assert rig.states()[-3:] == [S.STARTING, S.ABORTING, S.ENDED]
    assert "arm" not in rig.calls()
    assert "mode land" not in rig.calls()  # nothing armed: nothing to land


@pytest.mark.asyncio
async def test_an_attitude_mode_acknowledged_but_never_reported_aborts() -> None:
    rig = Rig()
    rig.links[0].report_mode = False
    await rig.run()
    assert rig.seq.abort_reason == "a: attitude mode acknowledged but not reported within 3 s"
    assert "arm" not in rig.calls()


@pytest.mark.asyncio
async def test_arming_refused_on_one_lands_the_other() -> None:
    rig = Rig()
    rig.links[1].refuse_arm = True
    await rig.run()
    assert rig.seq.abort_reason == "b: arming refused (denied)"
    assert rig.states()[-3:] == [S.STARTING, S.ABORTING, S.ENDED]
    # a armed: both commanded to LAND, a lands and disarms
    assert rig.links[0].calls[-1] == "mode land"
    assert rig.links[1].calls[-1] == "mode land"
    assert "both autopilots commanded to LAND" in rig.texts(EventKind.SAFE)
    assert not rig.armed()


@pytest.mark.asyncio
async def test_armed_acknowledged_but_never_reported_aborts_and_lands() -> None:
    rig = Rig()
    rig.links[0].report_armed = False
    await rig.run()
    assert rig.seq.abort_reason == "a: armed state acknowledged but not reported within 3 s"
    assert rig.links[1].calls[-1] == "mode land"


# -- the safe ends -------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_safe_end_in_flight_abort_lands_both_under_their_autopilots() -> None:
    rig = Rig()
    task = await rig.run_until(S.FLYING)
    rig.seq.abort("supervisor: bar mocap lost")
    assert rig.seq.state is S.ABORTING_IN_FLIGHT  # from now on nothing is sent
    await asyncio.wait_for(task, 10.0)
    assert rig.states()[-3:] == [S.FLYING, S.ABORTING_IN_FLIGHT, S.ENDED]
    assert [lk.calls[-1] for lk in rig.links] == ["mode land", "mode land"]
    assert rig.texts(EventKind.SAFE)[-2:] == [
        "both autopilots commanded to LAND",
        "both vehicles disarmed",
    ]


@pytest.mark.asyncio
async def test_after_an_abort_the_flight_ends_only_once_everything_is_at_rest() -> None:
    t_still: list[float] = []  # the bar comes to rest 3 s after the abort (the vehicles earlier)
    rig = Rig().measure(lambda t: 0.02 if t_still and t >= t_still[0] else 0.8)
    task = await rig.run_until(S.FLYING)
    t_abort = rig.clock.now()
    t_still.append(t_abort + 3.0)
    rig.seq.abort("supervisor: bar mocap lost")
    await asyncio.wait_for(task, 10.0)
    # the links disarm 2 s after LAND; at rest needs both disarmed and 1 s (the dwell) still
    t_ended = rig.seq.transitions[-1][0]
    assert t_ended == pytest.approx(t_abort + 3.0 + 1.0, abs=0.15)  # (polled at 50 ms)
    assert rig.states()[-3:] == [S.FLYING, S.ABORTING_IN_FLIGHT, S.ENDED]
    assert rig.seq.at_rest is True
    assert rig.texts()[-2:] == [
        "both vehicles disarmed",
        "at rest: both disarmed, every body below 0.05 m/s for 1 s",
    ]


@pytest.mark.parametrize(
    ("speed", "ends_after_s", "fault"),
    [
        # still moving: the timeout (4 s after the disarm, 2 s after LAND)
        (0.3, 2.0 + 4.0, "not at rest 4 s after the safe end (fastest body 0.30 m/s)"),
        # mocap lost, no estimate to log: the dwell, not the timeout
        (None, 2.0 + 1.0, "rest not measured: no valid mocap estimate for 1 s"),
    ],
)
@pytest.mark.asyncio
async def test_no_rest_ends_the_flight_logged(
    speed: float | None, ends_after_s: float, fault: str
) -> None:
    rig = Rig(rest_timeout_s=4.0).measure(lambda t: speed)
    task = await rig.run_until(S.LANDING)
    t_land = rig.clock.now()
    await asyncio.wait_for(task, 10.0)
    assert rig.seq.at_rest is False
    assert rig.texts(EventKind.FAULT)[-1] == f"{fault} (disarmed): the log stops here"
    assert rig.seq.transitions[-1][0] == pytest.approx(t_land + ends_after_s, abs=0.2)
    assert rig.states()[-1] is S.ENDED


@pytest.mark.asyncio
async def test_nothing_armed_nothing_to_wait_for() -> None:
    rig = Rig().measure(lambda t: 1.0)
    rig.preflight_failures = ["mocap: bar not tracked"]
    await rig.run()
    assert rig.seq.at_rest is None
    assert not any(t.startswith(("at rest", "not at rest")) for t in rig.texts())


@pytest.mark.asyncio
async def test_safe_end_still_armed_on_the_ground_is_disarmed() -> None:
    rig = Rig(land_timeout_s=5.0)
    for lk in rig.links:
        lk.land_disarms_after = None  # LAND never disarms (the autopilot's auto-disarm is off)
    task = await rig.run_until(S.LANDING)
    for lk in rig.links:  # on the ground, still armed
        lk.st = replace(lk.st, landed_state=MAV_LANDED_STATE_ON_GROUND)
    await asyncio.wait_for(task, 10.0)
    assert [lk.calls[-1] for lk in rig.links] == ["disarm", "disarm"]
    assert not rig.seq.aborted
    assert rig.texts(EventKind.SAFE)[-1] == "both vehicles disarmed"


@pytest.mark.asyncio
async def test_safe_end_still_armed_in_the_air_is_left_landing_and_aborted() -> None:
    rig = Rig(land_timeout_s=5.0)
    rig.links[1].land_disarms_after = None
    task = await rig.run_until(S.LANDING)
    rig.links[1].st = replace(rig.links[1].st, landed_state=2)  # in the air
    await asyncio.wait_for(task, 10.0)
    assert rig.seq.abort_reason == "still armed after 5 s: b"
    assert rig.texts(EventKind.FAULT)[-1] == "b still armed, left in the autopilot's LAND mode"
    assert rig.states()[-3:] == [S.LANDING, S.ABORTING_IN_FLIGHT, S.ENDED]
    assert "disarm" not in rig.links[1].calls


# -- every operator command in every state ----------------------------------------------------
@dataclass(frozen=True)
class Stop:
    """How to hold the sequencer in a state, and open it again."""

    options: dict[str, object]
    hold: Callable[[Rig], None]
    release: Callable[[Rig], Awaitable[None] | None]


def _close(attr: str, on: str = "links") -> Callable[[Rig], None]:
    def hold(rig: Rig) -> None:
        if on == "links":
            for lk in rig.links:
                setattr(lk, attr, Gate(closed=True))
        else:
            setattr(rig, attr, Gate(closed=True))

    return hold


def _open(attr: str, on: str = "links") -> Callable[[Rig], None]:
    def release(rig: Rig) -> None:
        if on == "links":
            for lk in rig.links:
                getattr(lk, attr).open()
        else:
            getattr(rig, attr).open()

    return release


def _nothing(rig: Rig) -> None:
    return None


def _long_flight(rig: Rig) -> None:
    rig.flight_ticks = 10**9


def _land_now(rig: Rig) -> None:
    rig.profile.phase = Phase.LANDED


def _never_disarm(rig: Rig) -> None:
    for lk in rig.links:
        lk.land_disarms_after = None


def _disarm(rig: Rig) -> None:
    for lk in rig.links:
        lk.st = replace(lk.st, armed=False)


async def _confirm_cmd(rig: Rig) -> None:
    await rig.seq.command(OperatorCommand(Command.CONFIRM, "release"))


STOPS: dict[FlightState, Stop] = {
    S.CONNECTING: Stop({}, _close("connect_gate"), _open("connect_gate")),
    S.PREFLIGHT: Stop({}, _close("preflight_gate", "rig"), _open("preflight_gate", "rig")),
    S.CONFIRMING: Stop(
        {"assume_yes": False}, _close("confirm_gate", "rig"), _open("confirm_gate", "rig")
    ),
    S.AWAITING_CONFIRMATION: Stop(
        {"assume_yes": False, "confirm_via_inbox": True}, _nothing, _confirm_cmd
    ),
    S.STARTING: Stop({}, _close("mode_gate"), _open("mode_gate")),
    S.FLYING: Stop({}, _long_flight, _land_now),
    S.HANDING_OVER: Stop({}, _close("land_gate"), _open("land_gate")),
    S.LANDING: Stop({}, _never_disarm, _disarm),
}
BEFORE_ARMING = {S.CONNECTING, S.PREFLIGHT, S.CONFIRMING, S.AWAITING_CONFIRMATION, S.STARTING}


@pytest.mark.parametrize("command", list(Command))
@pytest.mark.parametrize("state", list(STOPS))
@pytest.mark.asyncio
async def test_every_operator_command_in_every_state(state: FlightState, command: Command) -> None:
    stop = STOPS[state]
    rig = Rig(**stop.options)
    stop.hold(rig)
    task = await rig.run_until(state)
    await rig.seq.command(OperatorCommand(command, "test"))
    r = stop.release(rig)
    if r is not None:
        await r
    await asyncio.wait_for(task, 10.0)
    seq = rig.seq
    assert seq.state is S.ENDED
    assert not rig.armed()  # every way out: nothing armed (the fakes' LAND lands)
    arms = "arm" in rig.calls()
    if command in (Command.ABORT, Command.KILL):
        assert seq.abort_reason == (
            "operator abort (from test)"
            if command is Command.ABORT
            else "operator KILL (from test)"
        )
        # aborted before arming: nothing is armed afterwards; aborted in flight: both land
        assert arms is (state not in BEFORE_ARMING)
        after = rig.states()[rig.states().index(state) + 1]
        assert after is (S.ABORTING if state in BEFORE_ARMING else S.ABORTING_IN_FLIGHT)
        if command is Command.KILL:
            assert [lk.calls.count("disarm force") for lk in rig.links] == [1, 1]
            assert "KILL: both vehicles force-disarmed" in rig.texts(EventKind.SAFE)
        if state is S.FLYING and command is Command.ABORT:
            assert "both autopilots commanded to LAND" in rig.texts(EventKind.SAFE)
        if state is S.HANDING_OVER:  # the LAND already under way is the safe end's
            assert [lk.calls.count("mode land") for lk in rig.links] == [1, 1]
        return
    # the others never end the flight early
    assert not seq.aborted, seq.abort_reason
    assert arms
    assert rig.states()[-1] is S.ENDED
    forwarded = {Command.HOLD: ["hold"], Command.RESUME: ["resume"], Command.LAND: ["land"]}
    assert [c for c in rig.profile.calls if c != "takeoff"] == forwarded.get(command, [])
    if command is Command.CONFIRM:
        # a CONFIRM counts only while the dashboard is asked (here: it is what released it)
        assert (S.AWAITING_CONFIRMATION in rig.states()) is (state is S.AWAITING_CONFIRMATION)


@pytest.mark.asyncio
async def test_a_confirm_before_the_question_does_not_confirm_it() -> None:
    rig = Rig(assume_yes=False, confirm_via_inbox=True)
    rig.preflight_gate = Gate(closed=True)
    task = await rig.run_until(S.PREFLIGHT)
    await rig.seq.command(OperatorCommand(Command.CONFIRM, "early"))
    rig.preflight_gate.open()
    for _ in range(1000):
        await asyncio.sleep(0)
    assert rig.seq.state is S.AWAITING_CONFIRMATION  # still asking
    await rig.seq.command(OperatorCommand(Command.ABORT, "test"))
    await asyncio.wait_for(task, 10.0)
    assert "arm" not in rig.calls()


@pytest.mark.parametrize("response", [Response.HOLD, Response.LAND, Response.OK])
@pytest.mark.asyncio
async def test_resume_releases_a_supervisor_hold_only(response: Response) -> None:
    rig = Rig()
    rig.supervisor.response = response
    await rig.seq.command(OperatorCommand(Command.RESUME, "test"))
    assert rig.supervisor.resumed == (1 if response is Response.HOLD else 0)
    assert rig.profile.calls == ["resume"]


@pytest.mark.parametrize("command", list(Command))
@pytest.mark.asyncio
async def test_commands_after_the_end(command: Command) -> None:
    rig = Rig()
    await rig.run()
    await rig.seq.command(OperatorCommand(command, "late"))
    assert rig.seq.state is S.ENDED  # the end is the end
