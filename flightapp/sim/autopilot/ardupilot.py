"""ArduCopter flavour: mode numbers as custom_mode, GUIDED / GUIDED_NOGPS angle control with
GUID_TIMEOUT, SET_ATTITUDE_TARGET thrust as climb rate unless GUID_OPTIONS bit 3, C-cast params."""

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
from flightapp.sim.autopilot.params import ParamDef, ParamEncoding, ParamStore, ardupilot_params
from flightapp.sim.autopilot.transport import LinkConfig, ardupilot_sitl_links

M = mavlink

GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3

STABILIZE = Mode("STABILIZE", 0, Behaviour.LEVEL_ALT_HOLD, False)
ALT_HOLD = Mode("ALT_HOLD", 2, Behaviour.LEVEL_ALT_HOLD, False)
GUIDED = Mode("GUIDED", 4, Behaviour.HOLD, True)
GUIDED_ANGLE = Mode("GUIDED", 4, Behaviour.ATTITUDE, True)  # guided, angle sub-mode
GUIDED_PV = Mode("GUIDED", 4, Behaviour.OFFBOARD_PV, True)  # guided, pos/vel sub-mode
LOITER = Mode("LOITER", 5, Behaviour.HOLD, True)
RTL = Mode("RTL", 6, Behaviour.RTL, True, armable=False)
LAND = Mode("LAND", 9, Behaviour.LAND, False, armable=False)
POSHOLD = Mode("POSHOLD", 16, Behaviour.HOLD, True)
BRAKE = Mode("BRAKE", 17, Behaviour.HOLD, True, armable=False)
GUIDED_NOGPS = Mode("GUIDED_NOGPS", 20, Behaviour.ATTITUDE, False)
TAKEOFF = Mode("GUIDED", 4, Behaviour.TAKEOFF, True)  # guided take-off sub-mode

_BY_NUMBER = {
    m.custom_mode: m
    for m in (STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE, GUIDED_NOGPS)
}
_GUIDED_FLAG_MODES = {4, 5, 6, 16, 17, 20}
_CAP = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | getattr(M, "MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST", 4096)
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


class ArduPilotFlavour(Flavour):
    name = "ardupilot"
    mav_autopilot = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    param_encoding = ParamEncoding.C_CAST
    capabilities = _CAP
    flight_sw_version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # Copter 4.5.0 official
    mode_refused_result = M.MAV_RESULT_FAILED
    arm_refused_result = M.MAV_RESULT_FAILED
    takeoff_refused_result = M.MAV_RESULT_FAILED
    set_mode_ack_command = M.MAVLINK_MSG_ID_SET_MODE  # ArduPilot: command = the message id (11)
    land_complete_text = "Land complete, disarming"
    auto_disarm_text = "Auto disarmed"
    disarm_denied_text = "Disarm: vehicle flying (use force)"

    def params(self, system_id: int) -> list[ParamDef]:
        return ardupilot_params(system_id)

    def sitl_links(self, instance: int) -> list[LinkConfig]:
        return ardupilot_sitl_links(instance)

    def initial_mode(self) -> Mode:
        return STABILIZE

    def mode_from_command(self, base_mode: int, main: int, sub: int) -> Mode | None:
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return _BY_NUMBER.get(main)

    def base_mode(self, mode: Mode, armed: bool) -> int:
        b = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        if mode.custom_mode in _GUIDED_FLAG_MODES:
            b |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            b |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return int(b)

    def default_intervals(self, link: str) -> dict[int, float]:
        # SRx_ stream defaults of a SITL copter (EXT_STAT 2 Hz, POSITION 2, EXTRA1 4, EXTRA3 2)
        hz = {
            M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,
            M.MAVLINK_MSG_ID_ATTITUDE: 4.0,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 2.0,
        }
        return {k: 1.0 / v for k, v in hz.items()}

    def mode_change_refusal(self, ap: VehicleView, mode: Mode) -> str | None:
        if (
            mode.custom_mode in (GUIDED.custom_mode, GUIDED_NOGPS.custom_mode)
            and ap.reject_offboard
        ):
            return f"Mode change to {mode.name} failed: unavailable"
        if mode.needs_position and not ap.estimate_valid():
            return f"Mode change to {mode.name} failed: requires position"
        return None

    def arm_refusal(self, ap: VehicleView) -> ArmRefusal | None:
        f = M.MAV_RESULT_FAILED
        if not ap.mode.armable:
            return ArmRefusal(f, "Arm: Mode not armable")
        if ap.params.get_int("ARMING_CHECK") == 0:
            return None
        if not ap.landed:
            return ArmRefusal(f, "Arm: Vehicle not landed")
        if ap.mode.needs_position and not ap.estimate_valid():
            return ArmRefusal(f, "PreArm: Need Position Estimate")
        v = ap.battery_voltage()
        if v < ap.params.get("BATT_LOW_VOLT"):
            return ArmRefusal(f, "PreArm: Battery 1 low voltage failsafe")
        arm_v = ap.params.get("BATT_ARM_VOLT")
        if arm_v > 0 and v < arm_v:
            return ArmRefusal(f, "PreArm: Battery 1 below minimum arming voltage")
        return None

    def tick(self, ap: VehicleControl, now: float) -> None:
        # GUID_TIMEOUT: without a fresh attitude target, level attitude and zero climb rate
        if (
            ap.mode.behaviour is Behaviour.ATTITUDE
            and ap.attitude_target is not None
            and now - ap.attitude_target.t > ap.params.get("GUID_TIMEOUT")
        ):
            ap.drop_attitude_target()
        self._gcs_failsafe(ap, now)
        if ap.armed and ap.mode.needs_position and not ap.estimate_valid():
            ap.enter_failsafe()
            ap.statustext(M.MAV_SEVERITY_CRITICAL, "EKF Failsafe: changed to LAND Mode")
            ap.set_mode(LAND, "EKF failsafe")

    def gcs_system_id(self, params: ParamStore) -> int | None:
        return params.get_int("SYSID_MYGCS")

    def _gcs_failsafe(self, ap: VehicleControl, now: float) -> None:
        """ArduCopter's GCS failsafe: armed and flying, no HEARTBEAT from SYSID_MYGCS for
        FS_GCS_TIMEOUT after one had been heard: FS_GCS_ENABLE's action (5 = Land)."""
        action = ap.params.get_int("FS_GCS_ENABLE")
        last = ap.last_gcs_heartbeat
        if action == 0 or last is None or not ap.armed or ap.landed or ap.in_failsafe:
            return
        if now - last <= ap.params.get("FS_GCS_TIMEOUT"):
            return
        land = action in (4, 5, 7)  # 4 SmartRTL or Land, 5 Land, 7 Brake or Land: no SmartRTL path
        ap.statustext(M.MAV_SEVERITY_CRITICAL, "GCS Failsafe")
        ap.set_mode(LAND if land or not ap.estimate_valid() else RTL, "GCS failsafe")
        ap.enter_failsafe()

    def attitude_throttle(self, params: ParamStore, thrust: float) -> float | ClimbRate:
        t = min(1.0, max(0.0, thrust))
        if params.get_int("GUID_OPTIONS") & GUID_OPTIONS_THRUST_AS_THRUST:
            return t
        # 0.5 holds the height; 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN
        if t >= 0.5:
            return ClimbRate((t - 0.5) * 2.0 * params.get("WPNAV_SPEED_UP") / 100.0)
        return ClimbRate(-(0.5 - t) * 2.0 * params.get("WPNAV_SPEED_DN") / 100.0)

    def on_attitude_target(self, ap: VehicleControl) -> bool:
        if ap.mode.custom_mode == GUIDED_NOGPS.custom_mode:
            return True
        if ap.mode.custom_mode == GUIDED.custom_mode and ap.mode.behaviour is not Behaviour.TAKEOFF:
            if ap.mode is not GUIDED_ANGLE:
                ap.set_mode(GUIDED_ANGLE, "guided angle target")
            return True
        return False  # ignored outside guided modes

    def on_position_target(self, ap: VehicleControl) -> bool:
        if (
            ap.mode.custom_mode == GUIDED.custom_mode
            and ap.estimate_valid()
            and ap.mode.behaviour is not Behaviour.TAKEOFF
        ):
            if ap.mode is not GUIDED_PV:
                ap.set_mode(GUIDED_PV, "guided position target")
            return True
        return False

    def hold_mode(self) -> Mode:
        return LOITER

    def land_mode(self) -> Mode:
        return LAND

    def rtl_mode(self) -> Mode:
        return RTL

    def takeoff_mode(self, ap: VehicleView) -> Mode | None:
        return TAKEOFF if ap.mode.custom_mode == GUIDED.custom_mode else None

    def after_takeoff_mode(self, ap: VehicleView) -> Mode:
        return GUIDED

    def pilot_mode(self) -> Mode:
        return LOITER

    def uses_vision_position(self, params: ParamStore) -> bool:
        return params.get_int("VISO_TYPE") != 0

    def land_disarm_delay(self, params: ParamStore) -> float:
        return 1.0  # ArduCopter's land detector disarms about a second after touchdown

    def auto_disarm_delay(self, params: ParamStore, took_off: bool) -> float:
        return float(params.get("DISARM_DELAY"))

    def hover_throttle(self, params: ParamStore) -> float:
        return params.get("MOT_THST_HOVER")

    def land_speed(self, params: ParamStore) -> float:
        return params.get("LAND_SPEED") / 100.0

    def takeoff_alt(self, params: ParamStore, requested: float) -> float:
        return requested if requested == requested and requested > 0 else 2.5
