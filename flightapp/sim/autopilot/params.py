"""Parameter tables of the two flavours and the MAVLink parameter value encodings.

PX4 encodes integer parameters bytewise (the int32's bytes reinterpreted as the float field,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts (float(value),
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class ParamEncoding(Enum):
    BYTEWISE = "bytewise"  # PX4
    C_CAST = "c_cast"  # ArduPilot


INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: (0, 2**8 - 1),
    mavlink.MAV_PARAM_TYPE_INT8: (-(2**7), 2**7 - 1),
    mavlink.MAV_PARAM_TYPE_UINT16: (0, 2**16 - 1),
    mavlink.MAV_PARAM_TYPE_INT16: (-(2**15), 2**15 - 1),
    mavlink.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1),
    mavlink.MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}
FLOAT = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str  # <= 16 chars
    default: float
    type: int  # MAV_PARAM_TYPE_*
    doc: str = ""


def encode_value(value: float, ptype: int, enc: ParamEncoding) -> float:
    """Value as it goes in PARAM_VALUE.param_value."""
    if ptype in INT_TYPES and enc is ParamEncoding.BYTEWISE:
        iv = int(value)
        if ptype in (mavlink.MAV_PARAM_TYPE_UINT32,):
            raw = struct.pack("<I", iv & 0xFFFFFFFF)
        else:
            raw = struct.pack("<i", max(-(2**31), min(2**31 - 1, iv)))
        return float(struct.unpack("<f", raw)[0])
    return float(value)


def decode_value(wire: float, ptype: int, enc: ParamEncoding) -> float:
    """Value from PARAM_SET.param_value (in the parameter's declared type)."""
    if ptype in INT_TYPES:
        if enc is ParamEncoding.BYTEWISE:
            raw = struct.pack("<f", wire)
            if ptype == mavlink.MAV_PARAM_TYPE_UINT32:
                return float(struct.unpack("<I", raw)[0])
            return float(struct.unpack("<i", raw)[0])
        if not math.isfinite(wire):
            raise ValueError("non-finite integer parameter")
        return float(round(wire))
    return float(wire)


class ParamStore:
    """Name -> value, in declaration order (the index of PARAM_VALUE)."""

    def __init__(self, defs: list[ParamDef], overrides: dict[str, float] | None = None) -> None:
        self._defs = {d.name: d for d in defs}
        self._order = [d.name for d in defs]
        self._values = {d.name: float(d.default) for d in defs}
        for k, v in (overrides or {}).items():
            if k not in self._defs:
                raise KeyError(f"unknown parameter {k!r}")
            self._values[k] = float(v)

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def definition(self, name: str) -> ParamDef:
        return self._defs[name]

    def get(self, name: str) -> float:
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(self._values[name])

    def set(self, name: str, value: float) -> float:
        """Set (cast to the parameter's type, clamped to the integer range); returns the stored value."""
        d = self._defs[name]
        if not math.isfinite(value):
            raise ValueError(f"{name}: non-finite value")
        if d.type in INT_TYPES:
            lo, hi = INT_TYPES[d.type]
            value = float(max(lo, min(hi, round(value))))
        self._values[name] = float(value)
        return self._values[name]


def px4_params(system_id: int) -> list[ParamDef]:
    return [
        ParamDef("MAV_SYS_ID", system_id, INT32, "MAVLink system id"),
        ParamDef("MAV_COMP_ID", 1, INT32, "MAVLink component id"),
        ParamDef("SYS_AUTOSTART", 10016, INT32, "airframe (informational)"),
        ParamDef("COM_OF_LOSS_T", 1.0, FLOAT, "offboard loss timeout [s]"),
        ParamDef(
            "COM_OBL_RC_ACT",
            0,
            INT32,
            "offboard loss action: 0 Position, 1 Altitude, "
            "2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm",
        ),
        ParamDef("COM_FAIL_ACT_T", 5.0, FLOAT, "delay in Hold before the failsafe action [s]"),
        ParamDef("COM_DISARM_LAND", 2.0, FLOAT, "auto-disarm after landing [s]"),
        ParamDef("COM_DISARM_PRFLT", 10.0, FLOAT, "auto-disarm if no take-off after arming [s]"),
        ParamDef("COM_ARM_WO_GPS", 1, INT32, "allow arming without global position"),
        ParamDef("EKF2_EV_CTRL", 15, INT32, "vision fusion bits: 0 hpos, 1 vpos, 2 vel, 3 yaw"),
        ParamDef("EKF2_HGT_REF", 3, INT32, "height reference: 3 = vision"),
        ParamDef("EKF2_EV_DELAY", 0.0, FLOAT, "vision delay [ms] (informational)"),
        ParamDef("MPC_THR_HOVER", 0.5, FLOAT, "hover throttle"),
        ParamDef("MPC_LAND_SPEED", 0.7, FLOAT, "landing descent speed [m/s]"),
        ParamDef("MPC_TKO_SPEED", 1.5, FLOAT, "take-off climb speed [m/s]"),
        ParamDef("MPC_TILTMAX_AIR", 45.0, FLOAT, "max tilt in position modes [deg]"),
        ParamDef("MIS_TAKEOFF_ALT", 2.5, FLOAT, "take-off altitude [m]"),
        ParamDef("BAT1_N_CELLS", 4, INT32, "battery cells"),
        ParamDef("BAT1_CAPACITY", 5000.0, FLOAT, "battery capacity [mAh]"),
        ParamDef("BAT_LOW_THR", 0.15, FLOAT, "low battery threshold (remaining)"),
        ParamDef("BAT_CRIT_THR", 0.07, FLOAT, "critical battery threshold (remaining)"),
    ]


def ardupilot_params(system_id: int) -> list[ParamDef]:
    return [
        ParamDef("SYSID_THISMAV", system_id, INT16, "MAVLink system id"),
        ParamDef("SYSID_MYGCS", 255, INT16, "GCS system id"),
        ParamDef("FORMAT_VERSION", 120, INT16, "parameter format (informational)"),
        ParamDef(
            "GUID_OPTIONS",
            0,
            INT32,
            "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate",
        ),
        ParamDef("GUID_TIMEOUT", 3.0, FLOAT, "guided attitude target timeout [s]"),
        ParamDef("FS_GCS_ENABLE", 0, INT8, "GCS failsafe: 0 off (Copter default), 1 RTL, 5 Land"),
        ParamDef("FS_GCS_TIMEOUT", 5.0, FLOAT, "GCS failsafe timeout [s]"),
        ParamDef("DISARM_DELAY", 10, INT8, "auto-disarm delay when landed [s]"),
        ParamDef("ARMING_CHECK", 1, INT32, "pre-arm checks (1 = all)"),
        ParamDef("ANGLE_MAX", 4500, INT16, "max lean angle [cdeg]"),
        ParamDef("MOT_THST_HOVER", 0.35, FLOAT, "hover throttle"),
        ParamDef("WPNAV_SPEED_UP", 250.0, FLOAT, "max climb rate in guided [cm/s]"),
        ParamDef("WPNAV_SPEED_DN", 150.0, FLOAT, "max descent rate in guided [cm/s]"),
        ParamDef("LAND_SPEED", 50, INT16, "final landing speed [cm/s]"),
        ParamDef("PILOT_TKOFF_ALT", 0.0, FLOAT, "pilot take-off altitude [cm]"),
        ParamDef("VISO_TYPE", 1, INT8, "visual odometry: 1 MAVLink (real default 0)"),
        ParamDef("EK3_SRC1_POSXY", 6, INT8, "6 = ExternalNav (real default 3 GPS)"),
        ParamDef("EK3_SRC1_POSZ", 6, INT8, "6 = ExternalNav (real default 1 Baro)"),
        ParamDef("EK3_SRC1_YAW", 6, INT8, "6 = ExternalNav (real default 1 Compass)"),
        ParamDef("BATT_CAPACITY", 5000, INT32, "battery capacity [mAh]"),
        ParamDef("BATT_ARM_VOLT", 0.0, FLOAT, "min arming voltage [V] (0 = off)"),
        ParamDef("BATT_LOW_VOLT", 14.4, FLOAT, "low battery failsafe voltage [V]"),
        ParamDef("BATT_FS_LOW_ACT", 0, INT8, "low battery action (informational)"),
    ]
