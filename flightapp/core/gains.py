"""Gain design of section VI (eqs. 30, 33, 35, corrected) and a checker for user-given gains.

The relations make F_x = 0, F_y = 0, F_z = 0 in eqs. 29, 32, 34, so that the longitudinal, lateral and
vertical blocks of the linearization become block triangular (x before delta, y before psi, z before
theta). They were derived with sympy on the reduced linear blocks (Krylov rows e^T A^k of eq. 27) and are
verified numerically in tests/core/test_analysis.py; see docs/paper-corrections.md.

Notation: base gain k, per-vehicle gains k^1 (vehicle index 0) and k^2 (index 1).
  Longitudinal (eq. 30, correct as printed; here for any d1, d2, with the static tensions T_i):
      delta_x = (T1/(l1 m1) - T2/(l2 m2)) / 2,  kp_x^{1,2} = kp_x -/+ delta_x,  kd_x^{1,2} = kd_x -/+ delta_x/k_r
  Lateral (eq. 33 corrected, d1 = -d2 = d):
      N       = J (l1 m1 - l2 m2) + 2 d^2 (l1 - l2) m1 m2
      delta_y = g m N / (4 J l1 l2 m1 m2)                  (as printed)
      kp_y^{1,2} = kp_y +/- delta_y,  kd_y^{1,2} = kd_y +/- delta_y/k_r          (printed sign: -/+)
      delta_psi   = ((l1 - l2) kp_y - (l1 + l2) delta_y) / (2 l1 l2)               (as printed)
      delta_psi_d = ((l1 - l2) kd_y - (l1 + l2) delta_y/k_r) / (2 l1 l2)           (printed: delta_psi/k_r)
      kp_psi^{1,2} = kp_psi +/- delta_psi,  kd_psi^{1,2} = kd_psi +/- delta_psi_d   (printed sign: -/+)
  Vertical (eq. 35, correct as printed; the ratio line before it is inverted):
      kappa_1 = 2 (J + 2 d^2 m1) m2 / D,  kappa_2 = 2 (J + 2 d^2 m2) m1 / D,  D = 4 d^2 m1 m2 + J (m1 + m2)
      k_h,z^i = kappa_i k_h,z  (h = p, d, i);  (kappa_1 + kappa_2)/2 = 1
  And k_r^1 = k_r^2 = k_r (both F_x and F_y need it).
"""

from __future__ import annotations

from dataclasses import dataclass

from flightapp.core.params import BaseGains, SystemParams, VehicleGains

# Relative tolerance under which a relation counts as satisfied.
RELATION_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class RelationCheck:
    """One decoupling relation: required vs given value of a per-vehicle gain."""

    name: str  # e.g. "kp_x^1" (vehicle 1 = index 0, as in the paper)
    required: float
    given: float
    residual: float  # given - required
    text: str = ""


@dataclass(frozen=True, slots=True)
class DecouplingReport:
    """Whether per-vehicle gains satisfy the corrected relations of eqs. 30, 33, 35.

    The required values are those of design_gains(params, base) with base = the per-vehicle means
    (which is what the relations leave free), so each residual says by how much that gain misses.
    """

    relations: tuple[RelationCheck, ...]
    satisfied: bool
    max_residual: float  # max |residual| / max(1, |required|)
    applicable: bool  # False when d1 != -d2 (Remark 5): lateral/vertical relations not available
    base: BaseGains
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Asymmetries:
    """The gain offsets of the design (see module docstring); kappa are the vertical ratios."""

    delta_x: float
    delta_y: float
    delta_psi: float
    delta_psi_d: float
    kappa: tuple[float, float]


def static_tensions(params: SystemParams) -> tuple[float, float]:
    """T_i* = m g d_j / (d_j - d_i) (the bar's weight split by the torque balance)."""
    m, g, d1, d2 = params.m, params.g, params.d1, params.d2
    return m * g * d2 / (d2 - d1), m * g * d1 / (d1 - d2)


def asymmetries(params: SystemParams, base: BaseGains) -> Asymmetries:
    """Offsets of eqs. 30, 33, 35 (corrected) for the given base gains.

    Lateral and vertical offsets use d = d1 (they assume d1 = -d2, Remark 5).
    """
    m, J, g = params.m, params.J, params.g
    m1, m2, l1, l2 = params.m1, params.m2, params.l1, params.l2
    d = params.d1
    T1, T2 = static_tensions(params)
    kr = base.k_r
    delta_x = 0.5 * (T1 / (l1 * m1) - T2 / (l2 * m2))
    N = J * (l1 * m1 - l2 * m2) + 2 * d * d * (l1 - l2) * m1 * m2
    delta_y = g * m * N / (4 * J * l1 * l2 * m1 * m2)
    delta_psi = ((l1 - l2) * base.kp_y - (l1 + l2) * delta_y) / (2 * l1 * l2)
    delta_psi_d = ((l1 - l2) * base.kd_y - (l1 + l2) * delta_y / kr) / (2 * l1 * l2)
    D = 4 * d * d * m1 * m2 + J * (m1 + m2)
    kappa = (2 * (J + 2 * d * d * m1) * m2 / D, 2 * (J + 2 * d * d * m2) * m1 / D)
    return Asymmetries(delta_x, delta_y, delta_psi, delta_psi_d, kappa)


def design_gains(params: SystemParams, base: BaseGains) -> tuple[VehicleGains, VehicleGains]:
    """Per-vehicle gains from base gains: eqs. 30, 33, 35 as corrected (module docstring).

    The result makes F_x = F_y = F_z = 0 (eqs. 29, 32, 34) when d1 = -d2. For d1 != -d2 only the
    longitudinal relation is exact; the lateral and vertical offsets are then evaluated with d = d1 and
    do not decouple (Remark 5): rely on the numeric analysis.
    """
    a = asymmetries(params, base)
    out = []
    for i, s in enumerate((-1.0, 1.0)):  # s = (-1)^i of the paper (i = 1, 2)
        out.append(
            VehicleGains(
                k_r=base.k_r,
                kp_x=base.kp_x + s * a.delta_x,
                kd_x=base.kd_x + s * a.delta_x / base.k_r,
                kp_y=base.kp_y - s * a.delta_y,
                kd_y=base.kd_y - s * a.delta_y / base.k_r,
                kp_psi=base.kp_psi - s * a.delta_psi,
                kd_psi=base.kd_psi - s * a.delta_psi_d,
                kp_z=a.kappa[i] * base.kp_z,
                kd_z=a.kappa[i] * base.kd_z,
                ki_z=a.kappa[i] * base.ki_z,
            )
        )
    return out[0], out[1]


def base_from_vehicle_gains(gains: tuple[VehicleGains, VehicleGains]) -> BaseGains:
    """The base gains the relations leave free: the means of the two vehicles' gains.

    (All offsets are antisymmetric, and (kappa_1 + kappa_2)/2 = 1 for the vertical ratios.)
    """
    g1, g2 = gains
    return BaseGains(
        **{name: 0.5 * (getattr(g1, name) + getattr(g2, name)) for name in BaseGains.__slots__}
    )


def check_decoupling(
    params: SystemParams, gains: tuple[VehicleGains, VehicleGains]
) -> DecouplingReport:
    """Check user-given per-vehicle gains against the corrected relations (eqs. 30, 33, 35).

    Per gain and vehicle: required value (design_gains at the mean base gains), given value, residual.
    """
    base = base_from_vehicle_gains(gains)
    req = design_gains(params, base)
    applicable = params.symmetric_attachment
    names = ["k_r", "kp_x", "kd_x"]
    if applicable:
        names += ["kp_y", "kd_y", "kp_psi", "kd_psi", "kp_z", "kd_z", "ki_z"]
    rels = []
    worst = 0.0
    for name in names:
        for i in (0, 1):
            r, gv = float(getattr(req[i], name)), float(getattr(gains[i], name))
            res = gv - r
            worst = max(worst, abs(res) / max(1.0, abs(r)))
            rels.append(RelationCheck(f"{name}^{i + 1}", r, gv, res))
    notes: tuple[str, ...] = ()
    if not applicable:
        notes = (
            "d1 != -d2: only the longitudinal relation (eq. 30) and k_r^1 = k_r^2 are checked; the "
            "lateral/vertical relations are known only for d1 = -d2 (Remark 5).",
        )
    return DecouplingReport(
        relations=tuple(rels),
        satisfied=worst <= RELATION_TOL,
        max_residual=worst,
        applicable=applicable,
        base=base,
        notes=notes,
    )


# Recommended base gains for the paper's experiment (section VII), k_r = 6 1/s attitude loop,
# kp_psi = k_r kd_psi so that A_psi is a Gamma5. Measured margin (largest Re of the 24): -0.185 1/s
# with m_hat = 0 (tests/core/test_analysis.py::test_recommended_paper_gains).
PAPER_RECOMMENDED_BASE = BaseGains(
    k_r=6.0,
    kp_x=1.2,
    kd_x=1.6,
    kp_y=1.6,
    kd_y=2.0,
    kp_psi=0.6,
    kd_psi=0.1,
    kp_z=2.0,
    kd_z=2.5,
    ki_z=0.5,
)
