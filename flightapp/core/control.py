"""The control law of section IV: PID of eq. 13 (corrected), saturated form of eq. 14, feedforward of
eq. 11 with the expected bar mass m_hat, equilibrium integral errors of eq. 15 (corrected), and Remark 1
(any bar position and heading, by moving and rotating the frame).

Not in the paper: `control_law_tracking`, the law for a moving reference (velocity errors damped,
the reference's acceleration fed forward), which is `control_law` itself for a constant one
(docs/paper-corrections.md, "Moving references").

Pure functions of (state, reference, gains). World frame z-up, SI units.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.model import Array
from flightapp.core.params import (
    BarReference,
    ControllerConfig,
    Saturations,
    SystemParams,
    VehicleGains,
)


def sat(x: Array | float, s: float | None) -> Array | float:
    """sigma(x, s) = s x / sqrt(s^2 + x^2) of Remark 2; identity when s is None (eq. 13)."""
    if s is None:
        return x
    return s * x / np.sqrt(s * s + x * x)


def rot_z(yaw: float) -> NDArray[np.floating]:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_reference_frame(z_world: Array, ref: BarReference) -> Array:
    """Remark 1: express the state in the frame whose origin is p* and whose x axis is n*.

    Positions are shifted by p* and every vector rotated by R_z(psi*)^T; xi is a scalar height error.
    """
    Rt = rot_z(ref.yaw).T
    p_star = np.asarray(ref.position, dtype=float)
    z = np.array(z_world, copy=True)
    for sl in (M.P, M.P1, M.P2):
        z[sl] = Rt @ (z_world[sl] - p_star)
    for sl in (M.N, M.V, M.W, M.V1, M.V2, M.R1, M.R2):
        z[sl] = Rt @ z_world[sl]
    return z


def vehicle_reference_positions(
    params: SystemParams, ref: BarReference
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """p_i* in the world: above the bar's attachment points at the desired pose (eq. 10 + Remark 1):
    p* + R_z(psi*) (d_i e1) + l_i e3, on floats (R_z(psi*) d_i e1 = d_i (cos psi*, sin psi*, 0))."""
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    px, py, pz = (float(x) for x in ref.position)
    out = []
    for vp in params.vehicles:
        d = vp.d
        out.append(np.array((px + c * d, py + s * d, pz + vp.cable_length)))
    return out[0], out[1]


def feedforward(params: SystemParams, m_hat: float) -> NDArray[np.floating]:
    """u*|_{m = m_hat} of eq. 11 (world frame; vertical, so unchanged by Remark 1's rotation)."""
    return M.equilibrium_input(params, m_bar=m_hat)


@dataclass(frozen=True, slots=True)
class SaturationFlags:
    """Which saturated channels of eq. 14 are beyond their level (|x| > s: sigma(x) < 0.71 x)."""

    x: bool = False
    y: bool = False
    z: bool = False
    integral: bool = False

    @property
    def any(self) -> bool:
        return self.x or self.y or self.z or self.integral


NO_SATURATION = SaturationFlags()


def _beyond(x: Array | float, s: float | None) -> bool:
    return s is not None and abs(complex(x).real) > s


def pid_local(
    z_local: Array,
    i: int,
    params: SystemParams,
    gains: VehicleGains,
    sats: Saturations,
) -> tuple[Array, SaturationFlags]:
    """u_i^pid of eq. 13 / eq. 14 in the reference frame (bar desired at the origin along e1).

    Correction: the z law of eq. 13 prints e2^T (p_i - p_i*); it is e3^T (p_i - p_i*) as in eq. 14.
    """
    vp = params.vehicles[i]
    mi, di, li = vp.mass, vp.d, vp.cable_length
    e = z_local[M.POS[i]] - np.array([di, 0.0, li])
    v = z_local[M.VEL[i]]
    n = z_local[M.N]
    w = z_local[M.W]
    xi = z_local[M.XI[i]]
    ux, uy, uz, flags = _pid_terms(e, v, n[1], w[2], xi, mi, di, li, gains, sats, sat)
    return np.array([ux, uy, uz]), flags


def _pid_terms(
    e: Any,
    v: Any,
    n_y: Any,
    w_z: Any,
    xi: Any,
    mi: float,
    di: float,
    li: float,
    g: VehicleGains,
    sats: Saturations,
    sat_fn: Callable[[Any, float | None], Any],
) -> tuple[Any, Any, Any, SaturationFlags]:
    """Eq. 13 / eq. 14 on scalars (the one place of the law): e = p_i - p_i*, v = v_i (local
    frame, indexable), n_y = e2 . n, w_z = e3 . w, xi = xi_i; numpy scalars (real or complex, from
    pid_local) or Python floats (from the real fast path of control_law, with a float sat_fn)."""
    ux = -mi * (g.kp_x * sat_fn(e[0], sats.p_x) + g.kd_x * sat_fn(v[0], sats.d_x))
    uy = -mi * (
        g.kp_y * sat_fn(e[1], sats.p_y) + g.kd_y * sat_fn(v[1], sats.d_y)
    ) - mi * di * li * (g.kp_psi * n_y + g.kd_psi * sat_fn(w_z, sats.omega_y))
    uz = -mi * (
        g.kp_z * sat_fn(e[2], sats.p_z)
        + g.kd_z * sat_fn(v[2], sats.d_z)
        + g.ki_z * sat_fn(xi, sats.i_z)
    )
    fx = _beyond(e[0], sats.p_x) or _beyond(v[0], sats.d_x)
    fy = _beyond(e[1], sats.p_y) or _beyond(v[1], sats.d_y) or _beyond(w_z, sats.omega_y)
    fz = _beyond(e[2], sats.p_z) or _beyond(v[2], sats.d_z)
    fi = _beyond(xi, sats.i_z)
    # nothing saturated (nearly every cycle): the shared all-False flags, not a new object
    flags = SaturationFlags(fx, fy, fz, fi) if (fx or fy or fz or fi) else NO_SATURATION
    return ux, uy, uz, flags


def _sat_float(x: float, s: float | None) -> float:
    """sat() on a Python float (math.sqrt: the same correctly rounded square root as np.sqrt)."""
    if s is None:
        return x
    return s * x / math.sqrt(s * s + x * x)


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """u^cl for both vehicles, world frame z-up [N], with the saturation flags of each."""

    u_world: NDArray[np.floating]  # shape (6,): (u1, u2)
    saturation: tuple[SaturationFlags, SaturationFlags]

    def u(self, i: int) -> NDArray[np.floating]:
        return self.u_world[3 * i : 3 * i + 3]


def control_law(z_world: Array, ref: BarReference, cfg: ControllerConfig) -> ControlOutput:
    """u^cl(z) = u*|_{m=m_hat} + (u_1^pid(z), u_2^pid(z)) (section IV), for any reference (Remark 1)."""
    if z_world.dtype == np.float64 and z_world.shape == (M.STATE_DIM,):
        return _control_law_real(z_world, ref, cfg)
    zl = to_reference_frame(z_world, ref)
    R = rot_z(ref.yaw)
    ff = feedforward(cfg.params, cfg.m_hat)
    out = np.empty(6, dtype=np.result_type(z_world, float))
    flags = []
    for i in (0, 1):
        u_loc, fl = pid_local(zl, i, cfg.params, cfg.gains[i], cfg.saturations)
        out[3 * i : 3 * i + 3] = ff[3 * i : 3 * i + 3] + R @ u_loc
        flags.append(fl)
    return ControlOutput(u_world=out, saturation=(flags[0], flags[1]))


def _control_law_real(z_world: Array, ref: BarReference, cfg: ControllerConfig) -> ControlOutput:
    """control_law for a real state: `control_law_floats` on its floats."""
    return control_law_floats(z_world.tolist(), ref, cfg, cfg.m_hat)


def control_law_floats(
    z: Sequence[float], ref: BarReference, cfg: ControllerConfig, m_hat: float
) -> ControlOutput:
    """control_law on Python floats (z: the 32 floats of eq. 1), with the feedforward's bar mass
    m_hat given (the flight scales cfg.m_hat on the ground without building another config):
    the flight's once-per-cycle call, where numpy's per-call overhead on 3-vectors was most of
    its cost. Remark 1's frame change applied to just the components the PID law reads, the law
    itself from _pid_terms, the feedforward eq. 11 on scalars (M.equilibrium_input is the
    reference). Equal to the array path to rounding (3x3 products summed in another order;
    tests/core/test_control_fast_path.py)."""
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    px, py, pz = ref.position
    # Remark 1: R_z(psi*)^T (x - p*) for positions, R_z(psi*)^T x for vectors
    n_y = -s * z[3] + c * z[4]
    w_z = z[17]
    params = cfg.params
    v1, v2 = params.vehicles
    g = params.g
    # eq. 11 with m = m_hat: vertical forces only (u* has no horizontal part)
    ff_z = (
        (v1.mass + m_hat * v2.d / (v2.d - v1.d)) * g,
        (v2.mass + m_hat * v1.d / (v1.d - v2.d)) * g,
    )
    u: list[float] = []
    flags = []
    for i, vp in enumerate(params.vehicles):
        mi, di, li = vp.mass, vp.d, vp.cable_length
        o = 6 + 3 * i  # p_i
        dx, dy, dz = z[o] - px, z[o + 1] - py, z[o + 2] - pz
        e = (c * dx + s * dy - di, -s * dx + c * dy, dz - li)
        o = 18 + 3 * i  # v_i
        v = (c * z[o] + s * z[o + 1], -s * z[o] + c * z[o + 1], z[o + 2])
        ux, uy, uz, fl = _pid_terms(
            e, v, n_y, w_z, z[30 + i], mi, di, li, cfg.gains[i], cfg.saturations, _sat_float
        )
        # back to the world frame: ff + R_z(psi*) u_local
        u += [c * ux - s * uy, s * ux + c * uy, ff_z[i] + uz]
        flags.append(fl)
    return ControlOutput(u_world=np.array(u), saturation=(flags[0], flags[1]))


def control_law_local(z_local: Array, cfg: ControllerConfig) -> Array:
    """u^cl at the canonical reference (origin, e1), as analysed in sections V-VI (no rotation)."""
    ff = feedforward(cfg.params, cfg.m_hat)
    u1, _ = pid_local(z_local, 0, cfg.params, cfg.gains[0], cfg.saturations)
    u2, _ = pid_local(z_local, 1, cfg.params, cfg.gains[1], cfg.saturations)
    return np.concatenate([ff[0:3] + u1, ff[3:6] + u2])


def xi_star(
    params: SystemParams, gains: tuple[VehicleGains, VehicleGains], m_hat: float
) -> tuple[float, float]:
    """Equilibrium integral errors, eq. 15 corrected (unsaturated law, eq. 13).

    u^cl(z*) = u* needs -m_i k_iz^i xi_i* = (m - m_hat) g d_j/(d_j - d_i), hence
        xi_1* = -g (m - m_hat) d2 / (k_iz^1 m1 (d2 - d1)),   xi_2* = -g (m - m_hat) d1 / (k_iz^2 m2 (d1 - d2)).
    The text drops the minus sign: a heavier-than-expected bar makes the vehicles sag, xi decreases
    (eq. 8) and the integral term must add thrust, so xi* < 0 when m > m_hat (d1 > 0 > d2).
    """
    g, m, d1, d2 = params.g, params.m, params.d1, params.d2
    x1 = -g * (m - m_hat) * d2 / (gains[0].ki_z * params.m1 * (d2 - d1))
    x2 = -g * (m - m_hat) * d1 / (gains[1].ki_z * params.m2 * (d1 - d2))
    return x1, x2


def bar_mass_from_xi(
    params: SystemParams,
    gains: tuple[VehicleGains, VehicleGains],
    m_hat: float,
    xi: tuple[float, float],
) -> tuple[float, float]:
    """Eq. 15 (corrected, see `xi_star`) turned around: the bar mass each vehicle's integral implies,
        m = m_hat - xi_i k_iz^i m_i (d_j - d_i) / (g d_j),
    meaningful once the integrators have settled with the bar airborne (xi_i = xi_i*)."""
    d = (params.d1, params.d2)
    out = []
    for i in (0, 1):
        di, dj = d[i], d[1 - i]
        out.append(
            m_hat - xi[i] * gains[i].ki_z * params.vehicles[i].mass * (dj - di) / (params.g * dj)
        )
    return out[0], out[1]


def xi_star_saturated(
    params: SystemParams, gains: tuple[VehicleGains, VehicleGains], m_hat: float, s_i: float | None
) -> tuple[float, float] | None:
    """xi* for the saturated integral of eq. 14: sigma(xi*, s) must equal the unsaturated xi* of eq. 15.

    Returns None when the integral saturation s is too small to compensate the mass error (then no
    equilibrium exists and the bar settles low: a configuration error the preflight check reports).
    """
    y = xi_star(params, gains, m_hat)
    if s_i is None:
        return y
    out = []
    for yi in y:
        if abs(yi) >= s_i:
            return None
        out.append(yi * s_i / math.sqrt(s_i * s_i - yi * yi))
    return out[0], out[1]


# -- Moving references: the tracking extension (docs/paper-corrections.md, "Moving references") --


@dataclass(frozen=True, slots=True)
class ReferenceRates:
    """Time derivatives of a moving bar reference (p*(t), psi*(t)), world frame z-up, SI.

    All zero (the default) is a constant reference: then `control_law` is exactly the paper's law
    of section IV. Not part of the paper: see `tracking_feedforward`.
    """

    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # p*' [m/s]
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)  # p*'' [m/s^2]
    yaw_rate: float = 0.0  # psi*' [rad/s]
    yaw_accel: float = 0.0  # psi*'' [rad/s^2]

    @property
    def is_zero(self) -> bool:
        return (
            not any(self.velocity)
            and not any(self.acceleration)
            and self.yaw_rate == 0.0
            and self.yaw_accel == 0.0
        )

    def vertical(self) -> ReferenceRates:
        """Only the vertical motion (p*' and p*'' along e3): no horizontal move, no turn."""
        return ReferenceRates((0.0, 0.0, self.velocity[2]), (0.0, 0.0, self.acceleration[2]))


ZERO_RATES = ReferenceRates()


def vehicle_reference_rates(
    params: SystemParams, ref: BarReference, rates: ReferenceRates
) -> tuple[tuple[NDArray[np.floating], NDArray[np.floating]], tuple[NDArray[np.floating], ...]]:
    """((v_1*, v_2*), (a_1*, a_2*)): the derivatives of p_i*(t) = p*(t) + R_z(psi*(t)) d_i e1 + l_i e3.

    With b_1 = R_z(psi*) e1 = n* and b_2 = R_z(psi*) e2 (b_1' = psi*' b_2, b_2' = -psi*' b_1):
        v_i* = p*' + d_i psi*' b_2,    a_i* = p*'' + d_i (psi*'' b_2 - psi*'^2 b_1).
    """
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    b1, b2 = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    v, a = np.asarray(rates.velocity, dtype=float), np.asarray(rates.acceleration, dtype=float)
    w, wd = rates.yaw_rate, rates.yaw_accel
    vs, acc = [], []
    for vp in params.vehicles:
        vs.append(v + vp.d * w * b2)
        acc.append(a + vp.d * (wd * b2 - w * w * b1))
    return (vs[0], vs[1]), (acc[0], acc[1])


def tracking_feedforward(
    params: SystemParams, ref: BarReference, rates: ReferenceRates, m_hat: float
) -> NDArray[np.floating]:
    """The forces (u_1, u_2) [N, world] that move the system along the reference, on top of eq. 11.

    Vehicle i accelerates with a_i* (its own m_i a_i*) and carries its share of the bar's: the
    cables must give the bar m a* and the torque J psi*'' e3, so (thin bar, cables vertical at the
    reference) their extra forces F_i satisfy F_1 + F_2 = m a* and d_1 F_1 + d_2 F_2 = J psi*'' b_2
    (b_2 = R_z(psi*) e2), whence
        F_i = (m a* d_j - J psi*'' b_2)/(d_j - d_i)   (j != i),
    the same split d_j/(d_j - d_i) as the bar's weight in eq. 11. The bar's mass and inertia are the
    expected ones: m_hat, and J scaled by m_hat/m (an unknown bar is an unknown rigid body).
    Zero for a constant reference. Vertical moves (take-off, landing) keep the cables vertical,
    so there the feedforward is exact; horizontal accelerations tilt the cables by ~|a*|/g, which
    the feedback takes up.
    """
    (_, acc) = vehicle_reference_rates(params, ref, rates)
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    b2 = np.array([-s, c, 0.0])
    a_bar = np.asarray(rates.acceleration, dtype=float)
    J_hat = params.J * (m_hat / params.m)
    out = np.empty(6)
    for i in (0, 1):
        di, dj = params.vehicles[i].d, params.vehicles[1 - i].d
        F = (m_hat * dj * a_bar - J_hat * rates.yaw_accel * b2) / (dj - di)
        out[3 * i : 3 * i + 3] = params.vehicles[i].mass * acc[i] + F
    return out


def control_law_tracking(
    z_world: Array, ref: BarReference, rates: ReferenceRates, cfg: ControllerConfig
) -> ControlOutput:
    """u^cl for a moving reference: the paper's law on the velocity errors, plus the feedforward.

    The derivative terms of eqs. 13/14 act on v_i - v_i*(t) and on e3.w - psi*'(t) instead of v_i
    and e3.w (the proportional and integral terms already act on p_i - p_i*(t)), and
    `tracking_feedforward` is added to eq. 11's u*|_{m = m_hat}. For zero rates this returns
    `control_law(z_world, ref, cfg)` itself (no arithmetic is added), so every statement about the
    paper's law -- the equilibrium of eq. 10, the linearization of section VI and the stability
    certificate -- holds unchanged for constant references.
    """
    if rates.is_zero:
        return control_law(z_world, ref, cfg)
    (v1s, v2s), _ = vehicle_reference_rates(cfg.params, ref, rates)
    z = np.array(z_world, copy=True)
    z[M.V1] = z[M.V1] - v1s
    z[M.V2] = z[M.V2] - v2s
    z[M.W.start + 2] = z[M.W.start + 2] - rates.yaw_rate
    out = control_law(z, ref, cfg)
    ff = tracking_feedforward(cfg.params, ref, rates, cfg.m_hat)
    return ControlOutput(u_world=out.u_world + ff, saturation=out.saturation)
