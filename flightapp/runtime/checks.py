"""Preflight orchestration: what the runtime measures before anything arms, judged by the pure
checks of flightapp.safety.preflight and the parameter policy of flightapp.safety.autopilot_params.

Measures: a fresh pose of every body, each body's mocap rate over MOCAP_RATE_WINDOW_S (through a
subscription to the receiver: nobody's frame hook is replaced), each link's heartbeat, ground
state, battery and attitude against mocap (and the heading offset it finds), the geometry, the
thrust headroom, the autopilots' safety parameters read back, the stability certificate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from flightapp.clock import Clock
from flightapp.config.limits import limits_from_mission
from flightapp.config.linkbudget import link_budgets
from flightapp.config.loader import Mission
from flightapp.core.analysis import analyze
from flightapp.core.model import tension_at_equilibrium
from flightapp.flight.cycle import VehicleLimits
from flightapp.flight.estimator import StateEstimate
from flightapp.mocap.receiver import MocapReceiver, find_body
from flightapp.mocap.wire import MocapFrame
from flightapp.runtime.events import EventKind
from flightapp.runtime.sequencer import SequencedVehicle
from flightapp.safety import autopilot_params, preflight
from flightapp.safety.bandwidth import check_budget

MOCAP_RATE_WINDOW_S = 1.0  # preflight measures each body's mocap rate over this window


@dataclass(frozen=True, slots=True)
class PreflightOutcome:
    failures: list[str]
    yaw_offsets: tuple[float, float]  # autopilot heading - mocap heading [rad], per vehicle


class Preflight:
    def __init__(
        self,
        mission: Mission,
        clock: Clock,
        receiver: MocapReceiver,
        vehicles: tuple[SequencedVehicle, SequencedVehicle],
        limits: tuple[VehicleLimits, VehicleLimits],
        mocap_rate_hz: float,
        mocap_timeout_s: float,
        latest_estimate: Callable[[], StateEstimate | None],
        emit: Callable[[EventKind, str], None],
    ) -> None:
        self.mission = mission
        self.clock = clock
        self.receiver = receiver
        self.vehicles = vehicles
        self.limits = limits
        self.mocap_rate = mocap_rate_hz
        self.mocap_timeout_s = mocap_timeout_s
        self.latest_estimate = latest_estimate
        self.emit = emit
        self.params = mission.system_params()
        self.ctrl_cfg = mission.controller_config()

    async def run(self) -> PreflightOutcome:
        self.emit(EventKind.PHASE, "preflight")
        fails: list[str] = []
        none = (0.0, 0.0)
        t_end = self.clock.now() + self.mocap_timeout_s
        while self.clock.now() < t_end:
            est = self.latest_estimate()
            if est is not None and est.valid:
                break
            await self.clock.sleep(0.05)
        est = self.latest_estimate()
        if est is None or not est.valid:
            names = [self.receiver.bodies.bar, *self.receiver.bodies.vehicles]
            missing = [n for n, b in zip(names, _bodies(est), strict=True) if not b]
            fails.append(
                f"mocap: no fresh pose of {', '.join(missing) or 'any body'} within {self.mocap_timeout_s:g} s"
            )
            return PreflightOutcome(fails, none)
        # the pure checks (flightapp/safety/preflight.py): each result has its value and limit
        lim = limits_from_mission(self.mission).preflight
        results = await self._mocap_rate_checks(lim)
        est = self.latest_estimate()
        if est is None or not est.valid:  # lost during the rate window
            fails += [r.message for r in preflight.failures(results)]
            fails.append("mocap: poses went stale during preflight")
            for f in fails:
                self.emit(EventKind.CHECK, f"FAILED {f}")
            return PreflightOutcome(fails, none)
        now = self.clock.now()
        offsets = [0.0, 0.0]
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
                offsets[i] = preflight.heading_offset(st.attitude_ned, est.vehicles[i].rotation)
        # each link's bandwidth budget (flightapp.safety.bandwidth)
        results += [check_budget(b) for b in link_budgets(self.mission.config)]
        ids = (self.vehicles[0].vid, self.vehicles[1].vid)
        results += preflight.check_geometry(est, self.params, ids, lim)
        static = tension_at_equilibrium(self.params)
        for i, v in enumerate(self.vehicles):
            share = float(self.ctrl_cfg.params.vehicles[i].mass * self.params.g + static[i])
            results.append(
                preflight.check_thrust_headroom(
                    v.vid, share, self.limits[i].thrust_model.max_thrust, lim
                )
            )
        for r in results:
            if r.passed:
                self.emit(EventKind.CHECK, r.message)
        fails += [r.message for r in preflight.failures(results)]
        for v in self.vehicles:
            fails += await self._check_params(v)
        rep = analyze(
            self.params, self.ctrl_cfg.gains, self.ctrl_cfg.m_hat, self.mission.base_gains()
        )
        if not rep.stable:
            fails.append(f"stability certificate: not stable (slowest Re = {rep.margin:+.3f} 1/s)")
        else:
            self.emit(
                EventKind.CHECK, f"stability certificate holds (slowest Re = {rep.margin:+.3f} 1/s)"
            )
        for f in fails:
            self.emit(EventKind.CHECK, f"FAILED {f}")
        return PreflightOutcome(fails, (offsets[0], offsets[1]))

    async def _mocap_rate_checks(
        self, lim: preflight.PreflightLimits
    ) -> list[preflight.CheckResult]:
        """Count, over MOCAP_RATE_WINDOW_S, the frames in which each body is tracked."""
        names = self.receiver.bodies.names()
        seen: tuple[set[int], set[int], set[int]] = (set(), set(), set())

        def count(frame: MocapFrame) -> None:
            for k, name in enumerate(names):
                b = find_body(frame.bodies, name)
                if b is not None and b.valid:
                    seen[k].add(frame.frame_number)  # a set: split (Vicon) frames count once

        unsubscribe = self.receiver.subscribe(count)
        try:
            await self.clock.sleep(MOCAP_RATE_WINDOW_S)
        finally:
            unsubscribe()
        labels = (names[0], self.vehicles[0].vid, self.vehicles[1].vid)
        return [
            preflight.check_mocap_rate(
                labels[k], len(seen[k]), MOCAP_RATE_WINDOW_S, self.mocap_rate, lim
            )
            for k in range(3)
        ]

    async def _check_params(self, v: SequencedVehicle) -> list[str]:
        """The autopilot's safety-relevant parameters, read back and judged (docs/field-kit.md)."""
        max_loss = self.mission.config.safety.max_setpoint_loss_s
        ctx = autopilot_params.ParamContext(max_loss, v.link.settings.own_system)
        fails: list[str] = []
        for rule in autopilot_params.rules(v.flavour):
            why = autopilot_params.judge(v.vid, rule, await v.link.read_param(rule.name), ctx)
            if why is not None:
                fails.append(why)
        return fails


def _bodies(est: StateEstimate | None) -> list[bool]:
    if est is None:
        return [False, False, False]
    return [est.bar.seen, est.vehicles[0].seen, est.vehicles[1].seen]
