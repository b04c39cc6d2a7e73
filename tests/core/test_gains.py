"""Gain design (eqs. 30, 33, 35 corrected): the relations make F_x = F_y = F_z = 0 on the numeric
linearization; the printed forms do not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightapp.core import analysis as AN
from flightapp.core.gains import asymmetries, check_decoupling, design_gains
from flightapp.core.params import BaseGains, SystemParams, VehicleGains
from tests.conftest import paper_system, random_system

BASE = BaseGains(k_r=6.0, kp_x=1.2, kd_x=1.6, kp_y=1.1, kd_y=1.5, kp_psi=1.0, kd_psi=0.4,
                 kp_z=2.0, kd_z=2.5, ki_z=0.6)


def krylov_coupling(Ab: np.ndarray, main: np.ndarray, sub: np.ndarray) -> float:
    """|F| / |A| of eqs. 29/32/34: rows e^T A^k (eq. 27), P A P^-1, the main chain's last row on the
    sub chain's coordinates."""
    n_main = 5 if Ab.shape[0] - 3 >= 5 else 3
    n_sub = Ab.shape[0] - n_main
    rows = []
    for e, n in ((main, n_main), (sub, n_sub)):
        r = e.copy()
        for _ in range(n):
            rows.append(r)
            r = r @ Ab
    P = np.array(rows)
    Abar = P @ Ab @ np.linalg.inv(P)
    return float(np.abs(Abar[n_main - 1, n_main:]).max() / np.abs(Abar).max())


def motion_blocks(params: SystemParams, gains: tuple[VehicleGains, VehicleGains]) -> dict[str, float]:
    """F_x, F_y, F_z (relative size) computed on the numeric closed-loop Jacobian."""
    A, F = AN.closed_loop_jacobian(params, gains, params.m)
    Bx, By, Bz = AN.motion_basis(F)
    Ax, Ay, Az = (B.T @ A @ B for B in (Bx, By, Bz))
    ex = np.eye(8)[0]
    edelta = np.eye(8)[1] - np.eye(8)[2]  # p1x - p2x
    ey, epsi = np.eye(10)[0], np.eye(10)[1]
    d1, d2 = params.d1, params.d2
    nu_z = np.zeros(32)
    nu_z[30], nu_z[31] = d2 / (d2 - d1), -d1 / (d2 - d1)
    nu_t = np.zeros(32)
    nu_t[30], nu_t[31] = 1 / (d2 - d1), -1 / (d2 - d1)
    return {
        "x": krylov_coupling(Ax, ex, edelta),
        "y": krylov_coupling(Ay, ey, epsi),
        "z": krylov_coupling(Az, nu_z @ Bz, nu_t @ Bz),
    }


@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_designed_gains_decouple_every_motion(seed: int | None) -> None:
    params = paper_system() if seed is None else random_system(np.random.default_rng(seed))
    F = motion_blocks(params, design_gains(params, BASE))
    assert max(F.values()) < 1e-10, F


def _printed_eq33(params: SystemParams, base: BaseGains) -> tuple[VehicleGains, VehicleGains]:
    """Eq. 33 as printed: (-1)^i signs on delta_y, delta_psi and kd_psi offset delta_psi/k_r."""
    a = asymmetries(params, base)
    g = design_gains(params, base)
    out = []
    for i, s in enumerate((-1.0, 1.0)):
        out.append(replace(g[i], kp_y=base.kp_y + s * a.delta_y, kd_y=base.kd_y + s * a.delta_y / base.k_r,
                           kp_psi=base.kp_psi + s * a.delta_psi,
                           kd_psi=base.kd_psi + s * a.delta_psi / base.k_r))
    return out[0], out[1]


def test_printed_eq33_does_not_decouple_the_lateral_motion() -> None:
    params = paper_system()
    F = motion_blocks(params, _printed_eq33(params, BASE))
    assert F["y"] > 1e-3
    assert F["x"] < 1e-10  # eq. 30 is right


def test_printed_yaw_derivative_offset_only_works_at_kr_equal_kpy_over_kdy() -> None:
    params = paper_system()
    a = asymmetries(params, BASE)
    g = design_gains(params, BASE)
    wrong = tuple(replace(g[i], kd_psi=BASE.kd_psi + (a.delta_psi if i == 0 else -a.delta_psi) / BASE.k_r)
                  for i in (0, 1))
    assert motion_blocks(params, wrong)["y"] > 1e-4  # type: ignore[arg-type]
    # At k_r = kp_y/kd_y, delta_psi_d = delta_psi/k_r: the printed form is right only there.
    b = replace(BASE, k_r=BASE.kp_y / BASE.kd_y)
    a2 = asymmetries(params, b)
    assert a2.delta_psi_d == pytest.approx(a2.delta_psi / b.k_r, rel=1e-12)


def test_printed_ratio_before_eq35_does_not_decouple_the_vertical_motion() -> None:
    params = paper_system()
    g = design_gains(params, BASE)
    m1, m2, J, d = params.m1, params.m2, params.J, params.d1
    printed = m1 * (J + 2 * d * d * m2) / (m2 * (J + 2 * d * d * m1))  # k^1/k^2 as printed
    k2 = g[1]
    wrong = (replace(g[0], kp_z=printed * k2.kp_z, kd_z=printed * k2.kd_z, ki_z=printed * k2.ki_z), k2)
    assert motion_blocks(params, wrong)["z"] > 1e-3
    assert g[0].kp_z / g[1].kp_z == pytest.approx(1 / printed, rel=1e-12)  # eq. 35 is the inverse


def test_vertical_ratios_average_to_one_and_kr_equal() -> None:
    rng = np.random.default_rng(7)
    for _ in range(5):
        params = random_system(rng)
        g = design_gains(params, BASE)
        assert (g[0].kp_z + g[1].kp_z) / 2 == pytest.approx(BASE.kp_z, rel=1e-12)
        assert g[0].k_r == g[1].k_r == BASE.k_r


def test_check_decoupling_reports_residuals() -> None:
    params = paper_system()
    g = design_gains(params, BASE)
    ok = check_decoupling(params, g)
    assert ok.satisfied
    assert ok.max_residual < 1e-12
    assert ok.base.kp_y == pytest.approx(BASE.kp_y, rel=1e-12)
    # Perturb vehicle 1's kp_y by +0.1 and vehicle 2's by -0.1 (mean unchanged): residual +/-0.1.
    bad = (replace(g[0], kp_y=g[0].kp_y + 0.1), replace(g[1], kp_y=g[1].kp_y - 0.1))
    rep = check_decoupling(params, bad)
    assert not rep.satisfied
    r = {x.name: x for x in rep.relations}
    assert r["kp_y^1"].residual == pytest.approx(0.1, rel=1e-9)
    assert r["kp_y^2"].residual == pytest.approx(-0.1, rel=1e-9)
    assert r["kp_x^1"].residual == pytest.approx(0.0, abs=1e-12)


def test_identical_gains_on_an_asymmetric_system_miss_the_relations() -> None:
    params = paper_system()
    g = design_gains(params, BASE)[0]
    g = replace(g, kp_z=BASE.kp_z, kd_z=BASE.kd_z, ki_z=BASE.ki_z)
    rep = check_decoupling(params, (g, g))
    assert not rep.satisfied
    assert max(motion_blocks(params, (g, g)).values()) > 1e-3


def test_non_symmetric_attachment_checks_only_longitudinal() -> None:
    params = random_system(np.random.default_rng(3), symmetric_d=False)
    g = design_gains(params, BASE)
    rep = check_decoupling(params, g)
    assert not rep.applicable
    assert rep.satisfied
    assert motion_blocks(params, g)["x"] < 1e-10  # eq. 30 (with T_i) holds for any d1, d2
