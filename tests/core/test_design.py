"""Gain design (flightapp.core.design): the plan-move responses against an independent linear
simulation, the constraints, and a seeded, repeatable search that improves the margin."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from flightapp.core import model as M
from flightapp.core.analysis import closed_loop_jacobian
from flightapp.core.control import control_law_local
from flightapp.core.design import (
    PENALTY,
    DesignProblem,
    PlanMove,
    bounds_for,
    design,
    evaluate,
    expm_batch,
)
from flightapp.core.gains import design_gains
from flightapp.core.linearize import complex_step_jacobian, tangent_basis
from flightapp.core.params import BaseGains, ControllerConfig, Saturations
from tests.conftest import paper_system

SHIPPED = BaseGains(k_r=5.0, kp_x=2.0, kd_x=3.0, kp_y=2.0, kd_y=3.0, kp_psi=0.5, kd_psi=0.0,
                    kp_z=3.0, kd_z=3.0, ki_z=1.0)
MAX_THRUST = (58.0, 84.0)


def _problem(**kw: object) -> DesignProblem:
    p = paper_system()
    args: dict[str, object] = {"params": p, "m_hat": p.m, "start": SHIPPED, "bounds": bounds_for(SHIPPED),
                               "max_thrust_n": MAX_THRUST}
    args.update(kw)
    return DesignProblem(**args)  # type: ignore[arg-type]


def test_expm_batch_equals_scipy() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(6, 24, 24)) * np.array([0.05, 0.3, 1.0, 3.0, 8.0, 0.0])[:, None, None]
    for k in range(X.shape[0]):
        ref = expm(X[k])
        assert np.abs(expm_batch(X[k : k + 1])[0] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


def _reference_peak(
    base: BaseGains, mv: PlanMove, dt: float = 0.01
) -> tuple[float, float, float, float, float]:
    """Peak |u_i| and overshoot (m, deg) of a plan move, independently: the full 32-state Jacobian of core.analysis, the
    input Jacobian by complex step of core.control, scipy's expm, a finer step."""
    p = paper_system()
    gains = design_gains(p, base)
    A, F = closed_loop_jacobian(p, gains, p.m)
    T = tangent_basis(F)
    cfg = ControllerConfig(params=p, gains=gains, m_hat=p.m)
    z0 = M.equilibrium_state(p)
    K = complex_step_jacobian(lambda z: control_law_local(z, cfg), z0)
    u0 = control_law_local(z0, cfg)
    E = np.zeros((32, 4))
    for k in range(3):
        E[[k, 6 + k, 9 + k], k] = 1.0
    E[4, 3], E[7, 3], E[10, 3] = 1.0, p.d1, p.d2
    delta = np.array([*mv.dp, mv.dyaw])
    Ar = T.T @ A @ T
    Phi = expm(Ar * dt)
    c = T.T @ E
    x = c @ (-delta)
    peak = np.zeros(2)
    over_m = over_deg = settle = 0.0
    dp = np.array(mv.dp)
    along = dp / np.linalg.norm(dp) if np.any(dp) else np.zeros(3)
    for k in range(int((mv.transition_time + 6.0) / dt)):
        t = (k + 0.5) * dt
        s = min(1.0, t / mv.transition_time) if mv.transition_time > 0 else 1.0
        r = (s**3 * (10 - 15 * s + 6 * s * s) - 1.0) * delta
        u = u0 + K @ (T @ x - E @ r)
        peak = np.maximum(peak, [np.linalg.norm(u[:3]), np.linalg.norm(u[3:])])
        if k * dt >= mv.transition_time:
            err = T @ x - E @ r
            over_m = max(over_m, float(err[0:3] @ along))
            over_deg = max(over_deg, math.degrees(float(np.sign(mv.dyaw) * err[4])))
            if np.linalg.norm(err[0:3]) > 0.02 or abs(math.degrees(err[4])) > 1.0:
                settle = (k + 1) * dt - mv.transition_time
        x = Phi @ x - (Phi - np.eye(24)) @ c @ r
    return float(peak[0]), float(peak[1]), over_m, over_deg, settle


# a faster design (the first one, before the overshoot limit): 1.8 cm overshoot flown in SITL
FAST = BaseGains(k_r=5.0, kp_x=3.103, kd_x=3.351, kp_y=3.231, kd_y=3.415, kp_psi=0.3239,
                 kd_psi=0.01375, kp_z=4.64, kd_z=3.555, ki_z=2.304)


@pytest.mark.parametrize("base", [SHIPPED, FAST])
@pytest.mark.parametrize("mv", [PlanMove((0.5, 0.0, 0.0), 0.0, 3.0), PlanMove((0.0, 0.0, 0.0), -math.pi / 2, 6.0),
                                PlanMove((0.0, 0.3, 0.2), 0.0, 0.0)])
def test_plan_move_peaks_match_an_independent_simulation(mv: PlanMove, base: BaseGains) -> None:
    ev = evaluate(_problem(moves=(mv,)), [base])[0]
    ref = _reference_peak(base, mv)
    got = (ev.peak_thrust_fraction[0] * MAX_THRUST[0], ev.peak_thrust_fraction[1] * MAX_THRUST[1])
    # the design samples at 0.1 s, the reference at 0.01 s: the peaks agree to the sampling
    assert got == pytest.approx(ref[:2], rel=0.01)
    # a step's fast first swing is sampled coarsely at 0.1 s: 10 % there, 0.5 mm for the min-jerk moves
    if mv.transition_time == 0:
        assert ev.overshoot_m == pytest.approx(ref[2], rel=0.1)
    else:
        assert ev.overshoot_m == pytest.approx(ref[2], abs=5e-4)
    assert ev.overshoot_deg == pytest.approx(ref[3], abs=0.02)
    assert ev.settling_s[0] == pytest.approx(ref[4], abs=0.11)  # sampled at 0.1 s
    hover = (2.22 + 0.74) * 9.80665
    assert got[0] > hover  # the move does ask for more than hover
    if base is FAST and mv.dp[0] == 0.5:
        assert ev.overshoot_m == pytest.approx(0.0175, abs=1e-3)  # SITL: 1.8 cm (docs/design.md)


def test_constraints_are_measured() -> None:
    # damping: the shipped gains have a mode at zeta ~ 0.15 < 0.2
    ev = evaluate(_problem(min_damping=0.2), [SHIPPED])[0]
    assert ev.min_damping == pytest.approx(0.1475, abs=1e-3)
    assert ev.violation == pytest.approx(0.2 - ev.min_damping, abs=1e-12)
    assert ev.objective == pytest.approx(ev.margin + PENALTY * ev.violation)
    # positivity after eqs. 30, 33, 35: a small base kp_y leaves the Tarot's kp_y negative
    low = replace(SHIPPED, kp_y=0.3)
    assert design_gains(paper_system(), low)[1].kp_y < 0
    assert "kp_y^2" in evaluate(_problem(), [low])[0].negative_gains
    # overshoot: the fast design passes the x target by 1.75 cm, over a 1 cm limit by 75 %
    over = evaluate(_problem(min_damping=0.0, max_overshoot_m=0.01, moves=(PlanMove((0.5, 0, 0), 0.0, 3.0),)),
                    [FAST])[0]
    assert over.violation == pytest.approx(over.overshoot_m / 0.01 - 1.0, rel=1e-9)
    assert over.violation == pytest.approx(0.75, abs=0.1)
    # eq. 14 level: a 0.5 m step against p_x = 0.1 m saturates; the ratio says by how much
    sat = evaluate(_problem(saturations=Saturations(p_x=0.1), moves=(PlanMove((0.5, 0, 0), 0.0, 0.0),)),
                   [SHIPPED])[0]
    assert sat.peak_saturation_ratio == pytest.approx(5.0, rel=0.05)  # the step's initial error
    assert sat.violation > 3.9
    # thrust: a limit below the hover share is violated
    weak = evaluate(_problem(max_thrust_fraction=0.3, moves=(PlanMove((0.1, 0, 0), 0.0, 3.0),)), [SHIPPED])[0]
    assert weak.peak_thrust_fraction[0] > 0.3
    assert not weak.feasible


@pytest.mark.timeout(300)
def test_design_improves_the_margin_within_bounds_and_is_repeatable() -> None:
    # damping floor 0.1: the shipped gains (zeta 0.147) are feasible, so the margin itself must improve
    # (settling and overshoot limits lifted here: this is about the search, not the limits)
    prob = _problem(moves=(PlanMove((0.5, 0, 0), 0.0, 3.0),), min_damping=0.1, maxiter=8, popsize=6,
                    local_maxfev=200, max_settling_s=(10.0,), max_overshoot_m=0.05)
    r = design(prob)
    assert r.after.feasible
    assert r.after.margin < r.before.margin - 0.03  # a short search (8 generations) already gains
    assert r.after.objective < r.before.objective
    lo = np.array([b[0] for b in prob.bounds])
    hi = np.array([b[1] for b in prob.bounds])
    x = np.array([getattr(r.after.base, n) for n in ("k_r", "kp_x", "kd_x", "kp_y", "kd_y", "kp_psi",
                                                     "kd_psi", "kp_z", "kd_z", "ki_z")])
    assert np.all(x >= lo - 1e-12)
    assert np.all(x <= hi + 1e-12)
    assert r.after.base.k_r == SHIPPED.k_r  # fixed by default: the autopilot's bandwidth
    assert design(prob) == r  # same seed, same gains


@pytest.mark.timeout(300)
def test_design_settles_the_plan_at_least_as_fast_as_the_start_gains() -> None:
    prob = _problem(moves=(PlanMove((0.5, 0, 0), 0.0, 3.0), PlanMove((0, 0, 0), -math.pi / 2, 6.0)),
                    min_damping=0.1, max_overshoot_m=0.05, maxiter=4, popsize=6, local_maxfev=100)
    assert prob.max_settling_s is None  # default: the start gains' own settling is the limit
    r = design(prob)
    assert r.after.feasible
    assert all(a <= b + 1e-12 for a, b in zip(r.after.settling_s, r.before.settling_s, strict=True))
    assert r.before.settling_s == pytest.approx((2.5, 1.0), abs=0.11)
