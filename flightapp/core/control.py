"""The control law of section IV: PID of eq. 13 (corrected), saturated form of eq. 14, feedforward of
eq. 11 with the expected bar mass m_hat, equilibrium integral errors of eq. 15 (corrected), and Remark 1
(any bar position and heading, by moving and rotating the frame).

Pure functions of (state, reference, gains). World frame z-up, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    """p_i* in the world: above the bar's attachment points at the desired pose (eq. 10 + Remark 1)."""
    R = rot_z(ref.yaw)
    p_star = np.asarray(ref.position, dtype=float)
    out = []
    for vp in params.vehicles:
        out.append(p_star + R @ (vp.d * M.E1) + vp.cable_length * M.E3)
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
    g = gains
    ux = -mi * (g.kp_x * sat(e[0], sats.p_x) + g.kd_x * sat(v[0], sats.d_x))
    uy = -mi * (g.kp_y * sat(e[1], sats.p_y) + g.kd_y * sat(v[1], sats.d_y)) - mi * di * li * (
        g.kp_psi * n[1] + g.kd_psi * sat(w[2], sats.omega_y)
    )
    uz = -mi * (
        g.kp_z * sat(e[2], sats.p_z) + g.kd_z * sat(v[2], sats.d_z) + g.ki_z * sat(xi, sats.i_z)
    )
    flags = SaturationFlags(
        x=_beyond(e[0], sats.p_x) or _beyond(v[0], sats.d_x),
        y=_beyond(e[1], sats.p_y) or _beyond(v[1], sats.d_y) or _beyond(w[2], sats.omega_y),
        z=_beyond(e[2], sats.p_z) or _beyond(v[2], sats.d_z),
        integral=_beyond(xi, sats.i_z),
    )
    return np.array([ux, uy, uz]), flags


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """u^cl for both vehicles, world frame z-up [N], with the saturation flags of each."""

    u_world: NDArray[np.floating]  # shape (6,): (u1, u2)
    saturation: tuple[SaturationFlags, SaturationFlags]

    def u(self, i: int) -> NDArray[np.floating]:
        return self.u_world[3 * i : 3 * i + 3]


def control_law(z_world: Array, ref: BarReference, cfg: ControllerConfig) -> ControlOutput:
    """u^cl(z) = u*|_{m=m_hat} + (u_1^pid(z), u_2^pid(z)) (section IV), for any reference (Remark 1)."""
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
