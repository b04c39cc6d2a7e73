"""Frame conventions, in one place.

- World (the paper's inertial frame): right-handed, z up. flightapp fixes it as ENU: x East, y North,
  z Up. Variables in it carry no suffix or `_world`.
- MAVLink local frame: NED (x North, y East, z Down), as PX4 and ArduPilot use. Suffix `_ned`.
- Vehicle body frames: FLU (x forward, y left, z up) for the world side, FRD for MAVLink. Suffix
  `_flu` / `_frd`.
- Quaternions are (w, x, y, z), Hamilton convention, rotating body vectors into the parent frame.

ENU -> NED is x_n = y_e, y_n = x_e, z_n = -z_e (a proper rotation, its own inverse).
Heading: psi_ned = pi/2 - psi_enu.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating]

# ENU -> NED: a proper rotation (det +1, 180 deg about (1,1,0)/sqrt2), symmetric and its own inverse.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_TO_ENU = ENU_TO_NED.T
# FLU body <-> FRD body: flip y and z.
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v_enu: FloatArray) -> FloatArray:
    out: FloatArray = ENU_TO_NED @ np.asarray(v_enu, dtype=float)
    return out


def ned_to_enu(v_ned: FloatArray) -> FloatArray:
    out: FloatArray = NED_TO_ENU @ np.asarray(v_ned, dtype=float)
    return out


def yaw_enu_to_ned(psi_enu: float) -> float:
    return wrap_pi(math.pi / 2 - psi_enu)


def yaw_ned_to_enu(psi_ned: float) -> float:
    return wrap_pi(math.pi / 2 - psi_ned)


def axis_pitch_deg(n_z: float) -> float:
    """The pitch of a unit axis n above the horizontal (world ENU): asin(n_z) in degrees, the
    argument clamped to [-1, 1] against rounding."""
    return math.degrees(math.asin(max(-1.0, min(1.0, n_z))))


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def quat_to_rot(q: FloatArray | Sequence[float]) -> FloatArray:
    """(w, x, y, z) unit quaternion -> rotation matrix."""
    w, x, y, z = (float(c) for c in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(m: Sequence[Sequence[float]] | FloatArray) -> tuple[float, float, float, float]:
    """Rotation matrix (nested sequences or a 3x3 array) -> unit quaternion (w, x, y, z), w >= 0
    (Shepperd's method, numerically robust). Scalar math: the mocap adapters run it per body and
    frame without numpy."""
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2])
        q = ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    elif m[1][1] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2])
        q = ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1])
        q = ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)


def rot_to_quat(R: FloatArray) -> FloatArray:
    """Rotation matrix -> (w, x, y, z) as an array, w >= 0 (`matrix_to_quat`)."""
    return np.array(matrix_to_quat(R))


def thrust_dir_yaw_to_rot(r: FloatArray, yaw: float) -> FloatArray:
    """Body orientation whose body z axis is the thrust direction r and whose heading is `yaw`
    (same frame as r). The body x axis is the heading projected orthogonally to r."""
    m = thrust_dir_yaw_axes(float(r[0]), float(r[1]), float(r[2]), yaw)
    return np.array(m).reshape(3, 3)


def thrust_dir_yaw_axes(
    rx: float, ry: float, rz: float, yaw: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """`thrust_dir_yaw_to_rot` on floats, the matrix row by row (m00, m01, ..., m22). Plain float
    arithmetic: it runs twice per control cycle, and numpy's cross/norm on 3-vectors cost ~40 us
    per call in overhead."""
    nr = math.sqrt(rx * rx + ry * ry + rz * rz)
    rx, ry, rz = rx / nr, ry / nr, rz / nr
    hx, hy = math.cos(yaw), math.sin(yaw)
    # y_b = r x heading, heading = (hx, hy, 0)
    yx, yy, yz = -rz * hy, rz * hx, rx * hy - ry * hx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz)
    if ny < 1e-9:  # thrust horizontal along the heading: degenerate, use r x e3
        yx, yy, yz = ry, -rx, 0.0
        ny = math.sqrt(yx * yx + yy * yy)
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    # x_b = y_b x r
    xx, xy, xz = yy * rz - yz * ry, yz * rx - yx * rz, yx * ry - yy * rx
    return (xx, yx, rx, xy, yy, ry, xz, yz, rz)


def rot_enu_flu_to_ned_frd(R_enu_flu: FloatArray) -> FloatArray:
    """Attitude of a FLU body in ENU -> attitude of the same body as FRD in NED."""
    return ENU_TO_NED @ R_enu_flu @ FLU_TO_FRD


def rot_ned_frd_to_enu_flu(R_ned_frd: FloatArray) -> FloatArray:
    return NED_TO_ENU @ R_ned_frd @ FLU_TO_FRD


def euler_zyx_from_rot(R: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, ZYX intrinsic (aerospace convention)."""
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw
