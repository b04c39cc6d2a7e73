"""The SITL physics against the paper's model (core.model.vector_field) and its own claims: slack
cables, re-tensioning, ground contact, actuators, disturbances, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flightapp.core import control as C
from flightapp.core import model as M
from flightapp.core.params import BarReference, ControllerConfig, SystemParams
from flightapp.frames import thrust_dir_yaw_to_rot
from flightapp.sim.interfaces import ActuatorCommand
from flightapp.sim.physics import (
    Body,
    CableBreak,
    GroundConfig,
    Gust,
    Impulse,
    TurbulenceConfig,
    World,
    WorldConfig,
    default_world_config,
    hover_state,
    yaw_of_attitude,
)
from tests.core.test_control import G1, G2, SATS


def _air_config(params: SystemParams) -> WorldConfig:
    return dataclasses.replace(default_world_config(params), ground=GroundConfig(enabled=False))


def _perturbed_state(params: SystemParams) -> np.ndarray:
    """A state on Z (eq. 3) away from z*: bar rotating, vehicles moving, r1 tilted."""
    z = M.equilibrium_state(params)
    n = z[M.N]
    w = np.array([0.1, 0.3, 0.2])
    z[M.W] = w - (w @ n) * n
    bar_pt = [z[M.V] + params.vehicles[i].d * np.cross(z[M.W], n) for i in (0, 1)]
    z[M.V1] = bar_pt[0] + np.array([0.3, 0.1, 0.0])
    z[M.V2] = bar_pt[1] + np.array([0.0, -0.2, 0.0])
    r1 = np.array([0.1, 0.0, 1.0])
    z[M.R1] = r1 / np.linalg.norm(r1)
    z[M.XI1], z[M.XI2] = 0.2, -0.1
    assert np.max(np.abs(M.constraints(z, params))) < 1e-14
    return z


def _run_against_core(
    params: SystemParams, z0: np.ndarray, u: np.ndarray, dt: float, t_end: float
) -> tuple[float, float]:
    cfg = _air_config(params)
    att = M.AttitudeLoop(cfg.vehicles[0].k_r, cfg.vehicles[1].k_r)
    sol = solve_ivp(
        lambda _t, z: M.vector_field(z, u, params, att),
        (0.0, t_end),
        z0,
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    w = World(cfg, z0)
    w.command_force(0, u[0:3])
    w.command_force(1, u[3:6])
    err = 0.0
    drift = 0.0
    every = round(0.01 / dt)
    for k in range(round(t_end / dt)):
        w.step(dt)
        if k % every == 0:
            z = w.state_z()
            err = max(err, float(np.max(np.abs(z - sol.sol(w.t)))))
            drift = max(drift, float(np.max(np.abs(M.constraints(z, params)))))
    assert w.cable_taut() == (True, True)
    return err, drift


def test_hover_equilibrium_is_a_fixed_point(paper_params: SystemParams) -> None:
    cfg = dataclasses.replace(_air_config(paper_params), xi_ref_heights=(paper_params.l1, paper_params.l2))
    z0 = M.equilibrium_state(paper_params)
    w = World(cfg, z0)
    u = M.equilibrium_input(paper_params)
    w.command_force(0, u[0:3])
    w.command_force(1, u[3:6])
    w.run(5.0)
    assert np.max(np.abs(w.state_z() - z0)) < 1e-9
    np.testing.assert_allclose(w.tensions(), M.tension_at_equilibrium(paper_params), rtol=1e-12)


def test_tensions_equal_the_core_closed_form(
    paper_params: SystemParams, rng: np.random.Generator
) -> None:
    """On Z with ideal input u and only gravity, the tension solve is the paper's formula."""
    from tests.core.states import random_manifold_state

    cfg = _air_config(paper_params)
    for _ in range(20):
        z = random_manifold_state(rng, paper_params, upward_cables=True)
        u = rng.normal(size=6) * 5 + np.array([0, 0, 30.0, 0, 0, 40.0])
        w = World(cfg, z)
        w.command_force(0, u[0:3])
        w.command_force(1, u[3:6])
        T_core = M.tensions(z, u, paper_params)
        if np.any(T_core < 0):
            continue  # the world would (rightly) slacken that cable
        w.step()
        np.testing.assert_allclose(w.tensions(), T_core, rtol=1e-10, atol=1e-10)


def test_taut_flight_matches_core_vector_field_first_order(paper_params: SystemParams) -> None:
    """Same trajectory as solve_ivp on core.model.vector_field (eqs. 6-8, r_i dynamics of eq. 7),
    constant u not aligned with r_i; semi-implicit Euler converges at first order in dt."""
    z0 = _perturbed_state(paper_params)
    u = M.equilibrium_input(paper_params) + np.array([1.0, 0.5, 0.3, -0.4, 0.2, -0.5])
    err_1ms, drift_1ms = _run_against_core(paper_params, z0, u, 1e-3, 4.0)
    err_02ms, drift_02ms = _run_against_core(paper_params, z0, u, 2e-4, 4.0)
    assert err_1ms < 2e-3
    assert err_02ms < err_1ms / 4  # ~5x for first order
    assert max(drift_1ms, drift_02ms) < 1e-12


def test_constraint_drift_over_20s_closed_loop(paper_params: SystemParams) -> None:
    """20 s of the paper's closed loop (saturated law of eq. 14) from a perturbed state: f(z) of
    eq. 4 stays below 1e-6 (in fact at round-off) and the flight stays bounded (these test gains
    converge slowly; convergence itself is the core's business)."""
    cfg = dataclasses.replace(_air_config(paper_params), xi_ref_heights=(paper_params.l1, paper_params.l2))
    w = World(cfg, _perturbed_state(paper_params))
    ccfg = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m, saturations=SATS)
    ref = BarReference()
    drift = 0.0
    for k in range(20_000):
        if k % 4 == 0:
            z = w.state_z()
            drift = max(drift, float(np.max(np.abs(M.constraints(z, paper_params)))))
            out = C.control_law(z, ref, ccfg)
            w.command_force(0, out.u(0))
            w.command_force(1, out.u(1))
        w.step()
    assert drift < 1e-6
    assert drift < 1e-12
    bar = w.bar_truth()
    assert np.linalg.norm(bar.position) < 0.5
    assert w.cable_taut() == (True, True)


def test_impulse_towards_bar_slackens_cable_then_inelastic_retension(
    paper_params: SystemParams,
) -> None:
    cfg = _air_config(paper_params)
    z0 = hover_state(paper_params)
    w = World(cfg, z0)
    u = M.equilibrium_input(paper_params)
    w.command_force(0, u[0:3])
    w.command_force(1, u[3:6])
    w.run(0.1)
    e_before = M.kinetic_energy(w.state_z(), paper_params) + M.potential_energy(
        w.state_z(), paper_params
    )
    w.apply_impulse(Body.VEHICLE1, (0.0, 0.0, -2.0))  # 0.9 m/s down, towards the bar
    assert w.cable_taut() == (False, True)
    slack_steps = 0
    was_slack = True
    e_retension = None
    for _ in range(3000):
        w.step()
        if not w.cable_taut()[0]:
            slack_steps += 1
            assert w.tensions()[0] == 0.0
        elif was_slack:
            was_slack = False
            z = w.state_z()
            e_retension = M.kinetic_energy(z, paper_params) + M.potential_energy(z, paper_params)
    assert slack_steps > 50  # free flight of the attachment for a while
    assert not was_slack  # and it caught again
    z = w.state_z()
    q = M.cable_vector(z, paper_params, 0)
    assert abs(np.linalg.norm(q) - paper_params.l1) < 1e-12
    # inelastic: the catch does not create energy (thrust work during the slack phase aside, the
    # ideal input does ~no net work here; allow a small margin)
    assert e_retension is not None
    assert e_retension < e_before + 2.0 * 0.9**2 / 2 * paper_params.m1 / paper_params.m1 + 0.5


def test_cable_break_releases_vehicle_and_bar(paper_params: SystemParams) -> None:
    cfg = _air_config(paper_params)
    w = World(cfg, hover_state(paper_params), disturbances=[CableBreak(t=0.5, cable=0)])
    u = M.equilibrium_input(paper_params)
    w.command_force(0, u[0:3])
    w.command_force(1, u[3:6])
    w.run(0.5)
    assert w.cable_taut() == (True, True)
    w.run(0.3)
    assert w.cable_broken() == (True, False)
    assert w.tensions()[0] == 0.0
    # vehicle 1 keeps its share of the bar's weight as excess thrust: it accelerates up
    t1 = M.tension_at_equilibrium(paper_params)[0]
    v1 = w.vehicle_truth(0).velocity
    assert v1[2] == pytest.approx(t1 / paper_params.m1 * 0.3, rel=0.02)


def test_bar_and_vehicles_rest_on_the_ground(paper_params: SystemParams) -> None:
    w = World(default_world_config(paper_params))
    w.run(3.0)
    bar = w.bar_truth()
    assert bar.on_ground
    assert w.vehicle_on_ground(0)
    assert w.vehicle_on_ground(1)
    assert w.cable_taut() == (False, False)
    assert np.linalg.norm(bar.velocity) < 1e-6
    sink = paper_params.g / (2 * math.pi * 50.0) ** 2  # static penetration of the penalty contact
    assert bar.position[2] == pytest.approx(-sink, rel=1e-3)
    assert abs(bar.position[0]) < 1e-9
    np.testing.assert_allclose(bar.axis, [1.0, 0.0, 0.0], atol=1e-12)
    assert w.vehicle_truth(0).thrust_n == 0.0


@pytest.mark.parametrize(("force_frac", "slides"), [(0.5, False), (1.5, True)])
def test_bar_ground_friction(paper_params: SystemParams, force_frac: float, slides: bool) -> None:
    mu = 0.6
    fmax = mu * paper_params.m * paper_params.g
    cfg = default_world_config(paper_params)
    # (0.5 s of sliding at 2.9 m/s^2 stays short of the cables' reach of the vehicles' positions)
    w = World(cfg, disturbances=[Gust(t=0.5, duration=0.5, body=Body.BAR, force_n=(force_frac * fmax, 0, 0))])
    w.run(0.999)
    v = w.bar_truth().velocity[0]
    assert w.cable_taut() == (False, False)
    if slides:
        expected = (force_frac * fmax - fmax) / paper_params.m * 0.5
        assert v == pytest.approx(expected, rel=0.01)
    else:
        assert abs(v) < 1e-9  # stiction: impulse-based Coulomb friction, no creep
        assert abs(w.bar_truth().position[0]) < 1e-9


def test_lift_off_hover_and_landing_closed_loop(paper_params: SystemParams) -> None:
    """Bar on the ground, cables slack -> the paper's law lifts it (cables catch, bar leaves the
    ground), hovers it, then a reference below ground lands it while the vehicles stay airborne."""
    H = 1.0
    cfg = dataclasses.replace(
        default_world_config(paper_params), xi_ref_heights=(H + paper_params.l1, H + paper_params.l2)
    )
    w = World(cfg)
    ccfg = ControllerConfig(paper_params, (G1, G2), m_hat=paper_params.m, saturations=SATS)

    def fly(ref: BarReference, seconds: float) -> None:
        for k in range(round(seconds / 1e-3)):
            if k % 4 == 0:
                out = C.control_law(w.state_z(), ref, ccfg)
                w.command_force(0, out.u(0))
                w.command_force(1, out.u(1))
            w.step()

    assert w.bar_on_ground()
    fly(BarReference((0, 0, H)), 25.0)
    assert not w.bar_on_ground()
    assert w.cable_taut() == (True, True)
    assert w.bar_truth().position[2] == pytest.approx(H, abs=0.1)
    w.set_xi_ref_heights(paper_params.l1 - 0.3, paper_params.l2 - 0.3)
    fly(BarReference((0, 0, -0.3)), 15.0)
    assert w.bar_on_ground()
    assert not w.vehicle_on_ground(0)
    assert not w.vehicle_on_ground(1)


def _free_vehicle_world(params: SystemParams) -> World:
    cfg = _air_config(params)
    w = World(cfg, hover_state(params, (0, 0, 10.0)))
    w.break_cable(0)
    w.break_cable(1)
    return w


def test_port_attitude_loop_eq7_yaw_and_motor_lag(paper_params: SystemParams) -> None:
    w = _free_vehicle_world(paper_params)
    vc = w.cfg.vehicles[0]
    port = w.vehicle_port(0)
    theta0 = 0.4
    rd = np.array([math.sin(theta0), 0.0, math.cos(theta0)])
    R_cmd = thrust_dir_yaw_to_rot(rd, 0.5)
    assert yaw_of_attitude(R_cmd) == pytest.approx(0.5, abs=1e-12)
    port.command(ActuatorCommand(armed=True, attitude=R_cmd, throttle=0.5))
    f0 = w.vehicle_truth(0).thrust_n
    f_cmd = vc.thrust.force(0.5)
    w.run(vc.motor_tau)
    tr = port.truth()
    assert tr.thrust_n - f0 == pytest.approx((f_cmd - f0) * (1 - math.exp(-1)), rel=0.02)
    w.run(0.3 - vc.motor_tau)
    tr = port.truth()
    # eq. 7: theta' = -k_r sin(theta) => tan(theta/2) = tan(theta0/2) exp(-k_r t)
    theta = math.acos(float(np.clip(tr.attitude[:, 2] @ rd, -1, 1)))
    expected = 2 * math.atan(math.tan(theta0 / 2) * math.exp(-vc.k_r * 0.3))
    assert theta == pytest.approx(expected, rel=0.02)
    assert yaw_of_attitude(tr.attitude) == pytest.approx(0.5 * (1 - math.exp(-vc.k_yaw * 0.3)), rel=0.02)
    # body rates: compare with a finite difference of the attitude
    R0 = port.truth().attitude
    w.step(1e-4)
    R1 = port.truth().attitude
    Wfd = R0.T @ (R1 - R0) / 1e-4
    w_fd = np.array([Wfd[2, 1], Wfd[0, 2], Wfd[1, 0]])
    np.testing.assert_allclose(port.truth().angular_rate_body, w_fd, atol=2e-3)
    # limits and disarm
    port.command(ActuatorCommand(armed=True, attitude=R_cmd, throttle=3.0))
    w.run(0.5)
    assert port.truth().thrust_n == pytest.approx(vc.thrust.max_thrust, rel=1e-6)
    port.command(ActuatorCommand(armed=False, attitude=R_cmd, throttle=1.0))
    w.run(0.5)
    assert port.truth().thrust_n < 1e-6 * vc.thrust.max_thrust


def test_disarmed_vehicle_stays_on_ground_armed_takes_off(paper_params: SystemParams) -> None:
    w = World(default_world_config(paper_params))
    port = w.vehicle_port(1)
    level = np.eye(3)
    port.command(ActuatorCommand(armed=False, attitude=level, throttle=1.0))
    w.run(1.0)
    assert port.truth().on_ground
    assert port.truth().thrust_n == 0.0
    port.command(ActuatorCommand(armed=True, attitude=level, throttle=0.5))
    w.run(0.6)
    tr = port.truth()
    assert not tr.on_ground
    assert tr.position[2] > 0.1
    assert w.cable_taut() == (False, False)
    assert w.vehicle_on_ground(0)


def test_gust_and_impulse_on_a_free_bar(paper_params: SystemParams) -> None:
    w = _free_vehicle_world(paper_params)
    n = w.bar_truth().axis
    w.schedule(Gust(t=0.0, duration=0.2, body=Body.BAR, force_n=(3.0, 0.0, 0.0)))
    w.schedule(Impulse(t=0.1, body=Body.BAR, impulse_n_s=(0.0, 0.5, 0.0), at_d=0.8))
    w.run(0.3)
    bar = w.bar_truth()
    m, J = paper_params.m, paper_params.J
    assert bar.velocity[0] == pytest.approx(3.0 * 0.2 / m, rel=1e-9)
    assert bar.velocity[1] == pytest.approx(0.5 / m, rel=1e-9)
    assert bar.velocity[2] == pytest.approx(-paper_params.g * 0.3, rel=1e-9)
    np.testing.assert_allclose(bar.angular_velocity, 0.8 * np.cross(n, [0, 0.5, 0]) / J, rtol=1e-9)


def test_deterministic_for_a_seed(paper_params: SystemParams) -> None:
    def final(seed: int) -> np.ndarray:
        cfg = dataclasses.replace(
            _air_config(paper_params),
            seed=seed,
            turbulence=TurbulenceConfig(force_std_n={Body.BAR: 1.0, Body.VEHICLE2: 0.5}),
        )
        w = World(cfg, hover_state(paper_params))
        u = M.equilibrium_input(paper_params)
        w.command_force(0, u[0:3])
        w.command_force(1, u[3:6])
        w.run(1.0)
        return w.state_z()

    a, b, c = final(1), final(1), final(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_body_poses_and_truth_frames(paper_params: SystemParams) -> None:
    from flightapp.frames import quat_to_rot

    w = World(_air_config(paper_params), hover_state(paper_params))
    poses = w.body_poses()
    assert [p.name for p in poses] == ["bar", "vehicle1", "vehicle2"]
    np.testing.assert_allclose(quat_to_rot(np.array(poses[0].quaternion))[:, 0], w.bar_truth().axis)
    np.testing.assert_allclose(quat_to_rot(np.array(poses[1].quaternion)), w.vehicle_truth(0).attitude, atol=1e-12)
    assert w.bar_truth().attitude[2, 2] == pytest.approx(1.0)
