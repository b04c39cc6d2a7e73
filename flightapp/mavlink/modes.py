"""Flight-mode encodings of PX4 and ArduCopter as they appear in HEARTBEAT.custom_mode and in
MAV_CMD_DO_SET_MODE (param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2/param3 = the custom mode).

PX4 packs custom_mode as (sub_mode << 24) | (main_mode << 16) (px4_custom_mode.h); ArduCopter's
custom_mode is the mode number itself (ArduCopter/mode.h).
"""

from __future__ import annotations

import struct
from enum import Enum

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Flavour(Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


# PX4 main modes
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7
# PX4 AUTO sub modes
PX4_AUTO_READY = 1
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_MISSION = 4
PX4_AUTO_RTL = 5
PX4_AUTO_LAND = 6

PX4_MODE_NAMES: dict[tuple[int, int], str] = {
    (PX4_MAIN_MANUAL, 0): "MANUAL",
    (PX4_MAIN_ALTCTL, 0): "ALTCTL",
    (PX4_MAIN_POSCTL, 0): "POSCTL",
    (PX4_MAIN_ACRO, 0): "ACRO",
    (PX4_MAIN_OFFBOARD, 0): "OFFBOARD",
    (PX4_MAIN_STABILIZED, 0): "STABILIZED",
    (PX4_MAIN_AUTO, PX4_AUTO_READY): "AUTO.READY",
    (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (PX4_MAIN_AUTO, PX4_AUTO_LOITER): "AUTO.LOITER",
    (PX4_MAIN_AUTO, PX4_AUTO_MISSION): "AUTO.MISSION",
    (PX4_MAIN_AUTO, PX4_AUTO_RTL): "AUTO.RTL",
    (PX4_MAIN_AUTO, PX4_AUTO_LAND): "AUTO.LAND",
}

# ArduCopter mode numbers
COPTER_STABILIZE = 0
COPTER_ALT_HOLD = 2
COPTER_AUTO = 3
COPTER_GUIDED = 4
COPTER_LOITER = 5
COPTER_RTL = 6
COPTER_LAND = 9
COPTER_POSHOLD = 16
COPTER_BRAKE = 17
COPTER_GUIDED_NOGPS = 20

COPTER_MODE_NAMES: dict[int, str] = {
    COPTER_STABILIZE: "STABILIZE",
    COPTER_ALT_HOLD: "ALT_HOLD",
    COPTER_AUTO: "AUTO",
    COPTER_GUIDED: "GUIDED",
    COPTER_LOITER: "LOITER",
    COPTER_RTL: "RTL",
    COPTER_LAND: "LAND",
    COPTER_POSHOLD: "POSHOLD",
    COPTER_BRAKE: "BRAKE",
    COPTER_GUIDED_NOGPS: "GUIDED_NOGPS",
}


class ModeIntent(Enum):
    """What flightapp asks of an autopilot, independent of flavour."""

    ATTITUDE = "attitude"  # external attitude + thrust (PX4 OFFBOARD, ArduCopter GUIDED_NOGPS)
    HOLD = "hold"  # hold position on the autopilot's own estimate
    LAND = "land"  # the autopilot's own landing


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (sub << 24) | (main << 16)


def px4_split(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_name(flavour: Flavour, custom_mode: int) -> str:
    if flavour is Flavour.PX4:
        main, sub = px4_split(custom_mode)
        return PX4_MODE_NAMES.get((main, sub if main == PX4_MAIN_AUTO else 0), f"PX4({main},{sub})")
    return COPTER_MODE_NAMES.get(custom_mode, f"COPTER({custom_mode})")


def set_mode_params(flavour: Flavour, intent: ModeIntent) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for an intent."""
    if flavour is Flavour.PX4:
        main, sub = {
            ModeIntent.ATTITUDE: (PX4_MAIN_OFFBOARD, 0),
            ModeIntent.HOLD: (PX4_MAIN_AUTO, PX4_AUTO_LOITER),
            ModeIntent.LAND: (PX4_MAIN_AUTO, PX4_AUTO_LAND),
        }[intent]
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
    number = {
        ModeIntent.ATTITUDE: COPTER_GUIDED_NOGPS,
        ModeIntent.HOLD: COPTER_LOITER,
        ModeIntent.LAND: COPTER_LAND,
    }[intent]
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0


def is_intent(flavour: Flavour, custom_mode: int, intent: ModeIntent) -> bool:
    _, main, sub = set_mode_params(flavour, intent)
    if flavour is Flavour.PX4:
        m, s = px4_split(custom_mode)
        return m == int(main) and (m != PX4_MAIN_AUTO or s == int(sub))
    return custom_mode == int(main)


# MAV_PARAM_TYPE_* integer types (UINT8 .. INT32); REAL32 = 9
_PARAM_INT_TYPES = {1, 2, 3, 4, 5, 6}


def decode_param_value(flavour: Flavour, param_value: float, param_type: int) -> float:
    """PARAM_VALUE.param_value as the parameter's number.

    PX4 packs integer parameters bytewise into the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE
    _BYTEWISE); ArduPilot converts them with a C cast.
    """
    if flavour is Flavour.PX4 and param_type in _PARAM_INT_TYPES:
        raw = struct.unpack("<i", struct.pack("<f", param_value))[0]
        if param_type in (1, 3, 5):  # unsigned
            raw &= {1: 0xFF, 3: 0xFFFF, 5: 0xFFFFFFFF}[param_type]
        return float(raw)
    return float(param_value)
