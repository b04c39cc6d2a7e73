"""The UAVs-bar model of section III: state (eq. 1), constraints (eq. 4), tensions, vector field (eqs. 6-8).

World frame: the paper's inertial frame, z up (e3 = up), SI units.

State layout, eq. 1 (0-based slices into the 32-vector z):

    p  0:3    bar centre of mass position        v  12:15   bar velocity
    n  3:6    bar axis (unit vector)             w  15:18   bar angular velocity (w . n = 0)
    p1 6:9    vehicle 1 position                 v1 18:21   vehicle 1 velocity
    p2 9:12   vehicle 2 position                 v2 21:24   vehicle 2 velocity
    r1 24:27  vehicle 1 thrust direction         xi1 30     vehicle 1 vertical integral error
    r2 27:30  vehicle 2 thrust direction         xi2 31     vehicle 2 vertical integral error

Every function here accepts real or complex arrays and avoids abs()/norm(), so that derivatives can be
taken by complex step to machine precision (see flightapp.core.linearize).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flightapp.core.params import SystemParams

Array = NDArray[Any]  # real, or complex during complex-step differentiation

STATE_DIM = 32
INPUT_DIM = 6
CONSTRAINT_DIM = 8

P = slice(0, 3)
N = slice(3, 6)
P1 = slice(6, 9)
P2 = slice(9, 12)
V = slice(12, 15)
W = slice(15, 18)
V1 = slice(18, 21)
V2 = slice(21, 24)
R1 = slice(24, 27)
R2 = slice(27, 30)
XI1 = 30
XI2 = 31

POS = (P1, P2)
VEL = (V1, V2)
THR = (R1, R2)
XI = (XI1, XI2)

E1 = np.array([1.0, 0.0, 0.0])
E2 = np.array([0.0, 1.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])


def skew(a: Array) -> Array:
    """S(a) with S(a) b = a x b (section II)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]], dtype=a.dtype)


def cross(a: Array, b: Array) -> Array:
    # Explicit form: np.cross is ~10x slower on 3-vectors and this keeps complex steps intact.
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def sqnorm(a: Array) -> Array:
    return a @ a


def cable_vector(z: Array, params: SystemParams, i: int) -> Array:
    """q_i = p_i - (p + d_i n): from the attachment point on the bar to vehicle i (length l_i on Z)."""
    d = params.vehicles[i].d
    return z[POS[i]] - (z[P] + d * z[N])


def cable_rate(z: Array, params: SystemParams, i: int) -> Array:
    """dq_i/dt = v_i - (v + d_i S(w) n)."""
    d = params.vehicles[i].d
    return z[VEL[i]] - (z[V] + d * cross(z[W], z[N]))


def cable_direction(z: Array, params: SystemParams, i: int) -> Array:
    """n_i = (p_i - (p + d_i n)) / l_i, the unit vector from the bar to vehicle i (eq. 6)."""
    return cable_vector(z, params, i) / params.vehicles[i].cable_length


def constraints(z: Array, params: SystemParams) -> Array:
    """f(z) of eq. 4; the state space is {z : f(z) = 0} (eq. 3)."""
    n, w = z[N], z[W]
    out = [sqnorm(n) - 1.0, n @ w]
    for i in (0, 1):
        out.append(sqnorm(cable_vector(z, params, i)) - params.vehicles[i].cable_length ** 2)
    for i in (0, 1):
        out.append(cable_vector(z, params, i) @ cable_rate(z, params, i))
    for i in (0, 1):
        out.append(sqnorm(z[THR[i]]) - 1.0)
    return np.array(out)


def constraints_jacobian(z: Array, params: SystemParams) -> NDArray[np.floating]:
    """f'(z) in R^{8x32}, closed form (checked against complex step in the tests)."""
    zr = np.real(z)
    F = np.zeros((CONSTRAINT_DIM, STATE_DIM))
    n, w = zr[N], zr[W]
    F[0, N] = 2 * n
    F[1, N] = w
    F[1, W] = n
    for i in (0, 1):
        d = params.vehicles[i].d
        q = cable_vector(zr, params, i)
        qd = cable_rate(zr, params, i)
        # row 2+i: |q|^2 - l^2
        F[2 + i, P] = -2 * q
        F[2 + i, N] = -2 * d * q
        F[2 + i, POS[i]] = 2 * q
        # row 4+i: h = q . qdot with qdot = v_i - v - d (w x n); q.(w x n) = n.(q x w) = w.(n x q)
        F[4 + i, P] = -qd
        F[4 + i, N] = -d * qd - d * cross(q, w)
        F[4 + i, POS[i]] = qd
        F[4 + i, V] = -q
        F[4 + i, W] = -d * cross(n, q)
        F[4 + i, VEL[i]] = q
        F[6 + i, THR[i]] = 2 * zr[THR[i]]
    return F


def thrust_forces(z: Array, u: Array) -> tuple[Array, Array]:
    """ubar_i = (u_i . r_i) r_i: the force vehicle i actually produces (section III)."""
    r1, r2 = z[R1], z[R2]
    u1, u2 = u[0:3], u[3:6]
    return (u1 @ r1) * r1, (u2 @ r2) * r2


def tensions_from_forces(z: Array, params: SystemParams, ubar1: Array, ubar2: Array) -> Array:
    """Cable tensions T1, T2 (the closed form stated after eq. 9), given the produced forces ubar_i.

    They follow from requiring Z(z, u) to be tangent to the state space: the second time derivative of
    |q_i|^2 - l_i^2 must vanish. This closed form is correct as printed (verified in the tests against a
    direct solve of the tangency condition).
    """
    m, J = params.m, params.J
    m1, m2 = params.m1, params.m2
    d1, d2 = params.d1, params.d2
    l1, l2 = params.l1, params.l2
    n, w = z[N], z[W]
    n1 = cable_direction(z, params, 0)
    n2 = cable_direction(z, params, 1)
    cos_t = n1 @ n2
    a = cross(n, n1)
    b = cross(n, n2)
    M11 = m / m1 + 1.0 + m * d1 * d1 / J * (a @ a)
    M22 = m / m2 + 1.0 + m * d2 * d2 / J * (b @ b)
    M12 = cos_t + m * d1 * d2 / J * (a @ b)
    ww = w @ w
    rhs1 = (
        m / m1 * (n1 @ ubar1) + m * sqnorm(cable_rate(z, params, 0)) / l1 + m * ww * d1 * (n @ n1)
    )
    rhs2 = (
        m / m2 * (n2 @ ubar2) + m * sqnorm(cable_rate(z, params, 1)) / l2 + m * ww * d2 * (n @ n2)
    )
    det = M11 * M22 - M12 * M12
    return np.array([(M22 * rhs1 - M12 * rhs2) / det, (M11 * rhs2 - M12 * rhs1) / det])


def tensions(z: Array, u: Array, params: SystemParams) -> Array:
    """T(z, ubar) with ubar = ((u1.r1) r1, (u2.r2) r2)."""
    ub1, ub2 = thrust_forces(z, u)
    return tensions_from_forces(z, params, ub1, ub2)


def tensions_floats(
    z: Sequence[float], u: Sequence[float], params: SystemParams
) -> tuple[float, float]:
    """`tensions` on Python floats (z: the 32 floats of eq. 1, u: the 6 of (u1, u2)): the flight's
    once-per-cycle estimate, where numpy's per-call overhead on 3-vectors was most of the cost.
    The same closed form term by term (tensions_from_forces is the reference; equal to it to
    rounding: tests/core/test_control_fast_path.py)."""
    m, J = params.m, params.J
    v1, v2 = params.vehicles
    m1, m2, d1, d2, l1, l2 = v1.mass, v2.mass, v1.d, v2.d, v1.cable_length, v2.cable_length
    px, py, pz, nx, ny, nz = z[0], z[1], z[2], z[3], z[4], z[5]
    vx, vy, vz, wx, wy, wz = z[12], z[13], z[14], z[15], z[16], z[17]
    # n_i = (p_i - (p + d_i n)) / l_i, the cable directions
    a1x, a1y, a1z = (
        (z[6] - (px + d1 * nx)) / l1,
        (z[7] - (py + d1 * ny)) / l1,
        (z[8] - (pz + d1 * nz)) / l1,
    )
    a2x, a2y, a2z = (
        (z[9] - (px + d2 * nx)) / l2,
        (z[10] - (py + d2 * ny)) / l2,
        (z[11] - (pz + d2 * nz)) / l2,
    )
    # ubar_i = (u_i . r_i) r_i
    r1x, r1y, r1z, r2x, r2y, r2z = z[24], z[25], z[26], z[27], z[28], z[29]
    k1 = u[0] * r1x + u[1] * r1y + u[2] * r1z
    k2 = u[3] * r2x + u[4] * r2y + u[5] * r2z
    # a = n x n1, b = n x n2
    ax, ay, az = ny * a1z - nz * a1y, nz * a1x - nx * a1z, nx * a1y - ny * a1x
    bx, by, bz = ny * a2z - nz * a2y, nz * a2x - nx * a2z, nx * a2y - ny * a2x
    M11 = m / m1 + 1.0 + m * d1 * d1 / J * (ax * ax + ay * ay + az * az)
    M22 = m / m2 + 1.0 + m * d2 * d2 / J * (bx * bx + by * by + bz * bz)
    M12 = (a1x * a2x + a1y * a2y + a1z * a2z) + m * d1 * d2 / J * (ax * bx + ay * by + az * bz)
    ww = wx * wx + wy * wy + wz * wz
    # w x n, for the cable rates v_i - (v + d_i S(w) n)
    sx, sy, sz = wy * nz - wz * ny, wz * nx - wx * nz, wx * ny - wy * nx
    q1x, q1y, q1z = z[18] - (vx + d1 * sx), z[19] - (vy + d1 * sy), z[20] - (vz + d1 * sz)
    q2x, q2y, q2z = z[21] - (vx + d2 * sx), z[22] - (vy + d2 * sy), z[23] - (vz + d2 * sz)
    rhs1 = (
        m / m1 * (a1x * (k1 * r1x) + a1y * (k1 * r1y) + a1z * (k1 * r1z))
        + m * (q1x * q1x + q1y * q1y + q1z * q1z) / l1
        + m * ww * d1 * (nx * a1x + ny * a1y + nz * a1z)
    )
    rhs2 = (
        m / m2 * (a2x * (k2 * r2x) + a2y * (k2 * r2y) + a2z * (k2 * r2z))
        + m * (q2x * q2x + q2y * q2y + q2z * q2z) / l2
        + m * ww * d2 * (nx * a2x + ny * a2y + nz * a2z)
    )
    det = M11 * M22 - M12 * M12
    return (M22 * rhs1 - M12 * rhs2) / det, (M11 * rhs2 - M12 * rhs1) / det


@dataclass(frozen=True, slots=True)
class AttitudeLoop:
    """Attitude inner-loop gains k_r^1, k_r^2 of eq. 7 (first-order model of each autopilot)."""

    k_r1: float
    k_r2: float


def attitude_rate(r: Array, u: Array, k_r: float) -> Array:
    """Eq. 7: dr/dt = S(k_r S(r) u/|u|) r = k_r (I - r r^T) u/|u|.

    This drives r towards u/|u|. (The sentence after eq. 9 writes k_r S(r) S(r) u/|u|, which equals
    -k_r (I - r r^T) u/|u| and would drive r away from u: a sign typo, see docs/paper-corrections.md.)
    """
    uhat = u / np.sqrt(u @ u)
    return k_r * cross(cross(r, uhat), r)


def vector_field(
    z: Array,
    u: Array,
    params: SystemParams,
    attitude: AttitudeLoop,
    p_ref: tuple[Array, Array] | None = None,
) -> Array:
    """Z(z, u) of eq. 6: kinematics, dynamics, attitude inner loop (eq. 7), integrators (eq. 8).

    p_ref: the vehicles' reference positions used by the integrators. Eq. 8 is written for the
    equilibrium of eq. 10 (xi_i' = e3.p_i - l_i); with Remark 1's moved frame the reference heights
    are e3.p_i*, so the caller may pass them. Default: eq. 10 (p_i* = d_i e1 + l_i e3).
    """
    ub1, ub2 = thrust_forces(z, u)
    T = tensions_from_forces(z, params, ub1, ub2)
    return vector_field_given_tensions(z, u, params, attitude, T, p_ref)


def vector_field_given_tensions(
    z: Array,
    u: Array,
    params: SystemParams,
    attitude: AttitudeLoop,
    T: Array,
    p_ref: tuple[Array, Array] | None = None,
) -> Array:
    """Eq. 6 with the cable tensions T = (T1, T2) given instead of solved for.

    With the closed-form tensions this is Z; with any other T the field leaves the manifold (the
    tensions are exactly what keeps it tangent), which the tests use to check the closed form.
    """
    g, m, J = params.g, params.m, params.J
    n, w = z[N], z[W]
    ub1, ub2 = thrust_forces(z, u)
    n1 = cable_direction(z, params, 0)
    n2 = cable_direction(z, params, 1)
    m1, m2 = params.m1, params.m2
    d1, d2 = params.d1, params.d2

    dz = np.zeros(STATE_DIM, dtype=np.result_type(z, u, T))
    dz[P] = z[V]
    dz[N] = cross(w, n)
    dz[P1] = z[V1]
    dz[P2] = z[V2]
    dz[V] = (T[0] * n1 + T[1] * n2) / m - g * E3
    # Thin bar: angular momentum J w for w perpendicular to n; the torque of the tensions applied at
    # d_i n is perpendicular to n, so w stays perpendicular to n.
    dz[W] = (d1 * T[0] * cross(n, n1) + d2 * T[1] * cross(n, n2)) / J
    dz[V1] = (ub1 - T[0] * n1) / m1 - g * E3
    dz[V2] = (ub2 - T[1] * n2) / m2 - g * E3
    dz[R1] = attitude_rate(z[R1], u[0:3], attitude.k_r1)
    dz[R2] = attitude_rate(z[R2], u[3:6], attitude.k_r2)
    if p_ref is None:
        h1, h2 = params.l1, params.l2
    else:
        h1, h2 = p_ref[0][2], p_ref[1][2]
    dz[XI1] = z[P1][2] - h1
    dz[XI2] = z[P2][2] - h2
    return dz


def equilibrium_input(params: SystemParams, m_bar: float | None = None) -> NDArray[np.floating]:
    """u* of eq. 11, with bar mass m_bar (defaults to params.m; the control law uses m_hat)."""
    m = params.m if m_bar is None else m_bar
    d1, d2, g = params.d1, params.d2, params.g
    u1 = (params.m1 + m * d2 / (d2 - d1)) * g * E3
    u2 = (params.m2 + m * d1 / (d1 - d2)) * g * E3
    return np.concatenate([u1, u2])


def equilibrium_state(
    params: SystemParams, xi_star: tuple[float, float] = (0.0, 0.0)
) -> NDArray[np.floating]:
    """z* of eq. 10, corrected: the thrust directions at hover are r_i* = e3 (the text prints e1).

    Bar at the origin along e1, each vehicle straight above its attachment point.
    """
    z = np.zeros(STATE_DIM)
    z[N] = E1
    for i in (0, 1):
        vp = params.vehicles[i]
        z[POS[i]] = vp.d * E1 + vp.cable_length * E3
        z[THR[i]] = E3
    z[XI1], z[XI2] = xi_star
    return z


def tension_at_equilibrium(params: SystemParams) -> NDArray[np.floating]:
    """Static tensions at z*: the bar's weight shared by the torque balance (m g d2/(d2-d1), ...)."""
    m, g, d1, d2 = params.m, params.g, params.d1, params.d2
    return np.array([m * g * d2 / (d2 - d1), m * g * d1 / (d1 - d2)])


def kinetic_energy(z: Array, params: SystemParams) -> float:
    v, w = np.real(z[V]), np.real(z[W])
    e = 0.5 * params.m * float(v @ v) + 0.5 * params.J * float(w @ w)
    for i in (0, 1):
        vi = np.real(z[VEL[i]])
        e += 0.5 * params.vehicles[i].mass * float(vi @ vi)
    return e


def potential_energy(z: Array, params: SystemParams) -> float:
    zr = np.real(z)
    e = params.m * params.g * float(zr[P][2])
    for i in (0, 1):
        e += params.vehicles[i].mass * params.g * float(zr[POS[i]][2])
    return e
