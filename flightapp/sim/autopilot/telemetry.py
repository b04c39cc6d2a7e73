"""The messages a mock autopilot streams, built from its vehicle's state (attitude from the truth,
as an IMU-based estimate would give it; position from the vision estimate; ENU/FLU -> NED/FRD)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.frames import (
    FLU_TO_FRD,
    enu_to_ned,
    euler_zyx_from_rot,
    rot_enu_flu_to_ned_frd,
    rot_to_quat,
)
from flightapp.sim.autopilot.flavour import Behaviour
from flightapp.sim.autopilot.vehicle import Vehicle

M = mavlink

STREAMABLE = (
    M.MAVLINK_MSG_ID_HEARTBEAT,
    M.MAVLINK_MSG_ID_SYS_STATUS,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAVLINK_MSG_ID_HOME_POSITION,
)

# Legacy REQUEST_DATA_STREAM groups (MAVProxy, ArduPilot's SRx_ stream groups)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS,),
}

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)


def time_boot_ms(v: Vehicle) -> int:
    return int(max(0.0, v.now - v.boot_time) * 1000) & 0xFFFFFFFF


def build(enc: Any, msg_id: int, v: Vehicle) -> Any | None:
    """Message `msg_id` now, encoded with `enc` (None: nothing to report, or not streamable)."""
    fl = v.flavour
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        return enc.heartbeat_encode(
            fl.mav_type,
            fl.mav_autopilot,
            fl.base_mode(v.mode, v.armed),
            v.mode.custom_mode,
            fl.system_status(v),
        )
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
        tr = v.port.truth()
        roll, pitch, yaw = euler_zyx_from_rot(rot_enu_flu_to_ned_frd(tr.attitude))
        w = FLU_TO_FRD @ tr.angular_rate_body
        return enc.attitude_encode(time_boot_ms(v), roll, pitch, yaw, *map(float, w))
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        tr = v.port.truth()
        q = rot_to_quat(rot_enu_flu_to_ned_frd(tr.attitude))
        w = FLU_TO_FRD @ tr.angular_rate_body
        return enc.attitude_quaternion_encode(time_boot_ms(v), *map(float, q), *map(float, w))
    if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        if not v.estimate_valid() or v.estimate is None:
            return None  # no estimate: nothing to report (not ground truth)
        e = v.estimate
        return enc.local_position_ned_encode(
            time_boot_ms(v), *map(float, e.position_ned), *map(float, e.velocity_ned)
        )
    if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
        health = _SENSORS
        if not v.estimate_valid():
            health &= ~M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        if fl.arm_refusal(v) is not None:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        return enc.sys_status_encode(
            _SENSORS,
            _SENSORS,
            health,
            200,
            int(v.battery_voltage() * 1000),
            int(v.battery_current_a * 100),
            int(v.battery_remaining() * 100),
            0,
            0,
            0,
            0,
            0,
            0,
        )
    if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
        cells = v.config.battery.cells
        v_cell_mv = int(v.battery_voltage() / cells * 1000)
        voltages = [v_cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
        return enc.battery_status_encode(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            int(v.battery_current_a * 100),
            int(v.battery_consumed_mah),
            -1,
            int(v.battery_remaining() * 100),
        )
    if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        if v.port.truth().on_ground:
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif v.mode.behaviour is Behaviour.LAND and v.armed:
            landed = M.MAV_LANDED_STATE_LANDING
        elif v.mode.behaviour is Behaviour.TAKEOFF and v.armed:
            landed = M.MAV_LANDED_STATE_TAKEOFF
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        return enc.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return enc.autopilot_version_encode(
            fl.capabilities,
            fl.flight_sw_version,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            fl.vendor_id,
            fl.product_id,
            0x4D4F434B0000 + v.sysid,  # "MOCK" + sysid
        )
    if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
        if v.home_enu is None:
            return None
        h = enu_to_ned(v.home_enu)
        return enc.home_position_encode(0, 0, 0, *map(float, h), [1.0, 0, 0, 0], 0, 0, 0)
    return None
