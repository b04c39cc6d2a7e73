"""The flight controller closed around the paper's model: the pure pipeline the runtime runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core import model as M
from flightapp.core.control import xi_star
from flightapp.core.gains import PAPER_RECOMMENDED_BASE, design_gains
from flightapp.core.params import BarReference, ControllerConfig, Saturations, SystemParams
from flightapp.core.thrust import ThrustModel
from flightapp.flight.cycle import FlightController, MotionCommand, VehicleLimits
from tests.flight.closed_loop import simulate

REF = BarReference(position=(0.4, -0.5, 0.4), yaw=math.pi / 2)


def _moved_equilibrium(params: SystemParams, ref: BarReference, shift: np.ndarray) -> np.ndarray:
    from tests.core.test_control import _move

    z = _move(M.equilibrium_state(params), BarReference(ref.position, ref.yaw))
    for sl in (M.P, M.P1, M.P2):
        z[sl] = z[sl] + shift  # a rigid translation stays on the manifold
    return z


def _controller(
    params: SystemParams, m_hat: float, sats: Saturations | None = None
) -> tuple[ControllerConfig, FlightController]:
    gains = design_gains(params, PAPER_RECOMMENDED_BASE)
    cfg = ControllerConfig(params, gains, m_hat=m_hat, saturations=sats or Saturations())
    limits = (VehicleLimits(ThrustModel(80.0)), VehicleLimits(ThrustModel(120.0)))
    return cfg, FlightController(cfg, limits)


def test_bar_returns_to_the_reference_after_an_offset(paper_params: SystemParams) -> None:
    cfg, ctrl = _controller(
        paper_params, paper_params.m, Saturations(p_x=1, p_y=1, p_z=1, d_x=1, d_y=1, d_z=1)
    )
    z0 = _moved_equilibrium(paper_params, REF, np.array([0.15, -0.1, 0.05]))
    z, outs = simulate(cfg, ctrl, z0, MotionCommand(REF), t_end=30.0)
    err = np.linalg.norm(z[M.P] - np.asarray(REF.position))
    assert np.linalg.norm(outs[0].position_error) > 0.15
    assert err < 0.01
    assert abs(outs[-1].yaw_error) < math.radians(0.5)
    # tensions estimated with the paper's formula settle at the static split of the bar's weight
    np.testing.assert_allclose(outs[-1].tensions, M.tension_at_equilibrium(paper_params), rtol=0.02)


def test_unknown_bar_mass_is_found_by_the_integrators(paper_params: SystemParams) -> None:
    """m_hat = 0: the integrators converge to the corrected eq. 15 values (xi* < 0)."""
    cfg, ctrl = _controller(paper_params, 0.0)
    z0 = _moved_equilibrium(paper_params, REF, np.zeros(3))
    z, outs = simulate(cfg, ctrl, z0, MotionCommand(REF), t_end=60.0, rate_hz=50.0, substeps=2)
    expected = xi_star(paper_params, cfg.gains, 0.0)
    np.testing.assert_allclose(outs[-1].xi, expected, rtol=0.03)
    assert np.linalg.norm(z[M.P] - np.asarray(REF.position)) < 0.02


def test_offsets_move_the_vehicle_targets_and_not_the_law(paper_params: SystemParams) -> None:
    cfg, ctrl = _controller(paper_params, paper_params.m)
    from flightapp.flight.estimator import MocapEstimator
    from tests.flight.closed_loop import poses_from_state

    z0 = _moved_equilibrium(paper_params, REF, np.zeros(3))
    est = MocapEstimator(100.0)
    est.update(0.0, *poses_from_state(z0))
    base = ctrl.step(0.0, est.estimate(0.0), MotionCommand(REF))
    off = np.array([0.0, 0.0, -0.5])
    moved = FlightController(cfg, ctrl.limits).step(
        0.0, est.estimate(0.0), MotionCommand(REF, offsets=(off, np.zeros(3)))
    )
    # vehicle 1 is now 0.5 m above its (lowered) target: pushed down by kp_z^1 m1 0.5
    du = moved.u_world[2] - base.u_world[2]
    assert du == pytest.approx(-cfg.gains[0].kp_z * paper_params.m1 * 0.5, rel=1e-9)
    assert moved.u_world[5] == pytest.approx(base.u_world[5], rel=1e-12)


def test_integrators_stop_at_the_limit(paper_params: SystemParams) -> None:
    cfg, _ = _controller(paper_params, paper_params.m, Saturations(i_z=0.1))
    ctrl = FlightController(
        cfg, (VehicleLimits(ThrustModel(80.0)), VehicleLimits(ThrustModel(120.0)))
    )
    from flightapp.flight.estimator import MocapEstimator
    from tests.flight.closed_loop import poses_from_state

    z = _moved_equilibrium(paper_params, REF, np.array([0.0, 0.0, -1.0]))  # 1 m low, held there
    est = MocapEstimator(100.0)
    for k in range(500):
        est.update(k * 0.01, *poses_from_state(z))
        out = ctrl.step(k * 0.01, est.estimate(k * 0.01), MotionCommand(REF))
    assert min(out.xi) >= -ctrl.xi_limit - 0.011
    assert max(out.xi) < 0
