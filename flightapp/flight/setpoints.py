"""From the control law's force u_i (world ENU, newtons) to what an autopilot accepts: an attitude
quaternion (NED/FRD) and a normalized collective thrust.

- Thrust direction: r_d = u/|u|, limited to a cone of half-angle max_tilt about the vertical.
- Throttle: the paper's U_i = u_i . r_i with r_i the *measured* thrust direction (section III), through
  the vehicle's thrust model; clamped to [min, max] and flagged.
- Heading: held at a given yaw (the paper's law does not use the vehicles' yaw).
- The autopilot's own heading estimate may be offset from mocap's by yaw_offset = psi_autopilot -
  psi_mocap (both ENU); the attitude is sent in the autopilot's frame, i.e. turned by that offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp import frames
from flightapp.core.thrust import ThrustModel

FloatArray = NDArray[np.floating]


@dataclass(frozen=True, slots=True)
class AttitudeThrustSetpoint:
    q_ned_frd: FloatArray  # (w, x, y, z), body FRD -> local NED, in the autopilot's heading frame
    roll: float  # [rad], NED/FRD ZYX Euler angles of q_ned_frd
    pitch: float
    yaw_ned: float
    thrust: float  # normalized collective thrust [0, 1]
    thrust_n: float  # the force the throttle is meant to produce [N]
    tilt: float  # angle of the commanded thrust direction from the vertical [rad]
    tilt_limited: bool
    thrust_saturated: bool


def limit_tilt(direction: FloatArray, max_tilt: float) -> tuple[FloatArray, bool]:
    """Clamp a unit direction into the cone of half-angle max_tilt around +z (world, up)."""
    cz = float(direction[2])
    if cz >= math.cos(max_tilt):
        return direction, False
    h = direction[:2]
    hn = math.hypot(float(h[0]), float(h[1]))
    if hn < 1e-12:  # pointing straight down: no horizontal hint, fall back to vertical
        return np.array([0.0, 0.0, 1.0]), True
    s = math.sin(max_tilt)
    out = np.array([h[0] / hn * s, h[1] / hn * s, math.cos(max_tilt)])
    return out, True


def force_to_setpoint(
    u_world: FloatArray,
    r_measured_world: FloatArray | None,
    yaw_enu: float,
    thrust_model: ThrustModel,
    max_tilt: float,
    yaw_offset: float = 0.0,
    min_thrust: float = 0.0,
) -> AttitudeThrustSetpoint:
    """Convert the force u_i of eq. 12-14 (plus feedforward) into an attitude + thrust setpoint."""
    u = np.asarray(u_world, dtype=float)
    un = math.sqrt(float(u @ u))
    if un < 1e-9 or not np.all(np.isfinite(u)):
        direction = np.array([0.0, 0.0, 1.0])
        limited = True
    else:
        direction, limited = limit_tilt(u / un, max_tilt)
    # U_i = u_i . r_i with r_i measured (the model's ubar_i); fall back to |u| along the new direction
    r = direction if r_measured_world is None else np.asarray(r_measured_world, dtype=float)
    U = float(u @ r) if un >= 1e-9 else 0.0
    lo, hi = max(min_thrust, 0.0), thrust_model.max_thrust
    saturated = not (lo <= U <= hi)
    U_c = min(hi, max(lo, U))
    throttle = thrust_model.throttle(U_c)
    R_enu_flu = frames.thrust_dir_yaw_to_rot(direction, yaw_enu)
    if yaw_offset != 0.0:
        c, s = math.cos(yaw_offset), math.sin(yaw_offset)
        R_enu_flu = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_enu_flu
    R_ned_frd = frames.rot_enu_flu_to_ned_frd(R_enu_flu)
    roll, pitch, yaw_ned = frames.euler_zyx_from_rot(R_ned_frd)
    return AttitudeThrustSetpoint(
        q_ned_frd=frames.rot_to_quat(R_ned_frd),
        roll=roll,
        pitch=pitch,
        yaw_ned=yaw_ned,
        thrust=throttle,
        thrust_n=U_c,
        tilt=math.acos(max(-1.0, min(1.0, float(direction[2])))),
        tilt_limited=limited,
        thrust_saturated=saturated,
    )
