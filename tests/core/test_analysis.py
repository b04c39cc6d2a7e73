"""Stability analysis: numeric split by motion, closed-form blocks vs numeric eigenvalues, thresholds
vs bisection, asymmetry verdict, eq. 24/25 augmentation and the determinant claim."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from flightapp.core import analysis as AN
from flightapp.core.gains import design_gains
from flightapp.core.linearize import augmented_jacobian, restricted_jacobian
from flightapp.core.params import BaseGains, SystemParams, VehicleParams
from tests.conftest import paper_system, random_system

BASE = BaseGains(k_r=6.0, kp_x=1.2, kd_x=1.6, kp_y=1.1, kd_y=1.5, kp_psi=1.2, kd_psi=0.2,
                 kp_z=2.0, kd_z=2.5, ki_z=0.6)  # kp_psi = k_r kd_psi: A_psi is a Gamma5


def charpoly_close(a: list[complex], b: list[complex], rtol: float = 1e-8) -> bool:
    pa, pb = np.real(np.poly(a)), np.real(np.poly(b))
    return bool(np.allclose(pa, pb, rtol=rtol, atol=rtol * np.abs(pa).max()))


def _report(params: SystemParams, base: BaseGains = BASE, m_hat: float | None = None) -> AN.StabilityReport:
    return AN.analyze(params, design_gains(params, base), params.m if m_hat is None else m_hat)


@pytest.mark.parametrize("seed", [None, 11, 12, 13, 14, 15])
def test_closed_form_blocks_equal_numeric_eigenvalues(seed: int | None) -> None:
    params = paper_system() if seed is None else random_system(np.random.default_rng(seed))
    r = _report(params, m_hat=0.0)  # unknown bar mass: xi* != 0
    bm, bl = r.eigenvalues_by_motion, r.blocks
    assert not bm.coupled
    assert bm.coupling < 1e-12
    assert bl.x
    assert bl.delta
    assert bl.y
    assert bl.psi
    assert bl.z
    assert bl.theta
    assert charpoly_close(bm.longitudinal, bl.x + bl.delta)
    assert charpoly_close(bm.lateral, bl.y + bl.psi)
    assert charpoly_close(bm.vertical, bl.z + bl.theta)
    assert charpoly_close(r.eigenvalues, bm.longitudinal + bm.lateral + bm.vertical)


def test_general_psi_block_matches_when_not_gamma5() -> None:
    params = paper_system()
    r = _report(params, replace(BASE, kp_psi=0.7, kd_psi=0.5))
    assert r.blocks.psi is not None
    assert charpoly_close(r.eigenvalues_by_motion.lateral, r.blocks.y + r.blocks.psi)  # type: ignore[operator]
    assert r.thresholds.kp_y_min is None


def test_blocks_do_not_match_when_relations_are_broken() -> None:
    params = paper_system()
    g = design_gains(params, BASE)
    broken = (replace(g[0], kp_x=g[0].kp_x + 0.3, kp_y=g[0].kp_y + 0.3, kp_z=g[0].kp_z + 0.3),
              replace(g[1], kp_x=g[1].kp_x - 0.3, kp_y=g[1].kp_y - 0.3, kp_z=g[1].kp_z - 0.3))
    r = AN.analyze(params, broken, params.m)
    assert not r.decoupling.satisfied
    bm, bl = r.eigenvalues_by_motion, r.blocks
    assert not bm.coupled  # the three motions stay decoupled: only the cascades break
    assert not charpoly_close(bm.longitudinal, bl.x + bl.delta, rtol=1e-4)  # type: ignore[operator]
    assert not charpoly_close(bm.lateral, bl.y + bl.psi, rtol=1e-4)  # type: ignore[operator]
    assert not charpoly_close(bm.vertical, bl.z + bl.theta, rtol=1e-4)  # type: ignore[operator]
    assert any("relations" in n for n in r.notes)


def test_non_symmetric_attachment_has_no_lateral_vertical_blocks() -> None:
    params = random_system(np.random.default_rng(5), symmetric_d=False)
    r = _report(params)
    assert r.blocks.y is None
    assert r.blocks.psi is None
    assert r.blocks.z is None
    assert r.thresholds.ki_z_max is None
    assert not r.eigenvalues_by_motion.coupled  # the 3-way split holds for any d1, d2
    assert any("Remark 5" in n for n in r.notes)
    assert charpoly_close(r.eigenvalues_by_motion.longitudinal, r.blocks.x + r.blocks.delta)  # type: ignore[operator]


def test_augmented_jacobian_adds_eight_minus_lambda() -> None:
    params = paper_system()
    A, F = AN.closed_loop_jacobian(params, design_gains(params, BASE), 0.5)
    lam = 3.7
    ev = np.linalg.eigvals(augmented_jacobian(A, F, lam))
    phys = np.linalg.eigvals(restricted_jacobian(A, F))
    assert charpoly_close(list(ev), [*phys, *([-lam] * 8)], rtol=1e-7)


@pytest.mark.parametrize(("d1", "d2", "l1", "l2"), [(1, -1, 1.45, 1.2), (0.7, -0.4, 1.3, 0.9)])
def test_determinant_after_eq24_needs_cable_lengths(d1: float, d2: float, l1: float, l2: float) -> None:
    from flightapp.core import model as M

    p = SystemParams(m=1.48, J=1.2, vehicles=(VehicleParams(2.22, l1, d1), VehicleParams(3.53, l2, d2)))
    F = M.constraints_jacobian(M.equilibrium_state(p), p)
    printed = (2**5 * (3 * (1 - 2 * d1 * d2) + 2 * (d1 + d2) ** 2)) ** 2
    det = float(np.linalg.det(F @ F.T))
    assert det == pytest.approx(printed * (l1 * l2) ** 4, rel=1e-10)
    assert det != pytest.approx(printed, rel=1e-2)


def _bisect(f: Callable[[float], float], lo: float, hi: float) -> float:
    """Boundary where the numeric margin changes sign between lo and hi."""
    s_lo = f(lo) < 0
    assert s_lo != (f(hi) < 0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (f(mid) < 0) == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _margin(params: SystemParams, base: BaseGains, motion: str) -> float:
    """Largest real part of one motion's numeric eigenvalues."""
    bm = AN.analyze(params, design_gains(params, base), params.m).eigenvalues_by_motion
    ev: list[complex] = getattr(bm, motion)
    return max(e.real for e in ev)


def test_kp_x_min_against_bisection() -> None:
    # Bad longitudinal asymmetry: heavier vehicle on the longer cable, m1 l1 > m2 l2 with l1 > l2.
    params = SystemParams(m=3.0, J=1.0, vehicles=(VehicleParams(4.0, 2.0, 1.0), VehicleParams(1.2, 0.8, -1.0)))
    th = _report(params).thresholds
    assert th.kp_x_min is not None
    assert th.kp_x_min > 0.05
    b = _bisect(lambda k: _margin(params, replace(BASE, kp_x=k), "longitudinal"), 0.5 * th.kp_x_min, 2 * th.kp_x_min)
    assert b == pytest.approx(th.kp_x_min, rel=1e-6)


def test_kp_y_min_against_bisection() -> None:
    params = paper_system()  # lateral asymmetry is bad here
    th = _report(params).thresholds
    assert th.kp_y_min is not None
    assert th.kp_y_min > 0
    b = _bisect(lambda k: _margin(params, replace(BASE, kp_y=k), "lateral"), 0.2 * th.kp_y_min, 3 * th.kp_y_min)
    assert b == pytest.approx(th.kp_y_min, rel=1e-6)


def test_ki_z_max_against_bisection() -> None:
    params = paper_system()
    th = _report(params).thresholds
    assert th.ki_z_max is not None
    b = _bisect(lambda k: _margin(params, replace(BASE, ki_z=k), "vertical"), 0.5 * th.ki_z_max, 1.5 * th.ki_z_max)
    assert b == pytest.approx(th.ki_z_max, rel=1e-6)


def test_kr_min_against_bisection() -> None:
    params = paper_system()
    base = replace(BASE, kp_x=2.0, kd_x=1.0, kp_psi=0.2, kd_psi=0.3)  # kr_min = kp_x/kd_x = 2
    th = _report(params, base).thresholds
    assert th.kr_min == pytest.approx(2.0)
    b = _bisect(lambda k: _margin(params, replace(base, k_r=k), "longitudinal"), 1.5, 3.0)
    assert b == pytest.approx(2.0, rel=1e-6)


def test_gamma5_hurwitz_without_max0() -> None:
    """Eq. 20 corrected: iff p2 > 0, f_d kd > kp, kp > -f_p p1 (kd > 0); max(0, .) is not part of it."""
    rng = np.random.default_rng(0)
    with_max0_wrong = 0
    for _ in range(3000):
        p1, p2, kp = rng.normal(), rng.normal(), 3 * rng.normal()
        fp, fd, kd = rng.exponential(3), rng.exponential(5), rng.exponential(2)
        hur = max(e.real for e in AN.companion_eigenvalues(AN.gamma5_coefficients(p1, p2, fp, fd, kp, kd))) < 0
        assert hur == (p2 > 0 and fd * kd > kp and kp > -fp * p1)
        with_max0_wrong += hur != (p2 > 0 and fd * kd > kp and kp > max(0.0, -fp * p1))
    assert with_max0_wrong > 0


def test_asymmetry_verdict_exact_condition() -> None:
    def sys(m1: float, l1: float, m2: float, l2: float) -> SystemParams:
        return SystemParams(m=1.5, J=1.2, vehicles=(VehicleParams(m1, l1, 1.0), VehicleParams(m2, l2, -1.0)))

    assert AN.asymmetry_verdict(sys(2.0, 1.0, 2.0, 1.0)) == "symmetric"
    # Heavier on the shorter cable, but m l of the shorter one smaller: longitudinal p1 < 0 -> bad.
    r = _report(sys(2.2, 1.0, 2.0, 1.2))
    assert r.thresholds.kp_x_min is not None
    assert r.thresholds.kp_x_min > 0
    assert r.asymmetry == "bad"
    lc = AN.linear_constants(sys(2.2, 1.0, 2.0, 1.2))
    assert lc.p1_x < 0
    # Paper's experiment: longitudinally good, laterally bad.
    lc = AN.linear_constants(paper_system())
    assert lc.p1_x > 0
    assert lc.p1_y is not None
    assert lc.p1_y < 0
    assert AN.asymmetry_verdict(paper_system()) == "bad"


def test_stable_flag_margin_and_speed() -> None:
    params = paper_system()
    g = design_gains(params, BASE)
    t0 = time.perf_counter()
    r = AN.analyze(params, g, 1.0)
    dt = time.perf_counter() - t0
    assert dt < 0.2
    assert len(r.eigenvalues) == 24
    assert r.margin == pytest.approx(max(e.real for e in r.eigenvalues))
    assert r.stable == (r.margin < 0)
    assert not AN.analyze(params, g, 1.0, required_margin=-r.margin + 1e-3).stable
    assert r.xi_star[0] < 0
    assert r.xi_star[1] < 0
    assert all(c.satisfied == (c.margin > 0) for c in r.conditions)
    assert r.stable == all(c.satisfied for c in r.conditions)


def test_recommended_paper_gains() -> None:
    from flightapp.core.gains import PAPER_RECOMMENDED_BASE

    params = paper_system()
    r = AN.analyze(params, design_gains(params, PAPER_RECOMMENDED_BASE), 0.0)
    assert r.stable
    assert r.margin < -0.18
    assert all(c.satisfied for c in r.conditions)
    assert r.decoupling.satisfied
