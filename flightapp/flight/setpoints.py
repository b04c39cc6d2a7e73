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
from collections.abc import Sequence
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


def _floats3(v: Sequence[float] | FloatArray) -> list[float]:
    """A 3-vector's components as Python floats (a list of floats, the cycle's own form, as is)."""
    if type(v) is list:
        return v
    return np.asarray(v, dtype=float).tolist()  # type: ignore[no-any-return]


def force_to_setpoint(
    u_world: Sequence[float] | FloatArray,
    r_measured_world: Sequence[float] | FloatArray | None,
    yaw_enu: float,
    thrust_model: ThrustModel,
    max_tilt: float,
    yaw_offset: float = 0.0,
    min_thrust: float = 0.0,
) -> AttitudeThrustSetpoint:
    """Convert the force u_i of eq. 12-14 (plus feedforward) into an attitude + thrust setpoint.

    Plain float arithmetic on the 3-vectors and 3x3 rotations (it runs twice per control cycle,
    before the setpoints are sent; numpy's per-call overhead on such small arrays was most of its
    cost): the same conversions as flightapp.frames (rot_enu_flu_to_ned_frd, euler_zyx_from_rot,
    rot_to_quat), equal to them to rounding (tests/flight/test_setpoints.py)."""
    ux, uy, uz = _floats3(u_world)
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    if un < 1e-9 or not (math.isfinite(ux) and math.isfinite(uy) and math.isfinite(uz)):
        dx, dy, dz = 0.0, 0.0, 1.0
        limited = True
    else:
        dx, dy, dz = ux / un, uy / un, uz / un
        # limit_tilt, on floats
        if dz >= math.cos(max_tilt):
            limited = False
        else:
            limited = True
            hn = math.hypot(dx, dy)
            if hn < 1e-12:  # pointing straight down: no horizontal hint, fall back to vertical
                dx, dy, dz = 0.0, 0.0, 1.0
            else:
                st = math.sin(max_tilt)
                dx, dy, dz = dx / hn * st, dy / hn * st, math.cos(max_tilt)
    # U_i = u_i . r_i with r_i measured (the model's ubar_i); fall back to |u| along the new direction
    if r_measured_world is None:
        rx, ry, rz = dx, dy, dz
    else:
        rx, ry, rz = _floats3(r_measured_world)
    U = (ux * rx + uy * ry + uz * rz) if un >= 1e-9 else 0.0
    lo, hi = max(min_thrust, 0.0), thrust_model.max_thrust
    saturated = not (lo <= U <= hi)
    U_c = min(hi, max(lo, U))
    throttle = thrust_model.throttle(U_c)
    # body axes (FLU) in ENU: the columns of frames.thrust_dir_yaw_to_rot
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = frames.thrust_dir_yaw_axes(dx, dy, dz, yaw_enu)
    if yaw_offset != 0.0:  # R_z(yaw_offset) @ R
        c, s = math.cos(yaw_offset), math.sin(yaw_offset)
        a00, a01, a02, a10, a11, a12 = (
            c * a00 - s * a10,
            c * a01 - s * a11,
            c * a02 - s * a12,
            s * a00 + c * a10,
            s * a01 + c * a11,
            s * a02 + c * a12,
        )
    # frames.rot_enu_flu_to_ned_frd: ENU_TO_NED @ R @ FLU_TO_FRD (swap rows x, y and negate z;
    # negate the body y and z columns)
    m00, m01, m02 = a10, -a11, -a12
    m10, m11, m12 = a00, -a01, -a02
    m20, m21, m22 = -a20, a21, a22
    # frames.euler_zyx_from_rot
    pitch = -math.asin(max(-1.0, min(1.0, m20)))
    roll = math.atan2(m21, m22)
    yaw_ned = math.atan2(m10, m00)
    return AttitudeThrustSetpoint(
        q_ned_frd=_rot_to_quat(m00, m01, m02, m10, m11, m12, m20, m21, m22),
        roll=roll,
        pitch=pitch,
        yaw_ned=yaw_ned,
        thrust=throttle,
        thrust_n=U_c,
        tilt=math.acos(max(-1.0, min(1.0, dz))),
        tilt_limited=limited,
        thrust_saturated=saturated,
    )


def _rot_to_quat(
    m00: float,
    m01: float,
    m02: float,
    m10: float,
    m11: float,
    m12: float,
    m20: float,
    m21: float,
    m22: float,
) -> FloatArray:
    """frames.rot_to_quat on the matrix's floats: Shepperd's method, unit, w >= 0."""
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if not w >= 0:  # as frames.rot_to_quat: q if q[0] >= 0 else -q
        w, x, y, z = -w, -x, -y, -z
    return np.array((w, x, y, z))
