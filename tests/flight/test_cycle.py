"""The flight controller closed around the paper's model: the pure pipeline the runtime runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core import model as M
from flightapp.core.control import xi_star, xi_star_saturated
from flightapp.core.gains import PAPER_RECOMMENDED_BASE, design_gains
from flightapp.core.params import BarReference, ControllerConfig, Saturations, SystemParams
from flightapp.core.thrust import ThrustModel
from flightapp.flight.cycle import ZERO3, FlightController, MotionCommand, VehicleLimits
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


def _one_cycle(ctrl: FlightController, z: np.ndarray, cmd: MotionCommand):  # type: ignore[no-untyped-def]
    from flightapp.flight.estimator import MocapEstimator
    from tests.flight.closed_loop import poses_from_state

    est = MocapEstimator(100.0)
    est.update(0.0, *poses_from_state(z))
    return ctrl.step(0.0, est.estimate(0.0), cmd)


def test_zero_reference_rates_give_the_papers_law_exactly(paper_params: SystemParams) -> None:
    from flightapp.core.control import ReferenceRates, control_law

    cfg, ctrl = _controller(paper_params, 0.7, Saturations(p_x=1, d_x=1, i_z=2.0))
    z = _moved_equilibrium(paper_params, REF, np.array([0.1, -0.05, 0.03]))
    a = _one_cycle(ctrl, z, MotionCommand(REF))
    b = _one_cycle(
        FlightController(cfg, ctrl.limits), z, MotionCommand(REF, reference_rates=ReferenceRates())
    )
    np.testing.assert_array_equal(a.u_world, b.u_world)
    for sa, sb in zip(a.setpoints, b.setpoints, strict=True):
        np.testing.assert_array_equal(sa.q_ned_frd, sb.q_ned_frd)
        assert sa.thrust == sb.thrust
    # and that is core.control's law of section IV on the estimated state
    from flightapp.flight.estimator import MocapEstimator
    from tests.flight.closed_loop import poses_from_state

    est = MocapEstimator(100.0)
    est.update(0.0, *poses_from_state(z))
    np.testing.assert_array_equal(
        a.u_world, control_law(est.estimate(0.0).z((0.0, 0.0)), REF, cfg).u_world
    )


def test_reference_rates_damp_the_velocity_error_and_feed_forward(
    paper_params: SystemParams,
) -> None:
    """A state at rest on a reference that moves up: the law sees the velocity error -v* (its
    damping pushes up by m_i kd_z^i v*) and adds the forces that accelerate the reference
    (core.control.tracking_feedforward)."""
    from flightapp.core.control import ReferenceRates, tracking_feedforward

    cfg, ctrl = _controller(paper_params, paper_params.m)
    rates = ReferenceRates(velocity=(0.0, 0.0, 0.2), acceleration=(0.0, 0.0, 0.1))
    z = _moved_equilibrium(paper_params, REF, np.zeros(3))  # the estimate has zero velocities
    still = _one_cycle(ctrl, z, MotionCommand(REF))
    moving = _one_cycle(
        FlightController(cfg, ctrl.limits), z, MotionCommand(REF, reference_rates=rates)
    )
    ff = tracking_feedforward(paper_params, REF, rates, cfg.m_hat)
    damping = np.zeros(6)
    for i in (0, 1):
        damping[3 * i + 2] = paper_params.vehicles[i].mass * cfg.gains[i].kd_z * 0.2
    np.testing.assert_allclose(moving.u_world - still.u_world, ff + damping, atol=1e-9)
    # vertical: each vehicle's own mass and its share of the bar's
    share1 = paper_params.d2 / (paper_params.d2 - paper_params.d1)
    assert ff[2] == pytest.approx((paper_params.m1 + share1 * paper_params.m) * 0.1, rel=1e-12)


def test_integral_load_puts_the_bars_weight_on_the_integrators(paper_params: SystemParams) -> None:
    """m_hat = 0 and the integrators preset for the bar's mass: at z* the law gives u* of eq. 11
    (the integrators carry exactly the weight the feedforward does not), and integration goes on
    from there once the preset ends."""
    cfg, ctrl = _controller(paper_params, 0.0)
    z = _moved_equilibrium(paper_params, REF, np.zeros(3))
    out = _one_cycle(ctrl, z, MotionCommand(REF, integral_load=paper_params.m))
    np.testing.assert_allclose(out.xi, xi_star(paper_params, cfg.gains, 0.0), rtol=1e-12)
    np.testing.assert_allclose(out.u_world, M.equilibrium_input(paper_params), atol=1e-6)
    half = _one_cycle(ctrl, z, MotionCommand(REF, integral_load=paper_params.m / 2))
    np.testing.assert_allclose(
        half.xi, np.array(xi_star(paper_params, cfg.gains, 0.0)) / 2, rtol=1e-12
    )


def test_integral_load_respects_the_integral_saturation(paper_params: SystemParams) -> None:
    cfg, _ = _controller(paper_params, 0.0, Saturations(i_z=10.0))
    ctrl = FlightController(
        cfg, (VehicleLimits(ThrustModel(80.0)), VehicleLimits(ThrustModel(120.0)))
    )
    z = _moved_equilibrium(paper_params, REF, np.zeros(3))
    out = _one_cycle(ctrl, z, MotionCommand(REF, integral_load=paper_params.m))
    # sigma(xi, 10) carries the weight: xi is the saturated preimage of eq. 15's value
    expected = xi_star_saturated(paper_params, cfg.gains, 0.0, 10.0)
    assert expected is not None
    np.testing.assert_allclose(out.xi, expected, rtol=1e-12)
    heavy = _one_cycle(ctrl, z, MotionCommand(REF, integral_load=10 * paper_params.m))
    assert max(abs(x) for x in heavy.xi) == pytest.approx(ctrl.xi_limit)


@pytest.mark.parametrize("moving", [False, True])
def test_the_float_cycle_equals_the_array_formulas(
    paper_params: SystemParams, moving: bool
) -> None:
    """step_setpoints / step_finish compute on floats (est.z_floats, control_law_floats,
    tensions_floats); they must give what the array forms give (est.z, control_law_tracking,
    M.tensions, force_to_setpoint on arrays), to rounding, with offsets, a scaled feedforward
    and the integral scale of the profile's phases."""
    from dataclasses import replace

    from flightapp import frames
    from flightapp.core.control import (
        ReferenceRates,
        control_law_tracking,
        vehicle_reference_positions,
    )
    from flightapp.flight.estimator import BodyEstimate, StateEstimate
    from flightapp.flight.setpoints import force_to_setpoint
    from tests.core.states import random_manifold_state

    rng = np.random.default_rng(5)
    for k in range(200):
        cfg, ctrl = _controller(paper_params, m_hat=paper_params.m * 0.8)
        z = random_manifold_state(rng, paper_params, speed=0.3, upward_cables=True)
        bodies = [
            BodyEstimate(
                z[sl].copy(),
                z[vl].copy(),
                frames.thrust_dir_yaw_to_rot(z[rl], float(rng.uniform(-3, 3))),
                0.0,
                True,
            )
            for sl, vl, rl in ((M.P, M.V, M.THR[0]), (M.P1, M.V1, M.THR[0]), (M.P2, M.V2, M.THR[1]))
        ]
        est = StateEstimate(
            0.5, bodies[0], (bodies[1], bodies[2]), z[M.N].copy(), z[M.W].copy(), True
        )
        ref = BarReference(tuple(rng.normal(0.0, 1.0, 3)), float(rng.uniform(-3.0, 3.0)))
        rates = (
            ReferenceRates(tuple(rng.normal(0, 0.3, 3)), tuple(rng.normal(0, 0.3, 3)), 0.2, 0.1)
            if moving
            else ReferenceRates()
        )
        zero = k % 4 == 0  # the shared zero offsets (skipped) and real ones
        offs = (rng.normal(0, 0.2, 3), rng.normal(0, 0.2, 3))
        cmd = MotionCommand(
            ref,
            offsets=(ZERO3, ZERO3) if zero else offs,
            offset_rates=(ZERO3, ZERO3) if zero else (offs[1], offs[0]),
            load_fraction=1.0 if zero else float(rng.uniform(0.0, 1.0)),
            integral_scale=float(rng.uniform(0.0, 1.0)),
            yaw_hold=(0.3, -1.0),
            reference_rates=rates,
        )
        ctrl.xi = [float(x) for x in rng.normal(0.0, 0.1, 2)]
        out = ctrl.step(0.5, est, cmd)
        # the array forms
        zw = est.z((ctrl.xi[0], ctrl.xi[1]))
        np.testing.assert_array_equal(zw[M.P1], z[M.P1])
        zl = zw.copy()
        for i in (0, 1):
            zl[M.POS[i]] -= cmd.offsets[i]
            zl[M.VEL[i]] -= cmd.offset_rates[i]
            zl[M.XI[i]] = ctrl.xi[i] * cmd.integral_scale
        law = control_law_tracking(
            zl, ref, rates, replace(cfg, m_hat=cfg.m_hat * cmd.load_fraction)
        )
        np.testing.assert_allclose(out.u_world, law.u_world, rtol=1e-13, atol=1e-12)
        assert out.saturation == law.saturation
        np.testing.assert_allclose(
            out.tensions, M.tensions(zw, law.u_world, paper_params), rtol=1e-12, atol=1e-9
        )
        targets = vehicle_reference_positions(paper_params, ref)
        for i in (0, 1):
            q = M.cable_vector(zw, paper_params, i)
            assert out.cable_length_measured[i] == pytest.approx(float(np.sqrt(q @ q)), rel=1e-14)
            verr = float(np.linalg.norm(zw[M.POS[i]] - targets[i] - cmd.offsets[i]))
            assert out.vehicle_errors[i] == pytest.approx(verr, rel=1e-12, abs=1e-15)
            lim = ctrl.limits[i]
            yaw = (0.3, -1.0)[i]
            r = est.vehicles[i].rotation[:, 2]
            sp = force_to_setpoint(law.u(i), r, yaw, lim.thrust_model, lim.max_tilt)
            got = out.setpoints[i]
            np.testing.assert_allclose(got.q_ned_frd, sp.q_ned_frd, rtol=0, atol=1e-12)
            assert got.thrust == pytest.approx(sp.thrust, rel=1e-12)
            assert (got.tilt_limited, got.thrust_saturated) == (
                sp.tilt_limited,
                sp.thrust_saturated,
            )
        np.testing.assert_array_equal(out.position_error, zw[M.P] - np.asarray(ref.position))
