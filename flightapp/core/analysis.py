"""Stability analysis of sections V-VI: numeric linearization, closed-form blocks, thresholds, margin.

Numeric path (the judge): A = D Z^cl(z*) by complex step (eq. 16, xi* of eq. 15), restricted to the
tangent space of the constraint manifold (24 physical eigenvalues). The tangent space at n* = e1 splits
exactly into three coordinate subspaces (section VI, Remark 4):
    longitudinal (8): p_x, p1x, p2x, v_x, v1x, v2x, r1x, r2x
    lateral     (10): p_y, n_y (psi), p1y, p2y, v_y, w_z, v1y, v2y, r1y, r2y
    vertical     (6): null space of f'(z*) on p_z, n_z, p_iz, v_z, w_y, v_iz, r_iz, xi_i
and A in that basis is block diagonal; the off-diagonal size is reported as `coupling`.

Closed forms (d1 = -d2 only, Remark 5; corrected, see docs/paper-corrections.md), in terms of the base
gains (the per-vehicle means) and valid when the gains satisfy the relations of flightapp.core.gains:
    A_x = Gamma5(p, f, k), f = (f_p, k_r), k = (kp_x, kd_x), f_p = (T1/l1 + T2/l2)/m,
          p1 = -(u1 - u2)(u1/m1 - u2/m2) / (2 m f_p^2)  (u_i = T_i/l_i),  p2 = f_delta/f_p - p1
    A_delta = Gamma3(f, k), f_p = f_delta = (T1/(l1 m1) + T2/(l2 m2))/2
    A_y = Gamma5, f_p = g (l1 + l2)/(2 l1 l2), p1 = -m (l1 - l2) N / (2 J (l1 + l2)^2 m1 m2),
          p2 = f_delta/f_p - p1  (= m (d^2 (l1-l2)^2 m1 m2 + J (l1^2 m1 + l2^2 m2)) / (J (l1+l2)^2 m1 m2))
    A_psi = C5(a), a = (k_r (ft kp_y + c + K kp_psi), ft k_r kd_y + c + K k_r kd_psi,
                        k_r (kp_y + ft + f_delta), k_r kd_y + ft + f_delta, k_r)
          ft = g m d^2 (l1 + l2) / (2 J l1 l2), K = g m d^2 / J, c = -K g m (l1 - l2) N / (8 J l1^2 l2^2 m1 m2);
          a Gamma5 (with k = (kp_y, kd_y), f_p = ft, p1 = (c + K kp_psi)/ft^2) iff kp_psi = k_r kd_psi.
    A_z = C3(gamma_z (ki_z, kp_z, kd_z)),  A_theta = C3(gamma_theta (ki_z, kp_z, kd_z))  (eq. 35's gammas)
Routh (eqs. 17, 20 corrected): Gamma5 is Hurwitz iff p2 > 0, f_d kd > kp and kp > -f_p p1 (for kd > 0;
no max(0, .): a negative kp above -f_p p1 is still Hurwitz, the 0 only reflects positive gains);
Gamma3 iff kp > -f_p, f_d kd > kp (kd > 0); C3(a) iff a_i > 0 and a0 < a1 a2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.control import control_law_local, xi_star
from flightapp.core.gains import (
    DecouplingReport,
    check_decoupling,
    static_tensions,
)
from flightapp.core.linearize import complex_step_jacobian
from flightapp.core.params import BaseGains, ControllerConfig, SystemParams, VehicleGains

Asymmetry = Literal["good", "bad", "symmetric"]
FloatArray = NDArray[np.floating]

LONGITUDINAL_IDX = (0, 6, 9, 12, 18, 21, 24, 27)
LATERAL_IDX = (1, 4, 7, 10, 13, 17, 19, 22, 25, 28)
VERTICAL_IDX = (2, 5, 8, 11, 14, 16, 20, 23, 26, 29, 30, 31)
COUPLING_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class MotionEigenvalues:
    """The 24 physical eigenvalues split by motion (section VI): 8 + 10 + 6."""

    longitudinal: list[complex]
    lateral: list[complex]
    vertical: list[complex]
    coupled: (
        bool  # True if the split is not exact (then the lists are the diagonal blocks' spectra)
    )
    coupling: float  # |off-diagonal blocks| / |A| in the motion basis


@dataclass(frozen=True, slots=True)
class Blocks:
    """Eigenvalues of the closed-form blocks (eqs. 17-19 corrected); None where no closed form applies."""

    x: list[complex] | None = None
    delta: list[complex] | None = None
    y: list[complex] | None = None
    psi: list[complex] | None = None
    z: list[complex] | None = None
    theta: list[complex] | None = None


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Hurwitz thresholds of the closed-form blocks, on the base gains.

    kp_x_min: smallest base kp_x (other base gains fixed) with A_x Hurwitz: -f_p p1 (may be < 0).
    kp_y_min: smallest base kp_y (others fixed) with A_y and A_psi Hurwitz (None unless
              kp_psi = k_r kd_psi, when A_psi is a Gamma5).
    ki_z_max: largest base ki_z (kp_z, kd_z fixed) with A_z and A_theta Hurwitz.
    kr_min:   smallest k_r (base gains fixed, per-vehicle gains re-designed) with A_x, A_delta, A_y
              Hurwitz: max(kp_x/kd_x, kp_y/kd_y). (A_psi may add its own bound; numeric result rules.)
    kd_x_min: smallest base kd_x with A_x, A_delta Hurwitz: kp_x/k_r (eq. 20 corrected, f_d = k_r).
    kd_y_min: smallest base kd_y with A_y, A_psi Hurwitz: kp_y/k_r (None unless A_psi is a Gamma5).
    kd_z_min: smallest base kd_z with A_z, A_theta Hurwitz: ki_z/(min(gamma_z, gamma_theta) kp_z)
              (eq. 17; None unless kp_z > 0 and d1 = -d2).
    kd_psi_min: smallest base kd_psi with A_psi Hurwitz: no closed form (A_psi a general C5 once
              kp_psi != k_r kd_psi), always None here.
    flightapp.core.thresholds fills the same fields numerically (bisection on the 24 eigenvalues).
    """

    kp_x_min: float | None = None
    kp_y_min: float | None = None
    ki_z_max: float | None = None
    kr_min: float | None = None
    kd_x_min: float | None = None
    kd_y_min: float | None = None
    kd_z_min: float | None = None
    kd_psi_min: float | None = None

    def as_pairs(self) -> list[tuple[str, float | None]]:
        return [(name, getattr(self, name)) for name in self.__slots__]


@dataclass(frozen=True, slots=True)
class Condition:
    """One Hurwitz condition of section VI: value vs limit (margin > 0 when satisfied)."""

    name: str
    value: float
    limit: float
    satisfied: bool
    margin: float
    text: str


@dataclass(frozen=True, slots=True)
class StabilityReport:
    stable: bool  # all 24 physical eigenvalues have Re < -required_margin
    eigenvalues: list[complex]
    eigenvalues_by_motion: MotionEigenvalues
    blocks: Blocks
    thresholds: Thresholds
    conditions: list[Condition]
    margin: float  # largest real part of the 24 physical eigenvalues [1/s]
    asymmetry: Asymmetry
    xi_star: tuple[float, float]
    decoupling: DecouplingReport
    notes: list[str] = field(default_factory=list)


# --- Section V: controllable forms ----------------------------------------------------------------


def companion_eigenvalues(a: list[float]) -> list[complex]:
    """Eigenvalues of C_n(a): roots of s^n + a_{n-1} s^{n-1} + ... + a_0."""
    return [complex(r) for r in np.roots([1.0, *reversed(a)])]


def gamma3_coefficients(fp: float, fd: float, kp: float, kd: float) -> list[float]:
    """Eq. 18: Gamma3(f, k) = C3((f_d (k_p + f_p), f_d k_d + f_p, f_d))."""
    return [fd * (kp + fp), fd * kd + fp, fd]


def gamma5_coefficients(
    p1: float, p2: float, fp: float, fd: float, kp: float, kd: float
) -> list[float]:
    """Eq. 19: Gamma5(p, f, k) = C5(b1 + b2)."""
    s = fp * (1.0 + p1 + p2)
    return [fd * fp * (kp + fp * p1), fp * (fd * kd + fp * p1), fd * kp + fd * s, fd * kd + s, fd]


def c3_hurwitz(a: list[float]) -> bool:
    """Eq. 17."""
    return a[0] > 0 and a[1] > 0 and a[2] > 0 and a[0] < a[1] * a[2]


# --- Section VI: closed-form constants -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LinearConstants:
    """Physical constants of the closed-form blocks (see the module docstring)."""

    fp_x: float
    p1_x: float
    p2_x: float
    f_delta: float
    fp_y: float | None
    p1_y: float | None
    p2_y: float | None
    ft_psi: float | None
    K_psi: float | None
    c_psi: float | None
    gamma_z: float | None
    gamma_theta: float | None


def linear_constants(params: SystemParams) -> LinearConstants:
    m, J, g = params.m, params.J, params.g
    m1, m2, l1, l2 = params.m1, params.m2, params.l1, params.l2
    T1, T2 = static_tensions(params)
    u1, u2 = T1 / l1, T2 / l2
    fp_x = (u1 + u2) / m
    f_delta = 0.5 * (T1 / (l1 * m1) + T2 / (l2 * m2))
    p1_x = -(u1 - u2) * (u1 / m1 - u2 / m2) / (2 * m * fp_x * fp_x)
    p2_x = f_delta / fp_x - p1_x
    if not params.symmetric_attachment:
        return LinearConstants(fp_x, p1_x, p2_x, f_delta, *([None] * 8))
    d = params.d1
    N = J * (l1 * m1 - l2 * m2) + 2 * d * d * (l1 - l2) * m1 * m2
    fp_y = g * (l1 + l2) / (2 * l1 * l2)
    p1_y = -m * (l1 - l2) * N / (2 * J * (l1 + l2) ** 2 * m1 * m2)
    p2_y = f_delta / fp_y - p1_y
    ft = g * m * d * d * (l1 + l2) / (2 * J * l1 * l2)
    K = g * m * d * d / J
    c = -K * g * m * (l1 - l2) * N / (8 * J * l1 * l1 * l2 * l2 * m1 * m2)
    D = 4 * d * d * m1 * m2 + J * (m1 + m2)
    det = J * (m + m1 + m2) + d * d * (4 * m1 * m2 + (m1 + m2) * m)
    gz = 4 * m1 * m2 * (J + 2 * d * d * m1) * (J + 2 * d * d * m2) / (D * det)
    gt = 4 * d * d * m1 * m2 / D
    return LinearConstants(fp_x, p1_x, p2_x, f_delta, fp_y, p1_y, p2_y, ft, K, c, gz, gt)


def _v(x: float | None) -> float:
    if x is None:
        raise ValueError("closed form needs d1 = -d2 (Remark 5)")
    return x


def psi_coefficients(lc: LinearConstants, b: BaseGains) -> list[float]:
    """C5 coefficients of A_psi (lateral angular block), see the module docstring."""
    ft, K, c, kr = _v(lc.ft_psi), _v(lc.K_psi), _v(lc.c_psi), b.k_r
    h = ft + lc.f_delta
    return [
        kr * (ft * b.kp_y + c + K * b.kp_psi),
        ft * kr * b.kd_y + c + K * kr * b.kd_psi,
        kr * (b.kp_y + h),
        kr * b.kd_y + h,
        kr,
    ]


def block_coefficients(params: SystemParams, b: BaseGains) -> dict[str, list[float] | None]:
    """Controllable-form coefficients of the six blocks (None where no closed form applies)."""
    lc = linear_constants(params)
    kr = b.k_r
    out: dict[str, list[float] | None] = {
        "x": gamma5_coefficients(lc.p1_x, lc.p2_x, lc.fp_x, kr, b.kp_x, b.kd_x),
        "delta": gamma3_coefficients(lc.f_delta, kr, b.kp_x, b.kd_x),
        "y": None,
        "psi": None,
        "z": None,
        "theta": None,
    }
    if params.symmetric_attachment:
        out["y"] = gamma5_coefficients(_v(lc.p1_y), _v(lc.p2_y), _v(lc.fp_y), kr, b.kp_y, b.kd_y)
        out["psi"] = psi_coefficients(lc, b)
        gz, gt = _v(lc.gamma_z), _v(lc.gamma_theta)
        out["z"] = [gz * b.ki_z, gz * b.kp_z, gz * b.kd_z]
        out["theta"] = [gt * b.ki_z, gt * b.kp_z, gt * b.kd_z]
    return out


def _cond(name: str, value: float, limit: float, greater: bool, text: str) -> Condition:
    margin = value - limit if greater else limit - value
    return Condition(name, value, limit, margin > 0, margin, text)


def conditions_and_thresholds(
    params: SystemParams, b: BaseGains
) -> tuple[list[Condition], Thresholds]:
    """Hurwitz conditions of each closed-form block (eqs. 17, 20 corrected) and the thresholds."""
    lc = linear_constants(params)
    kr = b.k_r
    conds = [
        _cond("x.kp", b.kp_x, -lc.fp_x * lc.p1_x, True, "A_x: kp_x > -f_p p1"),
        _cond("x.kr", kr, b.kp_x / b.kd_x, True, "A_x, A_delta: k_r > kp_x/kd_x"),
        _cond("x.p2", lc.p2_x, 0.0, True, "A_x: p2 > 0 (physical)"),
        _cond("delta.kp", b.kp_x, -lc.f_delta, True, "A_delta: kp_x > -f_delta"),
    ]
    kp_x_min = -lc.fp_x * lc.p1_x
    kp_y_min: float | None = None
    ki_z_max: float | None = None
    kr_min = b.kp_x / b.kd_x
    kd_x_min = b.kp_x / kr
    kd_y_min: float | None = None
    kd_z_min: float | None = None
    if params.symmetric_attachment:
        fp_y, p1_y, p2_y = _v(lc.fp_y), _v(lc.p1_y), _v(lc.p2_y)
        gamma_z, gamma_theta = _v(lc.gamma_z), _v(lc.gamma_theta)
        conds += [
            _cond("y.kp", b.kp_y, -fp_y * p1_y, True, "A_y: kp_y > -f_p p1"),
            _cond("y.kr", kr, b.kp_y / b.kd_y, True, "A_y: k_r > kp_y/kd_y"),
            _cond("y.p2", p2_y, 0.0, True, "A_y: p2 > 0 (physical)"),
        ]
        kr_min = max(kr_min, b.kp_y / b.kd_y)
        psi_gamma5 = math.isclose(b.kp_psi, kr * b.kd_psi, rel_tol=1e-9, abs_tol=1e-12)
        if psi_gamma5:
            ft, K, c = _v(lc.ft_psi), _v(lc.K_psi), _v(lc.c_psi)
            psi_kp = -(c + K * b.kp_psi) / ft
            conds += [
                _cond("psi.kp", b.kp_y, psi_kp, True, "A_psi: kp_y > -(c + K kp_psi)/f~_p"),
                _cond(
                    "psi.kp_psi",
                    b.kp_psi,
                    (ft * lc.f_delta - c) / K,
                    False,
                    "A_psi: p~2 > 0 <=> kp_psi < (f~_p f_delta - c)/K",
                ),
            ]
            kp_y_min = max(-fp_y * p1_y, psi_kp)
            kd_y_min = b.kp_y / kr
        else:
            a = psi_coefficients(lc, b)
            h = _hurwitz_minors(a)
            conds.append(
                _cond(
                    "psi.routh",
                    min(h),
                    0.0,
                    True,
                    "A_psi (C5): all coefficients and Hurwitz minors > 0 (min shown)",
                )
            )
        gmin = min(gamma_z, gamma_theta)
        conds += [
            _cond(
                "z.ki", b.ki_z, gamma_z * b.kp_z * b.kd_z, False, "A_z: ki_z < gamma_z kp_z kd_z"
            ),
            _cond(
                "theta.ki",
                b.ki_z,
                gamma_theta * b.kp_z * b.kd_z,
                False,
                "A_theta: ki_z < gamma_theta kp_z kd_z",
            ),
        ]
        ki_z_max = gmin * b.kp_z * b.kd_z
        if b.kp_z > 0:
            kd_z_min = b.ki_z / (gmin * b.kp_z)
    return conds, Thresholds(kp_x_min, kp_y_min, ki_z_max, kr_min, kd_x_min, kd_y_min, kd_z_min)


def _hurwitz_minors(a: list[float]) -> list[float]:
    """Leading principal minors of the Hurwitz matrix of s^n + a_{n-1} s^{n-1} + ... + a_0 (all > 0
    iff Hurwitz, Routh-Hurwitz)."""
    n = len(a)
    c = [1.0, *reversed(a)]  # c_0 s^n + c_1 s^{n-1} + ... + c_n
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            k = 2 * j - i + 1
            if 0 <= k <= n:
                H[i, j] = c[k]
    return [float(np.linalg.det(H[:k, :k])) for k in range(1, n + 1)]


def asymmetry_verdict(params: SystemParams) -> Asymmetry:
    """Remark 7, exact: 'bad' iff a p1 term is < 0 (then kp > -f_p p1 > 0 is needed).

    Longitudinal: sign p1_x = -sign((u1 - u2)(u1/m1 - u2/m2)), u_i = T_i/l_i; for d1 = -d2 this is
    sign((l2 - l1)(l1 m1 - l2 m2)). Lateral (d1 = -d2): sign p1_y = -sign((l1 - l2) N),
    N = J (l1 m1 - l2 m2) + 2 d^2 (l1 - l2) m1 m2.
    """
    lc = linear_constants(params)
    p1s = [lc.p1_x] + ([lc.p1_y] if lc.p1_y is not None else [])
    scale = max(1.0, params.m / min(params.m1, params.m2))
    if all(abs(p) <= 1e-12 * scale for p in p1s):
        return "symmetric"
    return "bad" if any(p < -1e-12 * scale for p in p1s) else "good"


# --- Numeric path ----------------------------------------------------------------------------------


def closed_loop_jacobian(
    params: SystemParams, gains: tuple[VehicleGains, VehicleGains], m_hat: float
) -> tuple[FloatArray, FloatArray]:
    """A = D Z^cl(z*) (eq. 16) by complex step, and f'(z*); z* with xi* of eq. 15."""
    xs = xi_star(params, gains, m_hat)
    z0 = M.equilibrium_state(params, xs)
    cfg = ControllerConfig(params=params, gains=gains, m_hat=m_hat)
    att = M.AttitudeLoop(gains[0].k_r, gains[1].k_r)

    def zcl(z: NDArray[np.complexfloating]) -> NDArray[np.complexfloating]:
        return M.vector_field(z, control_law_local(z, cfg), params, att)

    A = complex_step_jacobian(zcl, z0)
    return A, M.constraints_jacobian(z0, params)


def motion_basis(F: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Orthonormal bases (columns) of the tangent space's longitudinal, lateral, vertical parts."""
    eye = np.eye(M.STATE_DIM)
    Bx = eye[:, list(LONGITUDINAL_IDX)]
    By = eye[:, list(LATERAL_IDX)]
    Fz = F[:, list(VERTICAL_IDX)]
    _, s, vt = np.linalg.svd(Fz)
    rank = int(np.sum(s > 1e-10 * s[0]))
    Bz = np.zeros((M.STATE_DIM, len(VERTICAL_IDX) - rank))
    Bz[list(VERTICAL_IDX), :] = vt[rank:].T
    return Bx, By, Bz


def split_by_motion(A: FloatArray, F: FloatArray) -> tuple[list[complex], MotionEigenvalues]:
    """The 24 physical eigenvalues and their split by motion (exactness measured, not assumed)."""
    Bx, By, Bz = motion_basis(F)
    B = np.hstack([Bx, By, Bz])
    # The bases must lie in the tangent space and span it (24 = 8 + 10 + 6).
    tangent_err = float(np.abs(F @ B).max()) / max(1.0, float(np.abs(F).max()))
    Ar = B.T @ A @ B
    n1, n2 = Bx.shape[1], Bx.shape[1] + By.shape[1]
    mask = np.ones_like(Ar, dtype=bool)
    for a0, a1 in ((0, n1), (n1, n2), (n2, Ar.shape[0])):
        mask[a0:a1, a0:a1] = False
    coupling = float(np.linalg.norm(Ar[mask])) / max(float(np.linalg.norm(Ar)), 1e-300)
    coupled = coupling > COUPLING_TOL or tangent_err > 1e-9 or B.shape[1] != 24

    def ev(X: FloatArray) -> list[complex]:
        return [complex(e) for e in np.linalg.eigvals(X)]

    me = MotionEigenvalues(
        longitudinal=ev(Ar[:n1, :n1]),
        lateral=ev(Ar[n1:n2, n1:n2]),
        vertical=ev(Ar[n2:, n2:]),
        coupled=coupled,
        coupling=coupling,
    )
    return ev(Ar), me


def analyze(
    params: SystemParams,
    gains: tuple[VehicleGains, VehicleGains],
    m_hat: float,
    base: BaseGains | None = None,
    required_margin: float = 0.0,
) -> StabilityReport:
    """Stability report of the equilibrium z* of the closed loop (sections V-VI).

    base: the base gains the closed forms use; default the per-vehicle means (what the relations
    leave free). The numeric eigenvalues decide `stable`; the closed forms explain them and match
    them only when the gains satisfy the relations (see `decoupling`).
    """
    A, F = closed_loop_jacobian(params, gains, m_hat)
    eig, by_motion = split_by_motion(A, F)
    margin = max(e.real for e in eig)
    dec = check_decoupling(params, gains)
    b = base if base is not None else dec.base
    notes: list[str] = []
    if by_motion.coupled:
        notes.append(f"motion split not exact (coupling {by_motion.coupling:.2e}): motions coupled")
    coeffs = block_coefficients(params, b)
    blocks = Blocks(
        **{k: (None if v is None else companion_eigenvalues(v)) for k, v in coeffs.items()}
    )
    conds, thr = conditions_and_thresholds(params, b)
    if not params.symmetric_attachment:
        notes.append(
            "d1 != -d2: lateral and vertical closed forms unavailable (Remark 5); the "
            "numeric eigenvalues stand alone"
        )
    if not dec.satisfied:
        notes.append(
            f"gains miss the decoupling relations (max relative residual "
            f"{dec.max_residual:.2e}): closed-form blocks do not describe this system; "
            "the numeric eigenvalues stand alone"
        )
    elif thr.kp_y_min is None and params.symmetric_attachment:
        notes.append("kp_psi != k_r kd_psi: A_psi is a general C5 (not Gamma5), kp_y_min not given")
    return StabilityReport(
        stable=margin < -required_margin,
        eigenvalues=eig,
        eigenvalues_by_motion=by_motion,
        blocks=blocks,
        thresholds=thr,
        conditions=conds,
        margin=margin,
        asymmetry=asymmetry_verdict(params),
        xi_star=xi_star(params, gains, m_hat),
        decoupling=dec,
        notes=notes,
    )
