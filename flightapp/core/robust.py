"""Robustness certificate: stability of the mission's gains over a box of parameter errors.

The controller's gains are designed from the configured (nominal) parameters (eqs. 30, 33, 35) and
its feedforward uses m_hat (eq. 11); the real system may differ: each vehicle's mass, each cable
length, the bar's mass and inertia, and m_hat itself. Over the box, the 24 eigenvalues of the true
system's linearization (eq. 16, xi* of eq. 15 at the true bar mass) are evaluated at

  1. every vertex of the box (2^n, n <= 12 parameters),
  2. N uniform random samples (seeded: the same box and seed give the same certificate),
  3. a local worst-case search: a batched compass (pattern) search from the worst points found,
     inside the box, maximizing the largest real part,

and the certificate holds when the worst margin found is < -required_margin. The parameter that
drives the worst case is the one whose return to its nominal value improves that margin the most.
A sampled certificate is evidence, not a proof: the search finds the worst case only as well as a
dense sampling and a local search can.

Box syntax (`flightapp check --robust`), space-separated NAME=SPEC terms:
  NAME: mass (both vehicles), mass.ID, cable (both cables), cable.ID, bar_mass, bar_J, m_hat
  SPEC: 10%  (nominal +/- 10 %), 0.05  (nominal +/- 0.05 in SI units), LO..HI  (absolute bounds;
        an end may be `m`, the nominal bar mass, e.g. m_hat=0..m)
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from flightapp.core.batch import PARAM_NAMES, ParamBatch, gain_array, spectra
from flightapp.core.params import SystemParams, VehicleGains

FloatArray = NDArray[np.float64]
MAX_VERTEX_DIMS = 12
SEARCH_STARTS = 4
SEARCH_ITERATIONS = 40


class RobustSyntaxError(ValueError):
    """A --robust term that cannot be read; the message names the term and the reason."""


@dataclass(frozen=True, slots=True)
class Interval:
    key: str  # a ParamBatch field: m1, m2, l1, l2, m, J, m_hat
    label: str  # as the user knows it: mass.astec, cable.tarot, bar_mass, bar_J, m_hat
    nominal: float
    lo: float
    hi: float


@dataclass(frozen=True, slots=True)
class RobustBox:
    intervals: tuple[Interval, ...]

    def labels(self) -> tuple[str, ...]:
        return tuple(iv.label for iv in self.intervals)


_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"


def parse_box(
    terms: Sequence[str], params: SystemParams, m_hat: float, vehicle_ids: tuple[str, str]
) -> RobustBox:
    """The box of the --robust terms (module docstring), nominal values from the mission."""
    nominal = {"m1": params.m1, "m2": params.m2, "l1": params.l1, "l2": params.l2,
               "m": params.m, "J": params.J, "m_hat": m_hat}  # fmt: skip
    targets: dict[str, list[tuple[str, str]]] = {
        "mass": [("m1", f"mass.{vehicle_ids[0]}"), ("m2", f"mass.{vehicle_ids[1]}")],
        "cable": [("l1", f"cable.{vehicle_ids[0]}"), ("l2", f"cable.{vehicle_ids[1]}")],
        "bar_mass": [("m", "bar_mass")],
        "bar_J": [("J", "bar_J")],
        "m_hat": [("m_hat", "m_hat")],
    }
    for k, vid in enumerate(vehicle_ids):
        targets[f"mass.{vid}"] = [targets["mass"][k]]
        targets[f"cable.{vid}"] = [targets["cable"][k]]
    out: dict[str, Interval] = {}
    if not terms:
        raise RobustSyntaxError("--robust needs at least one NAME=SPEC term, e.g. mass=10%")
    for term in terms:
        name, eq, spec = term.partition("=")
        if not eq or not spec:
            raise RobustSyntaxError(f"--robust {term!r}: expected NAME=SPEC, e.g. mass=10%")
        if name not in targets:
            raise RobustSyntaxError(
                f"--robust {term!r}: unknown parameter {name!r} (one of: {', '.join(targets)})"
            )
        for key, label in targets[name]:
            lo, hi = _interval(term, spec, nominal[key], params.m)
            if key != "m_hat" and lo <= 0:
                raise RobustSyntaxError(
                    f"--robust {term!r}: {label} would reach {lo:g} (must stay > 0)"
                )
            if key == "m_hat" and lo < 0:
                raise RobustSyntaxError(f"--robust {term!r}: m_hat would reach {lo:g} (< 0 kg)")
            out[key] = Interval(key, label, nominal[key], lo, hi)
    return RobustBox(tuple(out[k] for k in PARAM_NAMES if k in out))


def _interval(term: str, spec: str, nominal: float, bar_mass: float) -> tuple[float, float]:
    if m := re.fullmatch(rf"({_NUM})%", spec):
        r = abs(float(m[1])) / 100.0
        return nominal * (1.0 - r), nominal * (1.0 + r)
    if re.fullmatch(_NUM, spec):
        a = abs(float(spec))
        return nominal - a, nominal + a
    if m := re.fullmatch(rf"({_NUM}|m)\.\.({_NUM}|m)", spec):
        lo, hi = (bar_mass if x == "m" else float(x) for x in (m[1], m[2]))
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise RobustSyntaxError(f"--robust {term!r}: LO..HI needs finite LO <= HI")
        return lo, hi
    raise RobustSyntaxError(
        f"--robust {term!r}: SPEC {spec!r} is not P% (relative), A (absolute +/- A) or LO..HI"
    )


@dataclass(frozen=True, slots=True)
class RobustResult:
    """The certificate over the box: worst case found and how it was found."""

    certified: bool  # every evaluated system has margin < -required_margin
    required_margin: float
    nominal_margin: float  # [1/s]
    worst_margin: float  # largest real part found over the box [1/s]
    worst_point: tuple[tuple[str, float], ...]  # (label, value) of the worst system
    driving_parameter: str  # label whose return to nominal improves the worst margin most
    driving_gain: float  # that improvement [1/s]
    per_parameter: tuple[tuple[str, float], ...]  # (label, worst margin with only it varied)
    vertices: int
    samples: int
    search_evaluations: int
    unstable_fraction: float  # of the random samples


def _batch(params: SystemParams, m_hat: float, box: RobustBox, X: FloatArray) -> ParamBatch:
    """Systems at the points X (rows; columns = the box's intervals), the rest nominal."""
    base = ParamBatch.repeat(params, m_hat, X.shape[0])
    cols = {iv.key: X[:, k] for k, iv in enumerate(box.intervals)}
    return replace(base, **cols)


def margins(
    params: SystemParams,
    gains: tuple[VehicleGains, VehicleGains],
    m_hat: float,
    box: RobustBox,
    X: FloatArray,
) -> FloatArray:
    """Largest real part of the 24 eigenvalues at each point of X [1/s] (one batched pass)."""
    G = np.broadcast_to(gain_array(gains), (X.shape[0], 2, 10))
    return spectra(_batch(params, m_hat, box, X), np.ascontiguousarray(G)).margin()


def certify(
    params: SystemParams,
    gains: tuple[VehicleGains, VehicleGains],
    m_hat: float,
    box: RobustBox,
    samples: int = 10_000,
    seed: int = 0,
    required_margin: float = 0.0,
) -> RobustResult:
    """Vertices + random samples + local worst-case search (module docstring)."""
    n = len(box.intervals)
    lo = np.array([iv.lo for iv in box.intervals])
    hi = np.array([iv.hi for iv in box.intervals])
    nom = np.array([iv.nominal for iv in box.intervals])

    def f(X: FloatArray) -> FloatArray:
        return margins(params, gains, m_hat, box, X)

    nominal_margin = float(f(nom[None])[0])
    pts: list[FloatArray] = []
    n_vert = 0
    if n <= MAX_VERTEX_DIMS:
        corners = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
        V = lo + corners * (hi - lo)
        pts.append(V)
        n_vert = V.shape[0]
    R = lo + np.random.default_rng(seed).random((samples, n)) * (hi - lo)
    pts.append(R)
    X = np.vstack(pts)
    mX = f(X)
    unstable = float(np.mean(mX[n_vert:] >= -required_margin)) if samples else 0.0
    # local search: compass steps from the worst starts, all starts batched together
    order = np.argsort(-mX)[:SEARCH_STARTS]
    cur, mcur = X[order].copy(), mX[order].copy()
    step = np.tile(0.25 * (hi - lo), (cur.shape[0], 1))
    evals = 0
    dirs = np.vstack([np.eye(n), -np.eye(n)])
    for _ in range(SEARCH_ITERATIONS):
        if not np.any(step > 1e-9 * np.maximum(hi - lo, 1e-12)):
            break
        cand = np.clip(cur[:, None, :] + dirs[None, :, :] * step[:, None, :], lo, hi)
        mc = f(cand.reshape(-1, n)).reshape(cur.shape[0], 2 * n)
        evals += mc.size
        best = np.argmax(mc, axis=1)
        better = mc[np.arange(cur.shape[0]), best] > mcur
        for s in range(cur.shape[0]):
            if better[s]:
                cur[s], mcur[s] = cand[s, best[s]], mc[s, best[s]]
            else:
                step[s] *= 0.5
    all_pts = np.vstack([X, cur])
    all_m = np.concatenate([mX, mcur])
    k = int(np.argmax(all_m))
    worst, worst_m = all_pts[k], float(all_m[k])
    # driving parameter: put each one back to nominal at the worst point
    back = np.repeat(worst[None], n, axis=0)
    back[np.arange(n), np.arange(n)] = nom
    gain = worst_m - f(back)
    drive = int(np.argmax(gain))
    # each parameter alone over its interval (the others nominal)
    alone = np.repeat(nom[None], 9 * n, axis=0)
    for j in range(n):
        alone[9 * j : 9 * j + 9, j] = np.linspace(lo[j], hi[j], 9)
    ma = f(alone).reshape(n, 9).max(axis=1)
    labels = box.labels()
    return RobustResult(
        certified=bool(worst_m < -required_margin),
        required_margin=required_margin,
        nominal_margin=nominal_margin,
        worst_margin=worst_m,
        worst_point=tuple((labels[j], float(worst[j])) for j in range(n)),
        driving_parameter=labels[drive],
        driving_gain=float(gain[drive]),
        per_parameter=tuple((labels[j], float(ma[j])) for j in range(n)),
        vertices=n_vert,
        samples=samples,
        search_evaluations=evals,
        unstable_fraction=unstable,
    )
