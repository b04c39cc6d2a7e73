"""The control law of section IV: feedforward (eq. 11), xi* (eq. 15), saturations (eq. 14), Remark 1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core import control as C
from flightapp.core import model as M
from flightapp.core.linearize import complex_step_jacobian
from flightapp.core.params import (
    BarReference,
    ControllerConfig,
    Saturations,
    SystemParams,
    VehicleGains,
)
from tests.conftest import random_system
from tests.core.states import random_manifold_state

G1 = VehicleGains(
    k_r=5,
    kp_x=2.0,
    kd_x=2.5,
    kp_y=1.5,
    kd_y=2.0,
    kp_psi=0.8,
    kd_psi=0.9,
    kp_z=3.0,
    kd_z=3.5,
    ki_z=0.6,
)
G2 = VehicleGains(
    k_r=5,
    kp_x=2.2,
    kd_x=2.1,
    kp_y=1.7,
    kd_y=2.2,
    kp_psi=0.7,
    kd_psi=1.0,
    kp_z=2.6,
    kd_z=3.1,
    ki_z=0.5,
)
SATS = Saturations(p_x=0.5, d_x=0.8, p_y=0.5, d_y=0.8, omega_y=0.6, p_z=0.4, d_z=0.7, i_z=2.0)
ATT = M.AttitudeLoop(5.0, 5.0)


def test_sat_is_bounded_odd_and_identity_near_zero() -> None:
    s = 0.7
    xs = np.linspace(-50, 50, 1001)
    ys = np.array([C.sat(x, s) for x in xs])
    assert np.all(np.abs(ys) < s)
    np.testing.assert_allclose(ys, -ys[::-1], atol=1e-15)
    assert C.sat(1e-6, s) == pytest.approx(1e-6, rel=1e-11)
    assert C.sat(3.0, None) == 3.0


@pytest.mark.parametrize("m_hat_factor", [1.0, 0.0, 0.5, 2.0])
def test_xi_star_makes_z_star_an_equilibrium_of_the_closed_loop(
    paper_params: SystemParams, m_hat_factor: float
) -> None:
    """u^cl(z*) = u* with the corrected eq. 15, for known, unknown and wrong bar masses."""
    m_hat = m_hat_factor * paper_params.m
    cfg = ControllerConfig(paper_params, (G1, G2), m_hat=m_hat)
    xi = C.xi_star(paper_params, cfg.gains, m_hat)
    z = M.equilibrium_state(paper_params, xi)
    u = C.control_law_local(z, cfg)
    np.testing.assert_allclose(u, M.equilibrium_input(paper_params), atol=1e-12)
    assert np.max(np.abs(M.vector_field(z, u, paper_params, ATT))) < 1e-12
    if m_hat_factor == 0.0:
        # the vehicles sag until the integrators lift the bar
        assert xi[0] < 0
        assert xi[1] < 0
        # the printed eq. 15 (no minus sign) is not an equilibrium
        z_printed = M.equilibrium_state(paper_params, (-xi[0], -xi[1]))
        u_printed = C.control_law_local(z_printed, cfg)
        assert np.max(np.abs(u_printed - M.equilibrium_input(paper_params))) > 1.0


@pytest.mark.parametrize("m_hat_factor", [1.0, 0.0, 0.5, 2.0])
def test_bar_mass_from_xi_inverts_xi_star(paper_params: SystemParams, m_hat_factor: float) -> None:
    """Eq. 15 turned around: at xi = xi*, both vehicles' integrals give back the true bar mass."""
    m_hat = m_hat_factor * paper_params.m
    xi = C.xi_star(paper_params, (G1, G2), m_hat)
    m1, m2 = C.bar_mass_from_xi(paper_params, (G1, G2), m_hat, xi)
    assert m1 == pytest.approx(paper_params.m, rel=1e-14, abs=1e-14)
    assert m2 == pytest.approx(paper_params.m, rel=1e-14, abs=1e-14)
    # and away from it, it is not the true mass (the test can fail)
    m_off = C.bar_mass_from_xi(paper_params, (G1, G2), m_hat, (xi[0] + 0.1, xi[1]))
    assert abs(m_off[0] - paper_params.m) > 1e-3


@pytest.mark.parametrize("seed", range(20))
def test_bar_mass_from_xi_inverts_xi_star_random_systems(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = random_system(rng)
    m_hat = float(rng.uniform(0.0, 2.0)) * p.m
    xi = C.xi_star(p, (G1, G2), m_hat)
    est = C.bar_mass_from_xi(p, (G1, G2), m_hat, xi)
    np.testing.assert_allclose(est, (p.m, p.m), rtol=1e-12)


def test_saturated_xi_star_is_an_equilibrium_of_the_saturated_law(
    paper_params: SystemParams,
) -> None:
    sats = Saturations(p_z=0.4, d_z=0.7, i_z=12.0)  # |xi*| of eq. 15 is ~5.4 m s here
    cfg = ControllerConfig(paper_params, (G1, G2), m_hat=0.0, saturations=sats)
    xi = C.xi_star_saturated(paper_params, cfg.gains, 0.0, sats.i_z)
    assert xi is not None
    unsat = C.xi_star(paper_params, cfg.gains, 0.0)
    assert abs(xi[0]) > abs(unsat[0])  # the saturated integral must wind further
    z = M.equilibrium_state(paper_params, xi)
    np.testing.assert_allclose(
        C.control_law_local(z, cfg), M.equilibrium_input(paper_params), atol=1e-12
    )
    assert C.xi_star_saturated(paper_params, cfg.gains, 0.0, SATS.i_z) is None  # cannot compensate


def test_linearized_saturated_law_equals_eq_13_at_the_equilibrium(
    paper_params: SystemParams,
) -> None:
    """Remark 2: the saturations do not change the Jacobian at z* (xi* = 0 for a known mass)."""
    z = M.equilibrium_state(paper_params)
    cfg13 = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m)
    cfg14 = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m, saturations=SATS)
    J13 = complex_step_jacobian(lambda x: C.control_law_local(x, cfg13), z)
    J14 = complex_step_jacobian(lambda x: C.control_law_local(x, cfg14), z)
    np.testing.assert_allclose(J13, J14, atol=1e-14)
    assert np.max(np.abs(J13)) > 1.0


def _move(z_local: np.ndarray, ref: BarReference) -> np.ndarray:
    R = C.rot_z(ref.yaw)
    p = np.asarray(ref.position)
    z = z_local.copy()
    for sl in (M.P, M.P1, M.P2):
        z[sl] = R @ z_local[sl] + p
    for sl in (M.N, M.V, M.W, M.V1, M.V2, M.R1, M.R2):
        z[sl] = R @ z_local[sl]
    return z


def test_remark_1_any_pose_is_the_canonical_problem_moved_and_rotated(
    rng: np.random.Generator,
) -> None:
    """The law is equivariant: u(moved state, moved reference) = R u(canonical state)."""
    for _ in range(20):
        params = random_system(rng)
        cfg = ControllerConfig(
            params, (G1, G2), m_hat=params.m * rng.uniform(0, 1.5), saturations=SATS
        )
        ref = BarReference(position=tuple(rng.normal(size=3)), yaw=rng.uniform(-math.pi, math.pi))
        z_local = random_manifold_state(rng, params)
        z_world = _move(z_local, ref)
        out = C.control_law(z_world, ref, cfg)
        u_local = C.control_law_local(z_local, cfg)
        R = C.rot_z(ref.yaw)
        for i in (0, 1):
            np.testing.assert_allclose(out.u(i), R @ u_local[3 * i : 3 * i + 3], atol=1e-12)
        np.testing.assert_allclose(C.to_reference_frame(z_world, ref), z_local, atol=1e-12)


def test_vehicle_reference_positions_sit_above_the_attachment_points(
    paper_params: SystemParams,
) -> None:
    ref = BarReference(position=(0.4, -0.5, 0.4), yaw=math.pi / 2)
    p1, p2 = C.vehicle_reference_positions(paper_params, ref)
    np.testing.assert_allclose(p1, [0.4, -0.5 + 1.0, 0.4 + 1.45], atol=1e-12)
    np.testing.assert_allclose(p2, [0.4, -0.5 - 1.0, 0.4 + 1.2], atol=1e-12)


def test_pid_pushes_back_towards_the_reference(paper_params: SystemParams) -> None:
    """Signs of eq. 13: a vehicle displaced +x, +y, +z (alone) is pushed -x, -y, -z."""
    cfg = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m)
    z0 = M.equilibrium_state(paper_params)
    u0 = C.control_law_local(z0, cfg)
    for axis in range(3):
        z = z0.copy()
        z[M.P1.start + axis] += 0.1
        du = C.control_law_local(z, cfg) - u0
        assert du[axis] < 0
        others = [k for k in range(6) if k != axis and k != 1]  # y law also sees yaw (index 1)
        assert np.all(np.abs(du[others]) < 1e-12)
    # a yawed bar (n_y > 0) is yawed back: vehicle 1 (d1 > 0) pushes -y, vehicle 2 (d2 < 0) +y
    z = z0.copy()
    z[M.N] = [math.cos(0.1), math.sin(0.1), 0.0]
    du = C.control_law_local(z, cfg) - u0
    assert du[1] < 0 < du[4]


def test_saturation_flags_report_active_channels(paper_params: SystemParams) -> None:
    cfg = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m, saturations=SATS)
    z = M.equilibrium_state(paper_params)
    ref = BarReference()
    assert not C.control_law(z, ref, cfg).saturation[0].any
    z[M.P1.start] += 2.0
    flags = C.control_law(z, ref, cfg).saturation
    assert flags[0].x
    assert not flags[0].z
    assert not flags[1].any
