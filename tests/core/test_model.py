"""The model of section III against its own claims: equilibrium, invariance (eq. 9), tensions,
energy and momentum."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flightapp.core import model as M
from flightapp.core.linearize import complex_step_jacobian
from flightapp.core.params import SystemParams
from tests.conftest import random_system
from tests.core.states import random_manifold_state

ATT = M.AttitudeLoop(k_r1=4.0, k_r2=7.0)


def test_equilibrium_is_a_fixed_point(paper_params: SystemParams) -> None:
    """Z(z*, u*) = 0 with the corrected eq. 10 (r_i* = e3)."""
    z = M.equilibrium_state(paper_params)
    u = M.equilibrium_input(paper_params)
    assert np.max(np.abs(M.constraints(z, paper_params))) == 0.0
    assert np.max(np.abs(M.vector_field(z, u, paper_params, ATT))) < 1e-13


def test_printed_equilibrium_thrust_direction_is_not_a_fixed_point(
    paper_params: SystemParams,
) -> None:
    """Eq. 10 prints r_i* = e1 (horizontal thrust): then nothing holds the vehicles up."""
    z = M.equilibrium_state(paper_params)
    z[M.R1] = M.E1
    z[M.R2] = M.E1
    u = M.equilibrium_input(paper_params)
    assert np.max(np.abs(M.vector_field(z, u, paper_params, ATT))) > 1.0


def test_equilibrium_for_random_asymmetric_systems(rng: np.random.Generator) -> None:
    for _ in range(20):
        params = random_system(rng, symmetric_d=bool(rng.integers(2)))
        z = M.equilibrium_state(params)
        u = M.equilibrium_input(params)
        assert np.max(np.abs(M.vector_field(z, u, params, ATT))) < 1e-12
        T = M.tensions(z, u, params)
        np.testing.assert_allclose(T, M.tension_at_equilibrium(params), rtol=1e-13)
        assert T.sum() == pytest.approx(params.m * params.g, rel=1e-13)


def test_constraint_jacobian_closed_form_matches_complex_step(rng: np.random.Generator) -> None:
    params = random_system(rng, symmetric_d=False)
    for _ in range(10):
        z = random_manifold_state(rng, params)
        F_cs = complex_step_jacobian(lambda x: M.constraints(x, params), z)
        np.testing.assert_allclose(M.constraints_jacobian(z, params), F_cs, atol=1e-13)


def test_vector_field_is_tangent_to_the_manifold(rng: np.random.Generator) -> None:
    """Eq. 9: f'(z) Z(z, u) = 0 for every z on the manifold and every input."""
    for _ in range(50):
        params = random_system(rng, symmetric_d=bool(rng.integers(2)))
        z = random_manifold_state(rng, params, speed=2.0)
        u = 40.0 * rng.normal(size=6)
        assert np.max(np.abs(M.constraints(z, params))) < 1e-12
        fz = M.constraints_jacobian(z, params) @ M.vector_field(z, u, params, ATT)
        assert np.max(np.abs(fz)) < 1e-10 * (1 + np.max(np.abs(u)))


def _tangency_residual(
    z: np.ndarray, u: np.ndarray, params: SystemParams, T: np.ndarray
) -> np.ndarray:
    """Rows 4, 5 of f'(z) Z: the time derivative of the cable-rate constraints, affine in T."""
    dz = M.vector_field_given_tensions(z, u, params, ATT, T)
    return (M.constraints_jacobian(z, params) @ dz)[4:6]


def test_closed_form_tensions_equal_a_direct_solve_of_tangency(rng: np.random.Generator) -> None:
    """The tensions are what keeps Z tangent: solve rows 4-5 of f'Z = 0 for T directly."""
    for _ in range(30):
        params = random_system(rng, symmetric_d=bool(rng.integers(2)))
        z = random_manifold_state(rng, params, speed=1.5)
        u = 30.0 * rng.normal(size=6)
        r0 = _tangency_residual(z, u, params, np.zeros(2))
        A = np.column_stack(
            [
                _tangency_residual(z, u, params, e) - r0
                for e in (np.array([1.0, 0]), np.array([0, 1.0]))
            ]
        )
        T_direct = np.linalg.solve(A, -r0)
        np.testing.assert_allclose(M.tensions(z, u, params), T_direct, rtol=1e-9, atol=1e-9)


def test_wrong_tensions_leave_the_manifold(rng: np.random.Generator) -> None:
    params = random_system(rng)
    z = random_manifold_state(rng, params)
    u = 30.0 * rng.normal(size=6)
    T = M.tensions(z, u, params)
    assert np.max(np.abs(_tangency_residual(z, u, params, T + np.array([1.0, 0.0])))) > 1e-3


def _passive_input(z: np.ndarray) -> np.ndarray:
    """An input orthogonal to both thrust directions: ubar = 0, but u/|u| stays defined in eq. 7."""
    out = []
    for sl in (M.R1, M.R2):
        r = np.real(z[sl])
        a = np.cross(r, [0.3, -0.5, 0.8])
        out.append(a / np.linalg.norm(a))
    return np.concatenate(out)


def _integrate_passive(params: SystemParams, z0: np.ndarray, t_end: float) -> np.ndarray:
    def rhs(_t: float, z: np.ndarray) -> np.ndarray:
        return M.vector_field(z, _passive_input(z), params, ATT)

    sol = solve_ivp(rhs, (0.0, t_end), z0, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    return sol.y  # type: ignore[no-any-return]


def test_uncontrolled_system_conserves_energy_and_horizontal_momentum(
    rng: np.random.Generator,
) -> None:
    """With no thrust the cables are workless constraints: E and the horizontal momentum are constant,
    and the state stays on the manifold."""
    params = random_system(rng)
    z0 = random_manifold_state(rng, params, speed=0.5, upward_cables=True)
    Y = _integrate_passive(params, z0, 1.0)

    def energy(z: np.ndarray) -> float:
        return M.kinetic_energy(z, params) + M.potential_energy(z, params)

    def momentum(z: np.ndarray) -> np.ndarray:
        return params.m * z[M.V] + params.m1 * z[M.V1] + params.m2 * z[M.V2]

    E0, p0 = energy(Y[:, 0]), momentum(Y[:, 0])
    for k in range(Y.shape[1]):
        z = Y[:, k]
        assert energy(z) == pytest.approx(E0, rel=1e-7, abs=1e-7)
        np.testing.assert_allclose(momentum(z)[:2], p0[:2], atol=1e-7)
        assert np.max(np.abs(M.constraints(z, params))) < 1e-7
    # vertical momentum changes at exactly the total weight
    assert not np.allclose(momentum(Y[:, -1])[2], p0[2])


def test_bar_falls_freely_when_both_vehicles_fall_with_it(paper_params: SystemParams) -> None:
    """Vehicles above the bar, all at rest, no thrust: the tensions vanish and everything falls at g."""
    z = M.equilibrium_state(paper_params)
    u = _passive_input(z)
    T = M.tensions(z, u, paper_params)
    np.testing.assert_allclose(T, 0.0, atol=1e-12)
    dz = M.vector_field(z, u, paper_params, ATT)
    for sl in (M.V, M.V1, M.V2):
        np.testing.assert_allclose(dz[sl], [0.0, 0.0, -paper_params.g], atol=1e-12)


def test_attitude_loop_converges_to_the_input_direction() -> None:
    """Eq. 7 drives r to u/|u| (the sentence after eq. 9 prints the opposite sign)."""
    u = np.array([1.0, 2.0, 5.0])
    r = np.array([1.0, 0.0, 0.0])
    k_r = 5.0
    uhat = u / np.linalg.norm(u)
    printed = k_r * M.skew(r) @ M.skew(r) @ uhat
    np.testing.assert_allclose(printed, -M.attitude_rate(r, u, k_r), atol=1e-12)
    assert np.linalg.norm(printed) > 1.0  # a real disagreement, not 0 = -0
    for _ in range(4000):  # 4 s of explicit Euler, 1 ms
        r = r + 1e-3 * M.attitude_rate(r, u, k_r)
        r = r / np.linalg.norm(r)
    np.testing.assert_allclose(r, uhat, atol=1e-6)
