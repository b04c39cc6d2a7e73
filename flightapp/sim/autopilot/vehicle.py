"""The mock autopilot's vehicle: its state machine (arming, modes, take-off, landing, failsafes,
reboot) and one control step that flies the mode with the inner loops of controllers.py and writes
an ActuatorCommand to the VehiclePort. No MAVLink and no sockets: commands arrive as method calls,
STATUSTEXTs leave through the injected `notify`, time comes from the injected Clock.

What differs between PX4 and ArduPilot is asked of the flavour (flavour.py), which sees this class
through the VehicleView / VehicleControl Protocols.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock
from flightapp.frames import ned_to_enu
from flightapp.sim.autopilot import battery as bat
from flightapp.sim.autopilot import controllers as ctl
from flightapp.sim.autopilot.config import AutopilotConfig
from flightapp.sim.autopilot.faults import RefuseArming
from flightapp.sim.autopilot.flavour import Behaviour, ClimbRate, Flavour, Mode
from flightapp.sim.autopilot.params import ParamStore
from flightapp.sim.autopilot.setpoints import (
    ATT_IGNORE_ATTITUDE,
    AttitudeTarget,
    PositionTarget,
    VisionEstimate,
    VisionSample,
    fuse_vision,
)
from flightapp.sim.free_vehicle import level_with_yaw
from flightapp.sim.interfaces import ActuatorCommand, FloatArray, VehiclePort, VehicleTruth

log = logging.getLogger(__name__)

M = mavlink

Notify = Callable[[int, str], None]  # (MAV_SEVERITY, text) -> a STATUSTEXT


class Vehicle:
    """One vehicle's autopilot logic; implements flavour.VehicleControl."""

    def __init__(
        self,
        config: AutopilotConfig,
        flavour: Flavour,
        params: ParamStore,
        port: VehiclePort,
        clock: Clock,
        notify: Notify,
    ) -> None:
        self.config = config
        self.flavour = flavour
        self.params = params
        self.port = port
        self.clock = clock
        self.sysid = config.sysid
        self._notify = notify
        # conditions set by faults (kept across a reboot)
        self.refuse_arming: RefuseArming | None = None
        self.reject_offboard = False
        self.rc_present = False  # a pilot (RC) link, set by a pilot takeover
        self.rebooting_until: float = -math.inf
        self.reboot_count = 0
        self.reset()

    def reset(self) -> None:
        """The state at boot (parameters and fault conditions are kept)."""
        now = self.clock.now()
        self.boot_time = now
        self.armed = False
        self.mode: Mode = self.flavour.initial_mode()
        self.mode_entered_at = now
        self.in_failsafe = False
        self.failsafe_action_at: float | None = None
        self.estimate: VisionEstimate | None = None
        self.attitude_target: AttitudeTarget | None = None
        self.position_target: PositionTarget | None = None
        self.setpoint_times: list[float] = []  # recent offboard setpoint arrival times
        self.last_setpoint_kind: Literal["attitude", "pv"] | None = None
        self.home_enu: FloatArray | None = None
        self.took_off = False
        self.ground_since: float | None = None
        self._hold_point_enu: FloatArray | None = None
        self._takeoff_target_z: float | None = None
        self._takeoff_alt = 2.5
        self._hold_yaw_enu = 0.0
        self._vz_integral = 0.0
        self._hover_learned: float | None = None  # the hover-thrust estimate learned in flight
        self.last_gcs_heartbeat: float | None = None
        self._last_control_t: float | None = None
        self._rate_att_enu: FloatArray | None = None
        self.battery_consumed_mah = bat.initial_consumed_mah(self.config.battery)
        self.battery_current_a = 0.0
        self.last_cmd = ActuatorCommand(False, np.eye(3), 0.0)

    # ------------------------------------------------------------------ what the flavour reads
    @property
    def now(self) -> float:
        return self.clock.now()

    @property
    def landed(self) -> bool:
        return self.port.truth().on_ground

    def estimate_valid(self) -> bool:
        e = self.estimate
        return e is not None and self.now - e.t <= self.config.vision_timeout_s

    def battery_remaining(self) -> float:
        return bat.remaining(self.config.battery, self.battery_consumed_mah)

    def battery_voltage(self) -> float:
        return bat.voltage(self.config.battery, self.battery_consumed_mah, self.battery_current_a)

    def offboard_signal_rate_ok(self) -> bool:
        """PX4's entry condition: setpoints streaming at >= 2 Hz right now."""
        ts = self.setpoint_times
        if len(ts) < 2:
            return False
        return self.now - ts[-1] <= 0.5 and ts[-1] - ts[-2] <= 0.5

    def setpoint_age(self) -> float:
        return self.now - self.setpoint_times[-1] if self.setpoint_times else math.inf

    def rebooting(self) -> bool:
        return self.now < self.rebooting_until

    # ------------------------------------------------------------------ what the flavour asks
    def statustext(self, severity: int, text: str) -> None:
        self._notify(severity, text)

    def enter_failsafe(self) -> None:
        self.in_failsafe = True

    def schedule_failsafe_action(self, at: float | None) -> None:
        self.failsafe_action_at = at

    def drop_attitude_target(self) -> None:
        self.attitude_target = None

    def disarm_now(self, why: str) -> None:
        if self.armed:
            log.info("sys %d: disarmed (%s)", self.sysid, why)
        self.armed = False
        self.in_failsafe = False
        self.failsafe_action_at = None

    def set_mode(self, mode: Mode, why: str) -> None:
        """Switch mode unconditionally (failsafes, faults, after take-off)."""
        if mode != self.mode:
            log.info("sys %d: mode %s -> %s (%s)", self.sysid, self.mode.name, mode.name, why)
        self.mode = mode
        self.mode_entered_at = self.now
        self._enter_behaviour()

    # ------------------------------------------------------------------ commands (MAV_RESULT)
    def arm(self, force: bool = False) -> int:
        if self.armed:
            return int(M.MAV_RESULT_ACCEPTED)  # both autopilots: already armed is a no-op
        fault = self.refuse_arming
        if fault is not None and not (force and fault.bypass_with_force):
            self.statustext(M.MAV_SEVERITY_CRITICAL, fault.reason)
            return int(self.flavour.arm_refused_result)
        if not force:
            refusal = self.flavour.arm_refusal(self)
            if refusal is not None:
                self.statustext(M.MAV_SEVERITY_CRITICAL, refusal.text)
                return refusal.result
        tr = self.port.truth()
        self.armed = True
        self.took_off = not tr.on_ground
        self.ground_since = self.now if tr.on_ground else None
        self.home_enu = tr.position.copy()
        self._enter_behaviour()
        log.info("sys %d: armed%s in %s", self.sysid, " (forced)" if force else "", self.mode.name)
        return int(M.MAV_RESULT_ACCEPTED)

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return int(M.MAV_RESULT_ACCEPTED)
        if not force and not self.landed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, self.flavour.disarm_denied_text)
            return int(self.flavour.arm_refused_result)
        self.disarm_now("command")
        return int(M.MAV_RESULT_ACCEPTED)

    def request_mode(self, mode: Mode) -> int:
        """A mode change asked over MAVLink (checks); an accepted one ends a failsafe."""
        mode = self.flavour.resolve_mode(self, mode)
        if mode == self.mode:
            return int(M.MAV_RESULT_ACCEPTED)
        why = self.flavour.mode_change_refusal(self, mode)
        if why is not None:
            self.statustext(M.MAV_SEVERITY_CRITICAL, why)
            return int(self.flavour.mode_refused_result)
        self.set_mode(mode, "command")
        self.in_failsafe = False
        self.failsafe_action_at = None
        return int(M.MAV_RESULT_ACCEPTED)

    def takeoff(self, param7: float) -> int:
        """NAV_TAKEOFF (param7: the altitude asked for; what it means is the flavour's)."""
        if not self.armed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return int(self.flavour.arm_refused_result)
        mode = self.flavour.takeoff_mode(self)
        if mode is None or not self.estimate_valid():
            self.statustext(
                M.MAV_SEVERITY_CRITICAL,
                "Takeoff denied: no position estimate"
                if not self.estimate_valid()
                else "Takeoff denied in this mode",
            )
            return int(self.flavour.takeoff_refused_result)
        self._takeoff_alt = self.flavour.takeoff_alt(self.params, param7)
        self.set_mode(mode, "take-off")
        return int(M.MAV_RESULT_ACCEPTED)

    def pilot_takeover(self) -> None:
        """An RC link appears; an armed vehicle goes to the flavour's pilot mode."""
        self.rc_present = True
        if self.armed:
            self.set_mode(self.flavour.pilot_mode(), "pilot takeover")

    def reboot(self, duration_s: float) -> None:
        """Silent for duration_s, then as at boot (the state reset now, the motors off)."""
        self.rebooting_until = self.now + duration_s
        self.reboot_count += 1
        self.reset()
        self.port.command(ActuatorCommand(False, self.last_cmd.attitude, 0.0))
        log.info("sys %d: rebooting for %.1f s", self.sysid, duration_s)

    # ------------------------------------------------------------------ inputs
    def _note_setpoint(self, kind: Literal["attitude", "pv"]) -> None:
        self.setpoint_times.append(self.now)
        if len(self.setpoint_times) > 8:
            del self.setpoint_times[:-8]
        self.last_setpoint_kind = kind

    def attitude_setpoint(self, target: AttitudeTarget) -> bool:
        """A decoded SET_ATTITUDE_TARGET; False: the mode ignores it (then it is dropped)."""
        self.attitude_target = target
        if not (target.type_mask & ATT_IGNORE_ATTITUDE):
            self._rate_att_enu = None
        self._note_setpoint("attitude")
        if self.flavour.on_attitude_target(self):
            return True
        self.attitude_target = None
        return False

    def position_setpoint(self, target: PositionTarget) -> bool:
        """A decoded SET_POSITION_TARGET_LOCAL_NED; False: ignored (and dropped)."""
        self.position_target = target
        self._note_setpoint("pv")
        if self.flavour.on_position_target(self):
            return True
        self.position_target = None
        return False

    def uses_vision(self) -> bool:
        return self.flavour.uses_vision_position(self.params)

    def vision(self, sample: VisionSample) -> None:
        self.estimate = fuse_vision(self.estimate, sample, self.now)

    def gcs_heartbeat(self, src_system: int) -> None:
        """A HEARTBEAT from src_system: the GCS failsafe watches the flavour's GCS id only."""
        if src_system == self.flavour.gcs_system_id(self.params):
            self.last_gcs_heartbeat = self.now

    # ------------------------------------------------------------------ the control step
    def control_step(self) -> None:
        now = self.now
        dt = 0.0 if self._last_control_t is None else min(0.1, now - self._last_control_t)
        self._last_control_t = now
        tr = self.port.truth()
        b = self.config.battery
        self.battery_current_a = bat.current_a(b, tr.thrust_n)
        self.battery_consumed_mah = bat.consumed_after(
            self.battery_consumed_mah, self.battery_current_a, dt
        )
        if now < self.rebooting_until:
            self._command(ActuatorCommand(False, level_with_yaw(tr.attitude), 0.0))
            return
        if self.armed:
            self._landed_logic(tr, now)
        if self.armed:
            self.flavour.tick(self, now)
        if not self.armed:
            self._command(ActuatorCommand(False, level_with_yaw(tr.attitude), 0.0))
            return
        att, thr = self._behaviour_output(tr, dt)
        self._command(ActuatorCommand(True, att, float(min(1.0, max(0.0, thr)))))
        self._hover_learned = ctl.learn_hover(
            self._hover_learned,
            self.flavour.hover_throttle(self.params),
            self.last_cmd.throttle,
            float(tr.attitude[2, 2]),
            float(tr.velocity[2]),
            tr.on_ground,
            dt,
        )

    def _command(self, cmd: ActuatorCommand) -> None:
        self.last_cmd = cmd
        self.port.command(cmd)

    def _landed_logic(self, tr: VehicleTruth, now: float) -> None:
        if not tr.on_ground:
            self.took_off = True
            self.ground_since = None
            return
        if self.ground_since is None:
            self.ground_since = now
        on_ground_for = now - self.ground_since
        fl = self.flavour
        if self.mode.behaviour is Behaviour.LAND and on_ground_for >= fl.land_disarm_delay(
            self.params
        ):
            self.statustext(M.MAV_SEVERITY_INFO, fl.land_complete_text)
            self.disarm_now("landed")
            return
        delay = fl.auto_disarm_delay(self.params, self.took_off)
        if delay > 0 and on_ground_for >= delay and self._throttle_low():
            self.statustext(M.MAV_SEVERITY_INFO, fl.auto_disarm_text)
            self.disarm_now("auto-disarm on ground")

    def _throttle_low(self) -> bool:
        # the land detector: not trying to lift off (commanded thrust well below hover)
        return self.last_cmd.throttle < 0.8 * self.flavour.hover_throttle(self.params) or (
            self.mode.behaviour is not Behaviour.ATTITUDE
        )

    def _enter_behaviour(self) -> None:
        tr = self.port.truth()
        if self.estimate_valid() and self.estimate is not None:
            self._hold_point_enu = ned_to_enu(self.estimate.position_ned)
        else:
            self._hold_point_enu = None
        r = tr.attitude
        self._hold_yaw_enu = math.atan2(float(r[1, 0]), float(r[0, 0]))
        self._rate_att_enu = None
        self._takeoff_target_z = None
        if self.mode.behaviour is Behaviour.TAKEOFF and self._hold_point_enu is not None:
            self._takeoff_target_z = float(self._hold_point_enu[2]) + self._takeoff_alt

    def _ensure_hold_point(self) -> FloatArray | None:
        if self._hold_point_enu is None and self.estimate_valid() and self.estimate is not None:
            self._hold_point_enu = ned_to_enu(self.estimate.position_ned)
        return self._hold_point_enu

    def _measured(self, tr: VehicleTruth, dt: float) -> ctl.Measured:
        e = self.estimate if self.estimate_valid() else None
        if e is None:
            return ctl.Measured(float(tr.velocity[2]), None, None, dt)
        return ctl.Measured(
            float(tr.velocity[2]), ned_to_enu(e.position_ned), ned_to_enu(e.velocity_ned), dt
        )

    def _hover(self) -> float:
        if self._hover_learned is not None:
            return self._hover_learned
        return self.flavour.hover_throttle(self.params)

    def _behaviour_output(self, tr: VehicleTruth, dt: float) -> tuple[FloatArray, float]:
        """The mode's attitude and throttle this step; take-off and RTL change mode on arrival."""
        b = self.mode.behaviour
        yaw = self._hold_yaw_enu
        if tr.on_ground and b in (Behaviour.HOLD, Behaviour.LEVEL_ALT_HOLD, Behaviour.LAND):
            # landed in a mode that does not climb by itself: motors at idle (both autopilots'
            # land detectors keep a landed vehicle on the ground until a climb is commanded)
            self._vz_integral = 0.0
            return level_with_yaw(tr.attitude), 0.0
        m = self._measured(tr, dt)
        land_speed = self.flavour.land_speed(self.params)
        out: ctl.Output
        if b is Behaviour.ATTITUDE and self.attitude_target is not None:
            tgt = self.attitude_target
            r_des = tgt.R_enu_flu
            if tgt.type_mask & ATT_IGNORE_ATTITUDE:  # rate control: integrate the body rates
                base = self._rate_att_enu if self._rate_att_enu is not None else tr.attitude
                r_des = ctl.integrate_rates(base, tgt.rates_frd, dt)
                self._rate_att_enu = r_des
            demand = self.flavour.attitude_throttle(self.params, tgt.thrust)
            if not isinstance(demand, ClimbRate):
                return r_des, demand
            thr, self._vz_integral = ctl.climb_rate_throttle(
                m, demand.vz, float(r_des[2, 2]), self._hover(), self._vz_integral
            )
            return r_des, thr
        hover = self._hover()
        if b is Behaviour.ATTITUDE:  # no target yet (e.g. ArduCopter guided timeout)
            out = ctl.hold_height(m, level_with_yaw(tr.attitude), hover, self._vz_integral)
        elif b is Behaviour.OFFBOARD_PV and self.position_target is not None:
            pt = self.position_target
            out = ctl.position_control(
                m,
                pt.position_enu,
                pt.velocity_enu,
                yaw if pt.yaw_enu is None else pt.yaw_enu,
                hover,
                self._vz_integral,
                land_speed,
            )
        elif b is Behaviour.LEVEL_ALT_HOLD:
            out = ctl.hold_height(m, ctl.level(yaw), hover, self._vz_integral)
        elif b is Behaviour.TAKEOFF:
            out = self._takeoff_output(m, yaw, hover, land_speed)
        elif b is Behaviour.LAND:
            hp = self._ensure_hold_point()
            out = ctl.land_control(m, hp, yaw, land_speed, hover, self._vz_integral)
        elif b is Behaviour.RTL and self.home_enu is not None and self.estimate_valid():
            e = self.estimate
            assert e is not None
            p = ned_to_enu(e.position_ned)
            target = np.array([self.home_enu[0], self.home_enu[1], max(p[2], 1.0)])
            if float(np.linalg.norm(target[:2] - p[:2])) < 0.3:
                self.set_mode(self.flavour.land_mode(), "RTL: over home")
            out = ctl.position_control(m, target, None, yaw, hover, self._vz_integral, land_speed)
        else:  # HOLD (and anything without its input): hold the point captured on entry
            hp = self._ensure_hold_point()
            out = ctl.position_control(m, hp, None, yaw, hover, self._vz_integral, land_speed)
        self._vz_integral = out.vz_integral
        return out.attitude, out.throttle

    def _takeoff_output(
        self, m: ctl.Measured, yaw: float, hover: float, land_speed: float
    ) -> ctl.Output:
        hp = self._ensure_hold_point()
        if hp is None or self._takeoff_target_z is None:
            return ctl.position_control(m, None, None, yaw, hover, self._vz_integral, land_speed)
        target = np.array([hp[0], hp[1], self._takeoff_target_z])
        out = ctl.position_control(m, target, None, yaw, hover, self._vz_integral, land_speed)
        e = self.estimate
        if e is not None and abs(-float(e.position_ned[2]) - self._takeoff_target_z) < 0.15:
            self.set_mode(self.flavour.after_takeoff_mode(self), "take-off complete")
        return out
