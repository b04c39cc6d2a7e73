"""Feeding the supervisor (flightapp.safety.supervisor) and carrying out its decisions.

What the supervisor observes is a pure function (`observe`) of the latest control cycle's result,
the links' statuses, the profile's phase and the time; `SupervisorFeed.tick` runs it from both
places that need it (each control cycle, and the sequencer's 20 Hz tick that notices what only
shows when cycles stop) and turns a new decision into the sequencer's abort, the profile's land or
hold, or an event.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightapp.core.params import SystemParams
from flightapp.flight.profile import MotionProfile, Phase
from flightapp.frames import axis_pitch_deg
from flightapp.links.base import AutopilotStatus
from flightapp.runtime.control import CycleResult
from flightapp.runtime.events import EventKind
from flightapp.safety.supervisor import Observations, Response, Supervisor, VehicleObs


def t3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def bar_pitch_deg(n: Any) -> float:
    """The bar's pitch from its axis n (world ENU): asin(n_z), in degrees."""
    return axis_pitch_deg(float(n[2]))


@dataclass(frozen=True, slots=True)
class Geometry:
    """What `observe` needs of the mission that never changes in flight."""

    params: SystemParams
    ids: tuple[str, str]


def observe(
    result: CycleResult | None,
    statuses: tuple[AutopilotStatus, AutopilotStatus],
    attitude_mode_seen: tuple[bool, bool],
    phase: Phase,
    airborne: bool,
    ground_heights: tuple[float, float],
    geometry: Geometry,
    now: float,
) -> Observations | None:
    """The supervisor's observations at `now` (None before the first estimate); `ground_heights`:
    each vehicle's height on the ground before take-off [m]."""
    if result is None:
        return None
    est, out = result.est, result.output
    in_plan = phase is Phase.PLAN
    params = geometry.params
    vobs = []
    for i in (0, 1):
        ls = statuses[i]
        sp = out.setpoints[i] if out is not None else None
        sat = out.saturation[i].any if out is not None else False
        vobs.append(
            VehicleObs(
                link_age_s=ls.heartbeat_age(now),
                link_drop_fraction=ls.link_tx_drop_fraction,
                armed=ls.armed,
                in_attitude_mode=ls.in_attitude_mode,
                attitude_mode_seen=attitude_mode_seen[i],
                mocap_age_s=est.vehicles[i].age + (now - est.t),
                cable_length_m=out.cable_length_measured[i]
                if out is not None
                else params.vehicles[i].cable_length,
                cable_nominal_m=params.vehicles[i].cable_length,
                tension_n=float(out.tensions[i]) if (out is not None and in_plan) else None,
                saturated=bool(
                    sat or (sp is not None and (sp.tilt_limited or sp.thrust_saturated))
                ),
                battery_pct=ls.battery_remaining,
                position=t3(est.vehicles[i].position),
                height_m=float(est.vehicles[i].position[2]) - ground_heights[i],
                thrust_limited=sp is not None and sp.thrust_saturated,
            )
        )
    t_sent = result.t_last_sent
    return Observations(
        t=now,
        airborne=airborne,
        bar_loaded=in_plan,
        bar_mocap_age_s=est.bar.age + (now - est.t),
        bar_position=t3(est.bar.position),
        bar_tilt_deg=bar_pitch_deg(est.n),
        bar_rate=float(np.linalg.norm(est.omega)),
        position_error_m=float(np.linalg.norm(out.position_error))
        if (out is not None and in_plan)
        else None,
        loop_gap_s=0.0 if t_sent is None else now - t_sent,
        vehicles=(vobs[0], vobs[1]),
        ids=geometry.ids,
    )


class SupervisorFeed:
    """The supervisor and what the runtime does with its decisions."""

    def __init__(
        self,
        supervisor: Supervisor,
        profile: MotionProfile,
        t0: float,
        max_duration_s: float | None,
        emit: Callable[[EventKind, str], None],
        abort: Callable[[str], None],
    ) -> None:
        self.supervisor = supervisor
        self.profile = profile
        self.t0 = t0
        self.max_duration_s = max_duration_s
        self.emit = emit
        self.abort = abort
        self._warned: set[str] = set()

    def tick(self, now: float, obs: Callable[[], Observations | None]) -> None:
        """Feed the supervisor (the caller checked that it is in charge) and carry out its
        decision for the pair. `obs` builds the observations only when they are needed."""
        if self.max_duration_s is not None and now > self.t0 + self.max_duration_s:
            self.abort(f"flight exceeded {self.max_duration_s:g} s")
            return
        o = obs()
        if o is None:
            return
        d = self.supervisor.update(o)
        for name in d.active:
            if name not in self._warned:
                self._warned.add(name)
                self.emit(EventKind.FAULT, f"supervisor: {name} active")
        self._warned &= set(d.active)
        if not d.new:
            return
        detected = (
            f" (detected {d.detected_at - self.t0:.2f} s)" if d.detected_at is not None else ""
        )
        if d.response == Response.AUTOLAND:
            self.abort(f"{d.cause}")
        elif d.response == Response.LAND:
            self.emit(EventKind.FAULT, f"supervisor LAND: {d.cause}{detected}")
            self.profile.request_land(now, f"supervisor: {d.cause}")
        elif d.response == Response.HOLD:
            self.emit(EventKind.FAULT, f"supervisor HOLD: {d.cause}{detected}")
            self.profile.hold(now)
        elif d.response == Response.WARN:
            self.emit(EventKind.FAULT, f"supervisor WARN: {d.cause}")
