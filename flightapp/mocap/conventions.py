"""Source frame conventions: a mocap system's axes and length unit -> flightapp's world (ENU, z up, m).

A convention is a signed axis permutation M (3 x 3, entries 0/+1/-1, one non-zero per row and
column) and a length scale s (1 for metres, 1e-3 for millimetres):

    p_world = s M p_source          R_world = M R_source M^T

`axes` names, for each world axis (x East, y North, z Up), the source axis it is read from, e.g.
("x", "-z", "y") for a y-up system (Motive's default): world x = source x, world y = -source z,
world z = source y. The same M maps the rigid body's own frame (bodies created in a y-up system
have a y-up local frame), so R_world is conjugated, not just pre-multiplied. M may be improper
(det -1, a left-handed source): M R M^T is then still a proper rotation.

Configured once (mission `mocap.axes`, `mocap.unit`) and shown back to the operator by `describe()`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from flightapp.frames import matrix_to_quat as matrix_to_quat  # re-exported: the adapters use it

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

_AXIS = {"x": 0, "y": 1, "z": 2}
UNIT_SCALE = {"m": 1.0, "mm": 1e-3}

Z_UP: tuple[str, str, str] = ("x", "y", "z")
Y_UP: tuple[str, str, str] = ("x", "-z", "y")


class ConventionError(ValueError):
    """An axis remap that is not a signed permutation, or an unknown unit."""


@dataclass(frozen=True, slots=True)
class SourceConvention:
    axes: tuple[str, str, str] = Z_UP
    unit: str = "m"

    def __post_init__(self) -> None:
        if self.unit not in UNIT_SCALE:
            raise ConventionError(f"unit {self.unit!r}: expected one of {sorted(UNIT_SCALE)}")
        _matrix(self.axes)  # validates

    @property
    def scale(self) -> float:
        return UNIT_SCALE[self.unit]

    @property
    def matrix(self) -> Mat3:
        return _matrix(self.axes)

    @property
    def right_handed(self) -> bool:
        return _det(self.matrix) > 0

    def describe(self) -> str:
        up = {"z": "z-up", "-z": "z-down", "y": "y-up", "-y": "y-down", "x": "x-up", "-x": "x-down"}
        hand = "right-handed" if self.right_handed else "LEFT-handed"
        return (
            f"source {up[self.axes[2]]} {hand}, {self.unit}: world (E, N, U) = "
            f"({', '.join(self.axes)}) x {self.scale:g}"
        )

    # ------------------------------------------------------------ conversions
    def position_to_world(self, p: Sequence[float]) -> Vec3:
        m, s = self.matrix, self.scale
        return (
            s * _dot(m[0], p),
            s * _dot(m[1], p),
            s * _dot(m[2], p),
        )

    def position_from_world(self, p: Sequence[float]) -> Vec3:
        m, s = self.matrix, self.scale
        mt = _transpose(m)
        return (_dot(mt[0], p) / s, _dot(mt[1], p) / s, _dot(mt[2], p) / s)

    def rotation_to_world(self, r: Mat3) -> Mat3:
        m = self.matrix
        return _mul(_mul(m, r), _transpose(m))

    def rotation_from_world(self, r: Mat3) -> Mat3:
        m = self.matrix
        return _mul(_mul(_transpose(m), r), m)

    def quaternion_to_world(self, q: Quat) -> Quat:
        return matrix_to_quat(self.rotation_to_world(quat_to_matrix(q)))

    def quaternion_from_world(self, q: Quat) -> Quat:
        return matrix_to_quat(self.rotation_from_world(quat_to_matrix(q)))


def parse_axes(axes: Sequence[str]) -> tuple[str, str, str]:
    if len(axes) != 3:
        raise ConventionError(f"axes: 3 entries expected, got {len(axes)}")
    a = tuple(str(x).strip().lower().replace("+", "") for x in axes)
    _matrix(a)
    return a  # type: ignore[return-value]


def _matrix(axes: Sequence[str]) -> Mat3:
    rows: list[Vec3] = []
    used: set[int] = set()
    for name in axes:
        sign = -1.0 if name.startswith("-") else 1.0
        key = name.lstrip("-+")
        if key not in _AXIS:
            raise ConventionError(f"axis {name!r}: expected x, y, z, optionally signed (-z)")
        k = _AXIS[key]
        if k in used:
            raise ConventionError(f"axes {list(axes)}: source axis {key} used twice")
        used.add(k)
        row = [0.0, 0.0, 0.0]
        row[k] = sign
        rows.append((row[0], row[1], row[2]))
    if len(rows) != 3:
        raise ConventionError(f"axes: 3 entries expected, got {len(rows)}")
    return rows[0], rows[1], rows[2]


# ------------------------------------------------------------ small 3x3 / quaternion helpers
def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _transpose(m: Mat3) -> Mat3:
    return (
        (m[0][0], m[1][0], m[2][0]),
        (m[0][1], m[1][1], m[2][1]),
        (m[0][2], m[1][2], m[2][2]),
    )


def _mul(a: Mat3, b: Mat3) -> Mat3:
    bt = _transpose(b)
    return (
        (_dot(a[0], bt[0]), _dot(a[0], bt[1]), _dot(a[0], bt[2])),
        (_dot(a[1], bt[0]), _dot(a[1], bt[1]), _dot(a[1], bt[2])),
        (_dot(a[2], bt[0]), _dot(a[2], bt[1]), _dot(a[2], bt[2])),
    )


def _det(m: Mat3) -> float:
    return (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )


def orthonormal_error(r: Mat3) -> float:
    """max |R^T R - I| entry and |det R - 1|: how far r is from a rotation."""
    rtr = _mul(_transpose(r), r)
    err = max(abs(rtr[i][j] - (1.0 if i == j else 0.0)) for i in range(3) for j in range(3))
    return max(err, abs(_det(r) - 1.0))


def quat_to_matrix(q: Quat) -> Mat3:
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def euler_xyz_to_matrix(rx: float, ry: float, rz: float) -> Mat3:
    """Vicon's Euler XYZ: R = Rx(rx) Ry(ry) Rz(rz) (the DataStream SDK's MatrixToEulerXYZ inverse)."""
    cx, sx, cy, sy, cz, sz = (
        math.cos(rx),
        math.sin(rx),
        math.cos(ry),
        math.sin(ry),
        math.cos(rz),
        math.sin(rz),
    )
    return (
        (cy * cz, -cy * sz, sy),
        (cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy),
        (sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy),
    )


def matrix_to_euler_xyz(m: Mat3) -> Vec3:
    ry = math.asin(max(-1.0, min(1.0, m[0][2])))
    if abs(math.cos(ry)) > 1e-9:
        rx = math.atan2(-m[1][2], m[2][2])
        rz = math.atan2(-m[0][1], m[0][0])
    else:  # gimbal lock
        rx = math.atan2(m[1][0], m[1][1]) if ry > 0 else -math.atan2(m[0][1], m[1][1])
        rz = 0.0
    return (rx, ry, rz)
