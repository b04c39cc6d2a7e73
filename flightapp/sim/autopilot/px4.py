"""PX4 multicopter flavour: custom_mode = (sub_mode << 24) | (main_mode << 16), offboard rules,
COM_OF_LOSS_T / COM_OBL_RC_ACT / COM_FAIL_ACT_T failsafe, bytewise parameter encoding."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.sim.autopilot.flavour import (
    ArmRefusal,
    Behaviour,
    ClimbRate,
    Flavour,
    Mode,
    VehicleControl,
    VehicleView,
)
from flightapp.sim.autopilot.params import ParamDef, ParamEncoding, ParamStore, px4_params
from flightapp.sim.autopilot.transport import LinkConfig, px4_sitl_links

M = mavlink

# PX4 main modes (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
# AUTO sub modes
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def decode_px4_custom_mode(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def _m(
    name: str, main: int, sub: int, b: Behaviour, pos: bool, armable: bool = True, rc: bool = False
) -> Mode:
    return Mode(name, px4_custom_mode(main, sub), b, pos, armable, rc)


MANUAL = _m("MANUAL", MAIN_MANUAL, 0, Behaviour.LEVEL_ALT_HOLD, False, rc=True)
STABILIZED = _m("STABILIZED", MAIN_STABILIZED, 0, Behaviour.LEVEL_ALT_HOLD, False, rc=True)
ACRO = _m("ACRO", MAIN_ACRO, 0, Behaviour.LEVEL_ALT_HOLD, False, rc=True)
ALTCTL = _m("ALTCTL", MAIN_ALTCTL, 0, Behaviour.LEVEL_ALT_HOLD, False, rc=True)
POSCTL = _m("POSCTL", MAIN_POSCTL, 0, Behaviour.HOLD, True, rc=True)
HOLD = _m("AUTO_LOITER", MAIN_AUTO, SUB_LOITER, Behaviour.HOLD, True)
TAKEOFF = _m("AUTO_TAKEOFF", MAIN_AUTO, SUB_TAKEOFF, Behaviour.TAKEOFF, True)
LAND = _m("AUTO_LAND", MAIN_AUTO, SUB_LAND, Behaviour.LAND, False, armable=False)
RTL = _m("AUTO_RTL", MAIN_AUTO, SUB_RTL, Behaviour.RTL, True, armable=False)
MISSION = _m("AUTO_MISSION", MAIN_AUTO, SUB_MISSION, Behaviour.HOLD, True)
OFFBOARD_ATT = _m("OFFBOARD", MAIN_OFFBOARD, 0, Behaviour.ATTITUDE, False)
OFFBOARD_PV = _m("OFFBOARD", MAIN_OFFBOARD, 0, Behaviour.OFFBOARD_PV, True)

_BY_CUSTOM = {
    m.custom_mode: m
    for m in (MANUAL, STABILIZED, ACRO, ALTCTL, POSCTL, HOLD, TAKEOFF, LAND, RTL, MISSION)
}
_CAP = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | getattr(M, "MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE", 16)
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


class Px4Flavour(Flavour):
    name = "px4"
    mav_autopilot = M.MAV_AUTOPILOT_PX4
    param_encoding = ParamEncoding.BYTEWISE
    capabilities = _CAP
    flight_sw_version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # v1.14.0 release
    vendor_id = 0x26AC  # 3DR (PX4 SITL reports a board vendor; informational)
    mode_refused_result = M.MAV_RESULT_DENIED
    arm_refused_result = M.MAV_RESULT_DENIED
    takeoff_refused_result = M.MAV_RESULT_DENIED
    set_mode_ack_command = M.MAV_CMD_DO_SET_MODE  # PX4 acks a SET_MODE message as DO_SET_MODE
    land_complete_text = "Landing detected"
    auto_disarm_text = "Disarmed by auto preflight disarming"
    disarm_denied_text = "Disarming denied: not landed"

    def params(self, system_id: int) -> list[ParamDef]:
        return px4_params(system_id)

    def sitl_links(self, instance: int) -> list[LinkConfig]:
        return px4_sitl_links(instance)

    def initial_mode(self) -> Mode:
        return HOLD

    def resolve_mode(self, ap: VehicleView, mode: Mode) -> Mode:
        return self._offboard(ap) if mode.custom_mode == OFFBOARD_ATT.custom_mode else mode

    def _offboard(self, ap: VehicleView) -> Mode:
        return OFFBOARD_PV if ap.last_setpoint_kind == "pv" else OFFBOARD_ATT

    def mode_from_command(self, base_mode: int, main: int, sub: int) -> Mode | None:
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if sub < 0:  # SET_MODE message: the full custom_mode word
            main, sub = decode_px4_custom_mode(main)
        if main == MAIN_OFFBOARD:
            return OFFBOARD_ATT  # resolved to the setpoint kind in request handling below
        if main == MAIN_AUTO:
            return _BY_CUSTOM.get(px4_custom_mode(main, sub))
        return _BY_CUSTOM.get(px4_custom_mode(main, 0))

    def base_mode(self, mode: Mode, armed: bool) -> int:
        b = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        main, _ = decode_px4_custom_mode(mode.custom_mode)
        if main in (MAIN_AUTO, MAIN_OFFBOARD):
            b |= (
                M.MAV_MODE_FLAG_AUTO_ENABLED
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                | M.MAV_MODE_FLAG_GUIDED_ENABLED
            )
        elif main == MAIN_POSCTL:
            b |= (
                M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                | M.MAV_MODE_FLAG_GUIDED_ENABLED
            )
        else:
            b |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if armed:
            b |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return int(b)

    def default_intervals(self, link: str) -> dict[int, float]:
        if link == "api":  # PX4 "onboard" mode stream set (reduced)
            hz = {
                M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
                M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
                M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
                M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
                M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
                M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
                M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
            }
        else:  # "normal" (GCS) mode
            hz = {
                M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
                M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
                M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
                M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
                M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
                M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
                M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
            }
        return {k: 1.0 / v for k, v in hz.items()}

    def _mode_unavailable(self, ap: VehicleView, mode: Mode) -> str | None:
        if mode.needs_rc and not ap.rc_present:
            return "no manual control input"
        if mode.behaviour is Behaviour.ATTITUDE or mode.custom_mode == OFFBOARD_ATT.custom_mode:
            if ap.reject_offboard:
                return "offboard mode not available"
            if not ap.offboard_signal_rate_ok():
                return "no offboard signal"
            mode = self._offboard(ap)
        if mode.needs_position and not ap.estimate_valid():
            return "no valid local position estimate"
        if mode is MISSION:
            return "no mission available"
        return None

    def mode_change_refusal(self, ap: VehicleView, mode: Mode) -> str | None:
        why = self._mode_unavailable(ap, mode)
        return None if why is None else f"Switching to {mode.name} is currently not possible: {why}"

    def arm_refusal(self, ap: VehicleView) -> ArmRefusal | None:
        d = M.MAV_RESULT_DENIED
        if not ap.landed:
            return ArmRefusal(d, "Arming denied: vehicle not landed")
        if ap.battery_remaining() < ap.params.get("BAT_LOW_THR"):
            return ArmRefusal(d, "Preflight Fail: low battery")
        if not ap.mode.armable:
            return ArmRefusal(d, f"Arming denied: not possible in {ap.mode.name}")
        why = self._mode_unavailable(ap, ap.mode)
        if why is not None:
            return ArmRefusal(d, f"Arming denied: {why}")
        return None

    def tick(self, ap: VehicleControl, now: float) -> None:
        main, _ = decode_px4_custom_mode(ap.mode.custom_mode)
        if main == MAIN_OFFBOARD:
            if ap.setpoint_age() > ap.params.get("COM_OF_LOSS_T"):
                ap.enter_failsafe()
                delay = ap.params.get("COM_FAIL_ACT_T")
                ap.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal")
                if delay > 0:
                    ap.set_mode(HOLD if ap.estimate_valid() else LAND, "offboard lost (delay)")
                    ap.schedule_failsafe_action(now + delay)
                else:
                    self._offboard_loss_action(ap)
                return
            want = self._offboard(ap)
            if want is not ap.mode and not (want.needs_position and not ap.estimate_valid()):
                ap.set_mode(want, "setpoint type changed")
        if ap.failsafe_action_at is not None and now >= ap.failsafe_action_at:
            ap.schedule_failsafe_action(None)
            self._offboard_loss_action(ap)
        if ap.armed and ap.mode.needs_position and not ap.estimate_valid():
            ap.enter_failsafe()
            ap.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: no local position, Land")
            ap.set_mode(LAND, "position lost")

    def _offboard_loss_action(self, ap: VehicleControl) -> None:
        act = ap.params.get_int("COM_OBL_RC_ACT")
        pos = ap.estimate_valid()
        hold = HOLD if pos else LAND
        if act in (6, 7):
            ap.disarm_now("offboard loss: " + ("terminate" if act == 6 else "disarm"))
            return
        target = {
            0: POSCTL if ap.rc_present and pos else hold,
            1: ALTCTL if ap.rc_present else hold,
            2: STABILIZED if ap.rc_present else hold,
            3: RTL if pos else LAND,
            4: LAND,
            5: hold,
        }.get(act, hold)
        ap.set_mode(target, f"offboard loss action {act}")

    def attitude_throttle(self, params: ParamStore, thrust: float) -> float | ClimbRate:
        return min(1.0, max(0.0, thrust))  # PX4: normalized collective thrust

    def on_attitude_target(self, ap: VehicleControl) -> bool:
        return True  # PX4 keeps the latest setpoint in any mode (used in OFFBOARD)

    def on_position_target(self, ap: VehicleControl) -> bool:
        return True

    def hold_mode(self) -> Mode:
        return HOLD

    def land_mode(self) -> Mode:
        return LAND

    def rtl_mode(self) -> Mode:
        return RTL

    def takeoff_mode(self, ap: VehicleView) -> Mode | None:
        return TAKEOFF

    def after_takeoff_mode(self, ap: VehicleView) -> Mode:
        return HOLD

    def pilot_mode(self) -> Mode:
        return POSCTL

    def uses_vision_position(self, params: ParamStore) -> bool:
        return bool(params.get_int("EKF2_EV_CTRL") & 0b11)  # horizontal or vertical position

    def land_disarm_delay(self, params: ParamStore) -> float:
        return params.get("COM_DISARM_LAND")

    def auto_disarm_delay(self, params: ParamStore, took_off: bool) -> float:
        return params.get("COM_DISARM_LAND") if took_off else params.get("COM_DISARM_PRFLT")

    def hover_throttle(self, params: ParamStore) -> float:
        return params.get("MPC_THR_HOVER")

    def land_speed(self, params: ParamStore) -> float:
        return params.get("MPC_LAND_SPEED")

    def takeoff_alt(self, params: ParamStore, requested: float) -> float:
        return params.get("MIS_TAKEOFF_ALT")  # param7 is AMSL in PX4; the mock has no AMSL
