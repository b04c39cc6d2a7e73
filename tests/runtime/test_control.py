"""The control loop's cycle (flightapp.runtime.control) and the supervisor's observations of it
(flightapp.runtime.supervision.observe), without sockets: what each sequencer state sends, and the
typed result each cycle returns."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from flightapp import frames
from flightapp.clock import ManualClock
from flightapp.config import load_mission
from flightapp.flight.cycle import FlightController, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose, StateEstimate
from flightapp.flight.profile import MotionProfile, Phase, ProfileTiming
from flightapp.links.base import AutopilotStatus
from flightapp.mocap.receiver import BodyMap, MocapObservation, MocapReceiver
from flightapp.runtime.control import ControlLoop, CycleResult
from flightapp.runtime.events import FlightStats
from flightapp.runtime.sequencer import FlightState
from flightapp.runtime.supervision import Geometry, observe

S = FlightState
MISSION = "missions/paper_experiment.yaml"


class SendLink:
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def send_attitude_target(self, sp: Any) -> None:
        self.sent.append(sp)


class Rig:
    def __init__(self) -> None:
        m = load_mission(MISSION)
        self.mission = m
        self.clock = ManualClock(10.0)
        tms = m.thrust_models()
        limits = (VehicleLimits(tms[0]), VehicleLimits(tms[1]))
        self.params = m.system_params()
        traj, end = m.trajectory()
        self.profile = MotionProfile(self.params, traj, end, ProfileTiming())
        self.links = (SendLink(), SendLink())
        self.estimator = MocapEstimator(250.0)
        self.stats = FlightStats()
        self.state = S.PREFLIGHT
        receiver = MocapReceiver(BodyMap("bar", ("a", "b")), self.clock)
        self.loop = ControlLoop(
            self.clock,
            receiver,
            self.estimator,
            FlightController(m.controller_config(), limits),
            self.profile,
            self.links,  # type: ignore[arg-type]
            limits,
            self.stats,
            lambda: self.state,
            None,
        )
        self.supervised: list[CycleResult] = []
        self.records: list[CycleResult] = []
        self.loop.supervise = self.supervised.append
        self.loop.on_record = self.records.append
        self.k = 0
        q_bar = frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), 0.0))
        level = frames.rot_to_quat(np.eye(3))
        # the bar on the floor, each vehicle on the ground beside its end
        self.base = [
            (np.array([0.0, 0.0, 0.02]), q_bar),
            (np.array([0.9, 0.0, 0.1]), level),
            (np.array([-0.9, 0.0, 0.1]), level),
        ]

    def frame(self) -> tuple[float, StateEstimate, MocapObservation]:
        self.k += 1
        self.clock.advance(0.004)
        t = self.clock.now()
        poses = [Pose(p, q) for p, q in self.base]
        self.estimator.update(t, *poses)
        obs = MocapObservation(self.k, self.k, t, t, 0.0, poses[0], (poses[1], poses[2]))
        return t, self.estimator.estimate(t), obs

    def cycle(self, after: float = 0.0) -> CycleResult:
        t, est, obs = self.frame()
        self.clock.advance(after)  # the cycle's own time, for its latency
        res = self.loop.cycle(t, est, obs)
        self.loop.latest = res
        return res


def _warm(rig: Rig) -> None:
    for _ in range(5):  # the estimator needs a few frames to be valid
        rig.cycle()


@pytest.mark.parametrize("state", [s for s in S if not (s.streams_idle or s.streams_profile)])
def test_nothing_is_sent_outside_the_streaming_states(state: FlightState) -> None:
    rig = Rig()
    rig.state = state
    _warm(rig)
    res = rig.cycle()
    assert res.est.valid
    assert res.setpoints is None
    assert res.command is None
    assert res.latency is None
    assert rig.links[0].sent == rig.links[1].sent == []
    assert rig.supervised == rig.records == []
    assert rig.stats.cycles == 6  # every estimate counts as a cycle


@pytest.mark.parametrize("state", list(S))
def test_after_the_control_stopped_every_frame_is_monitored(state: FlightState) -> None:
    rig = Rig()
    monitored: list[tuple[CycleResult, FlightState]] = []
    rig.loop.on_monitor = lambda r, st: monitored.append((r, st))
    rig.state = state
    _warm(rig)
    res = rig.cycle()
    if state in (S.LANDING, S.ABORTING, S.ABORTING_IN_FLIGHT):
        assert len(monitored) == 6  # every frame, the estimate's warm-up too (valid or not)
        assert monitored[-1] == (res, state)
        assert res.setpoints is None
        assert rig.links[0].sent == rig.links[1].sent == []
    else:  # streaming (its /control record), or nothing flew yet, or the flight is over
        assert monitored == []


def test_starting_streams_idle_setpoints_to_both() -> None:
    rig = Rig()
    rig.state = S.STARTING
    _warm(rig)
    res = rig.cycle(after=0.0003)
    assert res.setpoints is not None
    assert res.command is None
    assert res.output is None  # no law ran
    assert [len(lk.sent) for lk in rig.links] == [6, 6]
    assert rig.links[0].sent[-1] is res.setpoints[0]
    assert rig.links[1].sent[-1] is res.setpoints[1]
    for sp in res.setpoints:
        assert sp.thrust == pytest.approx(0.0, abs=1e-3)
        assert sp.tilt == pytest.approx(0.0, abs=1e-9)
    assert res.latency == pytest.approx(0.0003)
    assert res.t_last_sent == res.t
    assert rig.supervised[-1] is res
    assert rig.records[-1] is res


def test_flying_sends_the_law_and_the_result_carries_its_output() -> None:
    rig = Rig()
    rig.state = S.STARTING
    _warm(rig)
    rig.state = S.FLYING
    rig.profile.begin_takeoff(rig.clock.now(), rig.loop.latest.est)  # type: ignore[union-attr]
    res = rig.cycle()
    assert res.command is not None
    assert res.output is not None
    assert res.setpoints == res.output.setpoints
    assert res.phase is Phase.TAKEOFF
    flying = res
    # aborted: nothing is sent; the result carries the law's latest output and the last send
    rig.state = S.ABORTING_IN_FLIGHT
    res = rig.cycle()
    assert res.setpoints is None
    assert res.output is flying.output
    assert res.t_last_sent == flying.t
    assert [len(lk.sent) for lk in rig.links] == [6, 6]  # 5 idle, 1 of the law, none after


def test_the_observations_are_a_pure_function_of_their_inputs() -> None:
    rig = Rig()
    rig.state = S.STARTING
    _warm(rig)
    res = rig.cycle()
    st = AutopilotStatus(connected=True, last_heartbeat=rig.clock.now() - 0.2, battery_remaining=90)
    geo = Geometry(rig.params, ("a", "b"))
    now = res.t + 0.5
    args = (res, (st, st), (True, False), Phase.GROUND, False, (0.1, 0.1), geo, now)
    o1, o2 = observe(*args), observe(*args)
    assert o1 == o2
    assert o1 is not None
    assert o1.loop_gap_s == pytest.approx(0.5)
    assert o1.vehicles[0].link_age_s == pytest.approx(0.7)
    assert o1.vehicles[0].attitude_mode_seen
    assert not o1.vehicles[1].attitude_mode_seen
    assert o1.vehicles[0].tension_n is None  # not in the plan
    assert o1.vehicles[0].cable_length_m == rig.params.vehicles[0].cable_length  # no law yet
    assert o1.vehicles[0].height_m == pytest.approx(0.0, abs=1e-2)
    assert o1.position_error_m is None
    assert not o1.airborne
    # a different time, a different observation: nothing is read from anywhere else
    later = observe(*args[:-1], now + 1.0)
    assert later is not None
    assert later.loop_gap_s == pytest.approx(1.5)
    assert observe(None, *args[1:]) is None
    res2 = replace(res, t_last_sent=None)
    o3 = observe(res2, *args[1:])
    assert o3 is not None
    assert o3.loop_gap_s == 0.0


def test_each_profile_transition_is_announced_once_in_order_after_the_sends() -> None:
    """The phase events come from the profile's transitions, after the cycle's sends; a transition
    no cycle followed (the hand-over right after the profile landed) is announced when the runtime
    flushes them before its next event."""
    rig = Rig()
    seen: list[tuple[Phase, str, int]] = []
    rig.loop.on_phase = lambda ph, why: seen.append((ph, why, len(rig.links[0].sent)))
    rig.state = S.STARTING
    _warm(rig)
    assert seen == []  # nothing transitioned yet
    rig.state = S.FLYING
    rig.profile.begin_takeoff(rig.clock.now(), rig.loop.latest.est)  # type: ignore[union-attr]
    n_before = len(rig.links[0].sent)
    rig.cycle()
    assert [s[0] for s in seen] == [Phase.TAKEOFF]
    assert seen[0][2] == n_before + 1  # announced after this cycle's setpoint went out
    rig.cycle()
    assert len(seen) == 1  # once
    rig.profile.request_land(rig.clock.now())  # TAKEOFF -> DESCEND between cycles
    rig.state = S.LANDING  # ... and no cycle streams it
    rig.cycle()
    assert len(seen) == 1
    rig.loop.flush_transitions()
    assert len(seen) == 2
    assert seen[1][1] == rig.profile.transitions[-1][2]
    rig.loop.flush_transitions()
    assert len(seen) == 2
