"""What the mock autopilot receives, decoded from MAVLink into typed values (world ENU, SI units):
attitude targets, position/velocity targets and vision samples, and the vision estimate they make.

Pure: each decoder maps a message (and what it needs of the state) to a value, or to `Invalid` /
`Ignored` with no side effects; the endpoint counts the refusals, the vehicle keeps the values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.frames import ned_to_enu, quat_to_rot, rot_ned_frd_to_enu_flu
from flightapp.sim.interfaces import FloatArray

M = mavlink

# SET_ATTITUDE_TARGET type_mask bits
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128


@dataclass(slots=True)
class VisionEstimate:
    t: float  # clock time received
    position_ned: FloatArray
    velocity_ned: FloatArray
    q_ned_frd: FloatArray | None
    has_velocity_input: bool
    t_sample: float | None = None  # the sender's timestamp [s], if it sent one


@dataclass(slots=True)
class AttitudeTarget:
    t: float
    R_enu_flu: FloatArray  # desired attitude (world side)
    thrust: float  # as sent (flavour decides its meaning)
    rates_frd: FloatArray
    type_mask: int


@dataclass(slots=True)
class PositionTarget:
    t: float
    position_enu: FloatArray | None
    velocity_enu: FloatArray | None
    yaw_enu: float | None


@dataclass(frozen=True, slots=True)
class VisionSample:
    """One vision message: position (NED), attitude, velocity if it carried one, sender time."""

    position_ned: FloatArray
    q_ned_frd: FloatArray | None
    velocity_ned: FloatArray | None
    t_sample: float | None


class Invalid:
    """NaN/inf, a non-unit quaternion or an out-of-range field (counted rx_invalid_values)."""


class Ignored:
    """Valid, but not something the mock acts on (wrong frame; counted rx_ignored)."""


INVALID = Invalid()
IGNORED = Ignored()


def finite(*vals: float) -> bool:
    return all(math.isfinite(float(v)) for v in vals)


def decode_attitude_target(
    msg: Any, prev: AttitudeTarget | None, attitude_now: Callable[[], FloatArray], now: float
) -> AttitudeTarget | Invalid:
    """SET_ATTITUDE_TARGET -> target. Ignored fields keep the previous target's (thrust) or its
    attitude (attitude-ignore; else the current attitude, asked for only then); ignored rates are
    zero."""
    q = [float(v) for v in msg.q]
    rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], float)
    mask = int(msg.type_mask)
    thrust = float(msg.thrust)
    if not finite(*q, thrust) or not np.all(np.isfinite(rates)):
        return INVALID
    if mask & ATT_IGNORE_ATTITUDE:
        r_des = prev.R_enu_flu if prev is not None else attitude_now()
    else:
        nq = math.sqrt(sum(c * c for c in q))
        if abs(nq - 1.0) > 0.1:  # both autopilots drop non-unit quaternions
            return INVALID
        r_des = rot_ned_frd_to_enu_flu(quat_to_rot(np.array(q) / nq))
    if mask & ATT_IGNORE_THRUST:
        thrust = prev.thrust if prev is not None else 0.0
    for bit, i in (
        (ATT_IGNORE_ROLL_RATE, 0),
        (ATT_IGNORE_PITCH_RATE, 1),
        (ATT_IGNORE_YAW_RATE, 2),
    ):
        if mask & bit:
            rates[i] = 0.0
    return AttitudeTarget(now, r_des, thrust, rates, mask)


def decode_position_target(msg: Any, now: float) -> PositionTarget | Invalid | Ignored:
    """SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED only) -> target in ENU (yaw from north-clockwise
    to east-counter-clockwise); acceleration fields are not used."""
    mask = int(msg.type_mask)
    if int(msg.coordinate_frame) != M.MAV_FRAME_LOCAL_NED:
        return IGNORED
    pos = None if mask & 0b111 else np.array([msg.x, msg.y, msg.z], float)
    vel = None if mask & 0b111000 else np.array([msg.vx, msg.vy, msg.vz], float)
    yaw = None if mask & 1024 else float(msg.yaw)
    vals = [v for v in (pos, vel) if v is not None]
    if any(not np.all(np.isfinite(v)) for v in vals) or (yaw is not None and not finite(yaw)):
        return INVALID
    return PositionTarget(
        now,
        None if pos is None else ned_to_enu(pos),
        None if vel is None else ned_to_enu(vel),
        None if yaw is None else math.pi / 2 - yaw,
    )


def decode_vision(msg: Any) -> VisionSample | Invalid | Ignored:
    """VISION_POSITION_ESTIMATE, ATT_POS_MOCAP or ODOMETRY (LOCAL_NED / LOCAL_FRD; a body-FRD
    velocity is rotated to NED by q) -> a sample."""
    t = msg.get_type()
    q: FloatArray | None = None
    vel: FloatArray | None = None
    if t == "VISION_POSITION_ESTIMATE":
        pos = np.array([msg.x, msg.y, msg.z], float)
        if not finite(msg.roll, msg.pitch, msg.yaw):
            return INVALID
    elif t == "ATT_POS_MOCAP":
        pos = np.array([msg.x, msg.y, msg.z], float)
        q = np.array(msg.q, float)
    else:  # ODOMETRY
        if int(msg.frame_id) not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
            return IGNORED
        pos = np.array([msg.x, msg.y, msg.z], float)
        q = np.array(msg.q, float)
        v = np.array([msg.vx, msg.vy, msg.vz], float)
        if np.all(np.isfinite(v)):
            if int(msg.child_frame_id) == M.MAV_FRAME_BODY_FRD and np.all(np.isfinite(q)):
                v = quat_to_rot(q / max(float(np.linalg.norm(q)), 1e-9)) @ v  # FRD -> NED
            vel = v
    if not np.all(np.isfinite(pos)) or (q is not None and not np.all(np.isfinite(q))):
        return INVALID
    if q is not None and abs(float(np.linalg.norm(q)) - 1.0) > 0.1:
        return INVALID
    usec = getattr(msg, "usec", getattr(msg, "time_usec", 0))
    return VisionSample(pos, q, vel, float(usec) * 1e-6 if usec else None)


def fuse_vision(prev: VisionEstimate | None, sample: VisionSample, now: float) -> VisionEstimate:
    """The estimate after a vision sample: its velocity if it carried one, else a finite
    difference of positions (on the sender's timestamps when both have one: receive times jitter),
    averaged with the previous velocity."""
    pos = sample.position_ned
    if prev is not None and sample.t_sample is not None and prev.t_sample is not None:
        dt = sample.t_sample - prev.t_sample
    else:
        dt = now - prev.t if prev is not None else 0.0
    if sample.velocity_ned is not None:
        v_ned, has_v = sample.velocity_ned, True
    elif prev is not None and 1e-3 < dt < 0.5:
        raw = (pos - prev.position_ned) / dt
        v_ned, has_v = 0.5 * prev.velocity_ned + 0.5 * raw, False
    elif prev is not None and abs(dt) <= 1e-3:
        v_ned, has_v = prev.velocity_ned, False
    else:
        v_ned, has_v = np.zeros(3), False
    return VisionEstimate(now, pos, v_ned, sample.q_ned_frd, has_v, sample.t_sample)
