"""The moving-reference extension of the law (core.control.control_law_tracking): the paper's law
to the last bit for a constant reference, the right derivatives, and along the take-off's vertical
min-jerk move the model of eqs. 6-8 follows the reference exactly, where the paper's law lags."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from flightapp.core import control as C
from flightapp.core import model as M
from flightapp.core.gains import PAPER_RECOMMENDED_BASE, design_gains
from flightapp.core.params import BarReference, ControllerConfig, Saturations, SystemParams
from flightapp.flight.trajectory import minjerk_move
from tests.core.states import random_manifold_state
from tests.core.test_control import _move

SATS = Saturations(p_x=0.5, d_x=0.8, p_y=0.5, d_y=0.8, omega_y=0.6, p_z=0.4, d_z=0.7, i_z=2.0)


def _cfg(params: SystemParams, m_hat: float | None = None, sats: Saturations | None = None):  # type: ignore[no-untyped-def]
    gains = design_gains(params, PAPER_RECOMMENDED_BASE)
    return ControllerConfig(
        params, gains, params.m if m_hat is None else m_hat, sats or Saturations()
    )


def test_zero_rates_are_the_papers_law_bit_for_bit(
    paper_params: SystemParams, rng: np.random.Generator
) -> None:
    for sats in (Saturations(), SATS):
        cfg = _cfg(paper_params, 0.7, sats)
        for _ in range(20):
            z = random_manifold_state(rng, paper_params)
            z[M.XI1], z[M.XI2] = rng.normal(size=2)
            x, y, h = (float(c) for c in rng.normal(size=3))
            ref = BarReference((x, y, h), float(rng.uniform(-math.pi, math.pi)))
            a = C.control_law(z, ref, cfg)
            b = C.control_law_tracking(z, ref, C.ReferenceRates(), cfg)
            np.testing.assert_array_equal(a.u_world, b.u_world)
            assert a.saturation == b.saturation


def _move_at(t: float) -> tuple[BarReference, C.ReferenceRates]:
    a = BarReference((0.3, -0.2, 0.05), 0.4)
    b = BarReference((0.9, 0.5, 1.2), -1.1)
    return minjerk_move(a, b, t, 6.0)


def test_vehicle_reference_rates_are_the_derivatives_of_the_references(
    paper_params: SystemParams,
) -> None:
    h = 1e-5
    for t in (0.7, 2.0, 3.1, 5.2):
        ref, rates = _move_at(t)
        (v1, v2), (a1, a2) = C.vehicle_reference_rates(paper_params, ref, rates)
        for i, (v, a) in enumerate(((v1, a1), (v2, a2))):

            def p(s: float, i: int = i) -> np.ndarray:
                return C.vehicle_reference_positions(paper_params, _move_at(s)[0])[i]

            np.testing.assert_allclose(v, (p(t + h) - p(t - h)) / (2 * h), atol=1e-8)
            k = 1e-3  # second differences: a larger step against the rounding
            np.testing.assert_allclose(a, (p(t + k) - 2 * p(t) + p(t - k)) / k**2, atol=1e-6)


def _fly(
    params: SystemParams,
    cfg: ControllerConfig,
    traj: Callable[[float], tuple[BarReference, C.ReferenceRates]],
    t_end: float,
    feedforward: bool,
    dt: float = 0.01,
) -> tuple[float, float]:
    """The continuous-time closed loop of eqs. 6-8 (integrators on p_i - p_i*(t)) under the law,
    RK4; returns (max |p - p*(t)|, max |yaw - psi*(t)|) along the way."""
    att = M.AttitudeLoop(cfg.gains[0].k_r, cfg.gains[1].k_r)
    ref0, _ = traj(0.0)
    z = _move(M.equilibrium_state(params), ref0)

    def f(t: float, s: np.ndarray) -> np.ndarray:
        ref, rates = traj(t)
        if not feedforward:
            rates = C.ReferenceRates()
        u = C.control_law_tracking(s, ref, rates, cfg).u_world
        return M.vector_field(s, u, params, att, C.vehicle_reference_positions(params, ref))

    e_p = e_y = 0.0
    for k in range(round(t_end / dt)):
        t = k * dt
        k1 = f(t, z)
        k2 = f(t + dt / 2, z + dt / 2 * k1)
        k3 = f(t + dt / 2, z + dt / 2 * k2)
        k4 = f(t + dt, z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ref, _ = traj(t + dt)
        e_p = max(e_p, float(np.linalg.norm(z[M.P] - np.asarray(ref.position))))
        yaw = math.atan2(z[M.N][1], z[M.N][0])
        e_y = max(e_y, abs(math.remainder(yaw - ref.yaw, 2 * math.pi)))
    return e_p, e_y


def _ascent(t: float) -> tuple[BarReference, C.ReferenceRates]:
    # the hover mission's ascent: 1 m straight up at 0.25 m/s peak (7.5 s)
    return minjerk_move(
        BarReference((0.4, -0.5, 0.0), 0.3), BarReference((0.4, -0.5, 1.0), 0.3), t, 7.5
    )


def test_a_vertical_move_is_tracked_exactly_with_the_feedforward(
    paper_params: SystemParams,
) -> None:
    """Along a vertical move the reference state (cables vertical, v_i = v_i*, xi = 0) solves eqs.
    6-8 under the extended law: the error is RK4's. The paper's law lags by centimetres."""
    cfg = _cfg(paper_params)
    with_ff, _ = _fly(paper_params, cfg, _ascent, 9.0, feedforward=True)
    without, _ = _fly(paper_params, cfg, _ascent, 9.0, feedforward=False)
    assert with_ff < 1e-8
    assert without > 0.05


def test_turns_and_sideways_moves_lag_much_less(paper_params: SystemParams) -> None:
    """Horizontal accelerations need the cables to tilt, which the feedback does: not exact, but
    the feedforward removes most of the lag (position and heading)."""
    cfg = _cfg(paper_params)
    e_ff, y_ff = _fly(paper_params, cfg, _move_at, 8.0, feedforward=True)
    e_pd, y_pd = _fly(paper_params, cfg, _move_at, 8.0, feedforward=False)
    assert e_ff < e_pd / 3
    assert y_ff < y_pd / 3


@pytest.mark.parametrize("m_hat", [0.0, 0.74])
def test_feedforward_uses_the_expected_bar_only(paper_params: SystemParams, m_hat: float) -> None:
    """The bar's share of m a* and J psi*'' comes with m_hat (J scaled by m_hat/m): with m_hat = 0
    only the vehicles' own m_i a_i* is fed forward."""
    ref, rates = _move_at(2.0)
    ff = C.tracking_feedforward(paper_params, ref, rates, m_hat)
    _, acc = C.vehicle_reference_rates(paper_params, ref, rates)
    bar = ff - np.concatenate([paper_params.m1 * acc[0], paper_params.m2 * acc[1]])
    # the two ends together give the bar m_hat a* and the torque J_hat psi*'' about its centre
    a = np.asarray(rates.acceleration)
    np.testing.assert_allclose(bar[0:3] + bar[3:6], m_hat * a, atol=1e-12)
    b2 = np.array([-math.sin(ref.yaw), math.cos(ref.yaw), 0.0])
    torque = paper_params.d1 * bar[0:3] @ b2 + paper_params.d2 * bar[3:6] @ b2
    J_hat = paper_params.J * m_hat / paper_params.m
    assert torque == pytest.approx(J_hat * rates.yaw_accel, abs=1e-12)
