"""Base-gain design (`flightapp design`): maximize the stability margin under the mission's limits.

Decision variables: the ten base gains of section VI within bounds (a gain whose bounds are equal
is fixed: by default k_r, the autopilot's attitude bandwidth of eq. 7, which the lab measures rather
than chooses). Per-vehicle gains follow from eqs. 30, 33, 35 (corrected).

Objective (minimized): the margin, i.e. the largest real part of the 24 eigenvalues of the
linearization (eq. 16, xi* of eq. 15) [1/s], plus PENALTY times the sum of the constraint violations:
  - damping floor: every mode's damping ratio -Re/|lambda| >= min_damping;
  - positivity: every per-vehicle gain the law needs positive is > 0 (k_r, kp_*, kd_x, kd_y, kp_z,
    kd_z, ki_z; eqs. 30, 33, 35 applied: the offsets can drive one vehicle's gain negative);
  - eq. 14 not reached: on the mission's own plan moves, the peak of each saturated channel's
    argument (position error, velocity, yaw rate, integral) stays below its level s;
  - thrust: the peak force |u_i| of each vehicle on the plan moves stays below
    max_thrust_fraction x its maximum thrust (the headroom preflight keeps above hover);
  - settling: after each plan move's transition the bar is within 2 cm and 1 deg of the
    reference at least as soon as with the config's gains (max_settling_s, default: theirs);
  - overshoot: after each plan move's transition the bar passes its target by at most
    max_overshoot_m along the move and max_overshoot_deg in a turn's sense (the linear model
    predicts the SITL overshoot: 1.75 cm linear vs 1.8 cm flown for a design without this limit,
    docs/design.md).
The plan moves are evaluated on the linear closed loop: in the tangent coordinates x of the
manifold, x' = A_r (x - c r(t)) with c = T^T dz*/dr (the equilibrium moves with the reference r),
integrated exactly for a piecewise-constant r (x_{k+1} = Phi x_k - (Phi - I) c r_k, Phi = e^{A_r dt})
with r the plan's min-jerk (or step) transition. A peak estimate: the law of eq. 14 is nonlinear and
the plan's large turns are not small perturbations.

Method: scipy.optimize.differential_evolution (global, seeded, all candidates of a generation in
one batched linearization), then a bounded Powell search from its best point (local refinement).
The same problem and seed give the same gains.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.batch import (
    GAIN_ORDER,
    ParamBatch,
    constraint_jacobians,
    designed_gain_arrays,
    jacobians,
    spectra_of,
)
from flightapp.core.linearize import tangent_basis
from flightapp.core.params import BaseGains, Saturations, SystemParams

FloatArray = NDArray[np.float64]
PENALTY = 1000.0  # [1/s] per unit of violation: any violation outweighs any margin at stake
TIGHTEN = 0.03  # the search's limits are this fraction inside the real ones (see design)
POSITIVE_GAINS = ("k_r", "kp_x", "kd_x", "kp_y", "kd_y", "kp_z", "kd_z", "ki_z")
DT = 0.1  # [s] step of the plan-move responses (exact discretization; peaks sampled at 10 Hz)
SETTLE = 6.0  # [s] simulated after each transition ends
SETTLE_BAND_M, SETTLE_BAND_DEG = 0.02, 1.0  # settled: within 2 cm and 1 deg of the reference

# Default bounds (SI: kp [1/s^2], kd [1/s], ki_z [1/s^3]); k_r defaults to fixed at the config's value
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "kp_x": (0.2, 4.0),
    "kd_x": (0.2, 5.0),
    "kp_y": (0.2, 4.0),
    "kd_y": (0.2, 5.0),
    "kp_psi": (0.0, 2.0),
    "kd_psi": (0.0, 1.0),
    "kp_z": (0.5, 6.0),
    "kd_z": (0.5, 6.0),
    "ki_z": (0.05, 3.0),
}


@dataclass(frozen=True, slots=True)
class PlanMove:
    """One change of the bar reference, in the frame of the new reference (Remark 1)."""

    dp: tuple[float, float, float]  # [m]
    dyaw: float  # [rad]
    transition_time: float  # [s]; 0: a step
    label: str = ""


@dataclass(frozen=True, slots=True)
class DesignProblem:
    params: SystemParams
    m_hat: float
    start: BaseGains  # the config's gains: the fixed ones and the "before" of the report
    bounds: tuple[tuple[float, float], ...]  # per gain in GAIN_ORDER
    min_damping: float = 0.1
    max_thrust_n: tuple[float, float] | None = None
    max_thrust_fraction: float = 1.0
    max_overshoot_m: float = 0.001  # past the target after a plan move's transition [m]
    max_overshoot_deg: float = 0.05  # past the target heading after a turn [deg]
    # per plan move: settling time limit [s] (to SETTLE_BAND_M / _DEG after the transition); None:
    # free. design() sets it to the config gains' own, so the plan settles at least as fast
    max_settling_s: tuple[float, ...] | None = None
    saturations: Saturations = field(default_factory=Saturations)
    moves: tuple[PlanMove, ...] = ()
    seed: int = 0
    maxiter: int = 60
    popsize: int = 12
    local_maxfev: int = 1500  # evaluations of the local refinement


def bounds_for(
    start: BaseGains, given: dict[str, tuple[float, float]] | None = None
) -> tuple[tuple[float, float], ...]:
    """Bounds per gain in GAIN_ORDER: the given ones, else DEFAULT_BOUNDS (k_r: fixed at start)."""
    given = given or {}
    out = []
    for n in GAIN_ORDER:
        v = float(getattr(start, n))
        out.append(given.get(n, DEFAULT_BOUNDS.get(n, (v, v))))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Evaluation:
    """One base gain set judged by the design's objective and constraints."""

    base: BaseGains
    margin: float  # largest Re of the 24 eigenvalues [1/s]
    min_damping: float  # smallest damping ratio of the 24 modes
    negative_gains: tuple[str, ...]  # per-vehicle gains <= 0 that must be positive ("kp_x^2")
    peak_thrust_fraction: tuple[float, float]  # peak |u_i| / max thrust on the plan moves
    peak_saturation_ratio: float  # max over saturated channels of peak |argument| / level (0: none)
    overshoot_m: float  # largest overshoot past a plan move's target after its transition [m]
    overshoot_deg: float  # the same for the heading after a turn [deg]
    settling_s: tuple[
        float, ...
    ]  # per plan move, to SETTLE_BAND_M and _DEG after the transition [s]
    violation: float
    objective: float

    @property
    def feasible(self) -> bool:
        return self.violation <= 0.0


@dataclass(frozen=True, slots=True)
class DesignResult:
    before: Evaluation
    after: Evaluation
    evaluations: int
    global_iterations: int
    message: str


def _vector(b: BaseGains) -> FloatArray:
    return np.array([float(getattr(b, n)) for n in GAIN_ORDER])


def _base(x: Sequence[float] | FloatArray) -> BaseGains:
    return BaseGains(**{n: float(v) for n, v in zip(GAIN_ORDER, x, strict=True)})


def _reference_directions(params: SystemParams) -> FloatArray:
    """dz*/dr (32, 4) for r = (p_x, p_y, p_z, yaw) of the bar reference, at z* (eq. 10)."""
    E = np.zeros((M.STATE_DIM, 4))
    for k in range(3):
        E[[k, 6 + k, 9 + k], k] = 1.0
    E[4, 3] = 1.0  # n = (cos, sin, 0): dn/dyaw = e2
    E[7, 3], E[10, 3] = params.d1, params.d2  # p_i = d_i n + l_i e3
    return E


def _input_rows(params: SystemParams, G: FloatArray) -> FloatArray:
    """K = du^cl/dz (B, 6, 32) of eq. 13 (linear in the state)."""
    K = np.zeros((G.shape[0], 6, M.STATE_DIM))
    for i, vp in enumerate(params.vehicles):
        g = {n: G[:, i, j] for j, n in enumerate(GAIN_ORDER)}
        mi, o, ov, r = vp.mass, 6 + 3 * i, 18 + 3 * i, 3 * i
        K[:, r, o], K[:, r, ov] = -mi * g["kp_x"], -mi * g["kd_x"]
        K[:, r + 1, o + 1], K[:, r + 1, ov + 1] = -mi * g["kp_y"], -mi * g["kd_y"]
        K[:, r + 1, 4] = -mi * vp.d * vp.cable_length * g["kp_psi"]
        K[:, r + 1, 17] = -mi * vp.d * vp.cable_length * g["kd_psi"]
        K[:, r + 2, o + 2], K[:, r + 2, ov + 2] = -mi * g["kp_z"], -mi * g["kd_z"]
        K[:, r + 2, 30 + i] = -mi * g["ki_z"]
    return K


def _move_profile(mv: PlanMove) -> FloatArray:
    """r(t) (n, 4) sampled at DT: the min-jerk (or step) transition, then SETTLE s at the target."""
    n = math.ceil((mv.transition_time + SETTLE) / DT)
    t = (np.arange(n) + 0.5) * DT
    if mv.transition_time > 0:
        s = np.clip(t / mv.transition_time, 0.0, 1.0)
        shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    else:
        shape = np.ones(n)
    # r is the reference relative to the final pose: from -delta to 0
    delta = np.array([*mv.dp, mv.dyaw])
    return np.asarray((shape[:, None] - 1.0) * delta[None, :], dtype=np.float64)


def expm_batch(X: FloatArray, order: int = 14) -> FloatArray:
    """e^X for a stack (B, n, n): scaling and squaring of a Taylor series, batched matmuls (scipy's
    expm on a stack runs one matrix at a time, ~25 ms each here)."""
    norm = float(np.max(np.abs(X).sum(axis=2))) if X.size else 0.0
    sq = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    Y = X / 2.0**sq
    eye = np.broadcast_to(np.eye(X.shape[-1]), X.shape)
    E = eye + Y / order
    for k in range(order - 1, 0, -1):  # Horner: I + Y/1 (I + Y/2 (I + ...))
        E = eye + (Y @ E) / k
    for _ in range(sq):
        E = E @ E
    return np.asarray(E, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class MovePeaks:
    """Per candidate, over the plan moves of the linear closed loop."""

    thrust: FloatArray  # (B, 2) peak |u_i| [N]
    saturation: FloatArray  # (B,) peak |argument| / level over the saturated channels
    overshoot_m: FloatArray  # (B,) past the target along the move, after the transition [m]
    overshoot_rad: FloatArray  # (B,) past the target heading in the turn's sense [rad]
    settling: FloatArray  # (B, moves) [s]; SETTLE when still outside the band at the horizon


def _peaks(problem: DesignProblem, A: FloatArray, G: FloatArray) -> MovePeaks:
    """Peak thrust, saturation ratio and overshoot of each candidate over the plan moves.

    The state starts at the old equilibrium (= the new one displaced by -delta) and follows the
    linear closed loop while the reference moves to the new pose."""
    p = problem.params
    B = A.shape[0]
    T = tangent_basis(constraint_jacobians(ParamBatch.repeat(p, problem.m_hat, 1))[0])
    Ar = np.einsum("ji,bjk,kl->bil", T, A, T)
    E = _reference_directions(p)
    c = T.T @ E  # (24, 4)
    Phi = expm_batch(Ar * DT)
    Gam = np.einsum("bij,jk->bik", Phi - np.eye(Ar.shape[1]), c)  # (B, 24, 4)
    K = _input_rows(p, G)
    KT, KE = K @ T, K @ E  # (B, 6, 24), (B, 6, 4)
    d1, d2 = p.d1, p.d2
    hover = np.array([(p.m1 + p.m * d2 / (d2 - d1)) * p.g, (p.m2 + p.m * d1 / (d1 - d2)) * p.g])
    sats = problem.saturations
    # saturated channels: (level, state index, reference column or -1) per vehicle
    chan: list[tuple[float, int, int]] = []
    for i in (0, 1):
        o, ov = 6 + 3 * i, 18 + 3 * i
        for level, idx, col in (
            (sats.p_x, o, 0), (sats.d_x, ov, -1), (sats.p_y, o + 1, 1), (sats.d_y, ov + 1, -1),
            (sats.omega_y, 17, -1), (sats.p_z, o + 2, 2), (sats.d_z, ov + 2, -1),
            (sats.i_z, 30 + i, -1),
        ):  # fmt: skip
            if level is not None:
                chan.append((level, idx, col))
    peak_u = np.zeros((B, 2))
    peak_sat = np.zeros(B)
    over_m = np.zeros(B)
    over_r = np.zeros(B)
    settling = np.zeros((B, len(problem.moves)))
    Phi_t = np.ascontiguousarray(np.transpose(Phi, (0, 2, 1)))
    KT_t = np.ascontiguousarray(np.transpose(KT, (0, 2, 1)))
    for j, mv in enumerate(problem.moves):
        r = _move_profile(mv)
        last_out = np.full(B, -1)
        # x(0): the old equilibrium in the new frame = the new one displaced by -delta
        x = np.broadcast_to(-(c @ np.array([*mv.dp, mv.dyaw])), (B, c.shape[0])).copy()
        Gr = np.einsum("bij,kj->kbi", Gam, r)  # (n, B, 24): the reference's push at each step
        KEr = np.einsum("bij,kj->kbi", KE, r)
        dp = np.array(mv.dp)
        along = dp / np.linalg.norm(dp) if np.any(dp) else np.zeros(3)
        # bar position and heading (e2 . n) relative to the moving equilibrium: rows of T x - E r
        Tb, Eb = T[[0, 1, 2, 4]], E[[0, 1, 2, 4]]
        k_end = round(mv.transition_time / DT)
        for k in range(r.shape[0]):
            if k >= k_end:
                bar = x @ Tb.T - Eb @ r[k]  # (B, 4)
                over_m = np.maximum(over_m, bar[:, :3] @ along)
                over_r = np.maximum(over_r, np.sign(mv.dyaw) * bar[:, 3])
                outside = (np.sqrt((bar[:, :3] ** 2).sum(axis=1)) > SETTLE_BAND_M) | (
                    np.abs(bar[:, 3]) > math.radians(SETTLE_BAND_DEG)
                )
                last_out = np.where(outside, k, last_out)
            u = np.einsum("bj,bji->bi", x, KT_t) - KEr[k]  # K (T x - E r)
            u[:, 2] += hover[0]
            u[:, 5] += hover[1]
            u2 = u * u
            peak_u = np.maximum(
                peak_u, np.sqrt(np.stack([u2[:, 0:3].sum(1), u2[:, 3:6].sum(1)], axis=1))
            )
            if chan:
                dz = x @ T.T - E @ r[k]  # (B, 32): state relative to the moving equilibrium
                for level, idx, _col in chan:
                    peak_sat = np.maximum(peak_sat, np.abs(dz[:, idx]) / level)
            x = np.einsum("bj,bji->bi", x, Phi_t) - Gr[k]
        settling[:, j] = np.maximum(last_out + 1 - k_end, 0) * DT
    return MovePeaks(peak_u, peak_sat, over_m, over_r, settling)


def evaluate(problem: DesignProblem, bases: Sequence[BaseGains]) -> list[Evaluation]:
    """Objective and constraints of each base gain set (one batched linearization)."""
    p = problem.params
    G = designed_gain_arrays(p, bases)
    batch = ParamBatch.repeat(p, problem.m_hat, len(bases))
    A = jacobians(batch, G)
    s = spectra_of(A, batch)
    margin, zeta = s.margin(), s.min_damping()
    viol = np.maximum(problem.min_damping - zeta, 0.0)
    pos = [GAIN_ORDER.index(n) for n in POSITIVE_GAINS]
    neg_amount = (
        np.maximum(-G[:, :, pos], 0.0).sum(axis=(1, 2))
        + (G[:, :, pos] <= 0).sum(axis=(1, 2)) * 1e-3
    )
    viol = viol + neg_amount
    frac = np.zeros((len(bases), 2))
    peak_sat, over_m, over_deg = (np.zeros(len(bases)) for _ in range(3))
    settle = np.zeros((len(bases), len(problem.moves)))
    if problem.moves:
        mp = _peaks(problem, A, G)
        peak_sat, over_m, over_deg = mp.saturation, mp.overshoot_m, np.degrees(mp.overshoot_rad)
        if problem.max_thrust_n is not None:
            frac = mp.thrust / np.array(problem.max_thrust_n)[None, :]
            viol = viol + np.maximum(frac - problem.max_thrust_fraction, 0.0).sum(axis=1)
        viol = viol + np.maximum(peak_sat - 1.0, 0.0)
        # overshoot over its limit, relative (a limit of 0 would make any overshoot infinite)
        viol = viol + np.maximum(over_m / max(problem.max_overshoot_m, 1e-6) - 1.0, 0.0)
        viol = viol + np.maximum(over_deg / max(problem.max_overshoot_deg, 1e-6) - 1.0, 0.0)
        settle = mp.settling
        if problem.max_settling_s is not None:
            lim = np.maximum(np.array(problem.max_settling_s), DT)
            viol = viol + (np.maximum(settle - lim[None, :], 0.0) / lim[None, :]).sum(axis=1)
    obj = margin + PENALTY * viol
    out = []
    for k, b in enumerate(bases):
        negs = tuple(f"{GAIN_ORDER[j]}^{i + 1}" for i in (0, 1) for j in pos if G[k, i, j] <= 0)
        out.append(
            Evaluation(
                base=b,
                margin=float(margin[k]),
                min_damping=float(zeta[k]),
                negative_gains=negs,
                peak_thrust_fraction=(float(frac[k, 0]), float(frac[k, 1])),
                peak_saturation_ratio=float(peak_sat[k]),
                overshoot_m=float(over_m[k]),
                overshoot_deg=float(over_deg[k]),
                settling_s=tuple(float(v) for v in settle[k]),
                violation=float(viol[k]),
                objective=float(obj[k]),
            )
        )
    return out


def design(problem: DesignProblem) -> DesignResult:
    """Global search (differential evolution) + local refinement (Powell), both bounded, seeded."""
    from scipy.optimize import differential_evolution, minimize

    # searched with the limits tightened a little, so that the optimum (on a constraint, as a rule)
    # still meets the real limits once its gains are rounded for the config file
    start_ev = evaluate(problem, [problem.start])[0]
    if problem.max_settling_s is None:  # settle at least as fast as the config's gains
        problem = replace(problem, max_settling_s=start_ev.settling_s)
    inner = replace(
        problem,
        min_damping=problem.min_damping + TIGHTEN * (1.0 - problem.min_damping),
        max_overshoot_m=(1.0 - TIGHTEN) * problem.max_overshoot_m,
        max_overshoot_deg=(1.0 - TIGHTEN) * problem.max_overshoot_deg,
        max_thrust_fraction=(1.0 - TIGHTEN) * problem.max_thrust_fraction,
    )
    lo = np.array([b[0] for b in problem.bounds])
    hi = np.array([b[1] for b in problem.bounds])
    free = hi > lo
    x0 = np.clip(_vector(problem.start), lo, hi)
    count = 0

    def full(xf: FloatArray) -> FloatArray:
        x = np.repeat(x0[:, None], xf.shape[1], axis=1)
        x[free] = xf
        return x

    def objective_batch(xf: FloatArray) -> FloatArray:
        """xf: (n_free, S) as scipy's vectorized differential_evolution passes it."""
        nonlocal count
        X = full(np.atleast_2d(xf.T).T if xf.ndim == 1 else xf)
        count += X.shape[1]
        ev = evaluate(inner, [_base(X[:, k]) for k in range(X.shape[1])])
        return np.array([e.objective for e in ev])

    before = evaluate(problem, [problem.start])[0]
    if not np.any(free):
        return DesignResult(before, before, 1, 0, "every gain fixed by its bounds")
    res = differential_evolution(
        objective_batch,
        bounds=list(zip(lo[free], hi[free], strict=True)),
        seed=problem.seed,
        maxiter=problem.maxiter,
        popsize=problem.popsize,
        tol=1e-6,
        polish=False,
        vectorized=True,
        updating="deferred",
        x0=x0[free],
        init="sobol",
    )

    def one(xf: FloatArray) -> float:
        return float(objective_batch(xf[:, None])[0])

    loc = minimize(
        one,
        res.x,
        method="Powell",
        bounds=list(zip(lo[free], hi[free], strict=True)),
        options={"xtol": 1e-4, "ftol": 1e-7, "maxfev": problem.local_maxfev},
    )
    best = loc.x if loc.fun <= res.fun else res.x
    after = evaluate(problem, [_base(full(np.asarray(best)[:, None])[:, 0])])[0]
    return DesignResult(before, after, count, int(res.nit), str(res.message))
