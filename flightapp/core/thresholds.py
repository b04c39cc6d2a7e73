"""Every Hurwitz threshold of section VI found numerically: bisection on the 24 eigenvalues.

The closed forms of `analysis.conditions_and_thresholds` exist only where a block is a Gamma3 /
Gamma5 / C3 (kp_y_min, for one, only when kp_psi = k_r kd_psi, else A_psi is a general C5); the
numeric threshold always exists where the stability boundary is crossed. For one base gain at a time
(the others fixed, the per-vehicle gains re-designed by eqs. 30, 33, 35 corrected), the threshold is
the end of the stable interval that holds the mission's value (a `min` threshold its lower end, a
`max` one its upper end); when the mission's value is not stable, the end of the nearest stable
interval in the direction that restores stability. Stability is judged on the eigenvalues of the
motions that gain acts on (the motion split is exact), so a threshold in one motion is still found
when another motion is unstable.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from flightapp.core.analysis import Thresholds
from flightapp.core.batch import ParamBatch, designed_gain_arrays, spectra
from flightapp.core.params import BaseGains, SystemParams

Direction = Literal["min", "max"]
LONG, LAT, VERT = ("longitudinal",), ("lateral",), ("vertical",)


@dataclass(frozen=True, slots=True)
class ThresholdSpec:
    name: str  # key in the reports, e.g. "kp_x_min"
    gain: str  # the base gain varied
    direction: Direction
    motions: tuple[str, ...]
    positive: bool = False  # the gain's domain is (0, inf) (k_r: eqs. 30, 33 divide by it)


SPECS: tuple[ThresholdSpec, ...] = (
    ThresholdSpec("kp_x_min", "kp_x", "min", LONG),
    ThresholdSpec("kp_y_min", "kp_y", "min", LAT),
    ThresholdSpec("ki_z_max", "ki_z", "max", VERT),
    ThresholdSpec("kr_min", "k_r", "min", LONG + LAT, positive=True),
    ThresholdSpec("kd_x_min", "kd_x", "min", LONG),
    ThresholdSpec("kd_y_min", "kd_y", "min", LAT),
    ThresholdSpec("kd_z_min", "kd_z", "min", VERT),
    ThresholdSpec("kd_psi_min", "kd_psi", "min", LAT),
)


EXPANSIONS = 16  # the bracket search steps 2^0 .. 2^15 times the initial step (2 % of the value)
BISECTIONS = 34  # the bracket shrinks 2^34-fold: far below the 0.1 % the closed forms are held to


def _stable(
    params: SystemParams, m_hat: float, bases: list[BaseGains], motions: list[tuple[str, ...]]
) -> np.ndarray:
    """Per candidate: all eigenvalues of its motions have Re < 0 (one batched linearization)."""
    s = spectra(ParamBatch.repeat(params, m_hat, len(bases)), designed_gain_arrays(params, bases))
    out = np.empty(len(bases), dtype=bool)
    for k, mo in enumerate(motions):
        out[k] = bool(max(float(np.max(getattr(s, name)[k].real)) for name in mo) < 0.0)
    return out


def numeric_thresholds(
    params: SystemParams, base: BaseGains, m_hat: float, specs: tuple[ThresholdSpec, ...] = SPECS
) -> Thresholds:
    """Bisection for every threshold of `specs`, all of them batched in each step (the fields of
    analysis.Thresholds; None: no boundary within the search range)."""
    k0 = {s.name: float(getattr(base, s.gain)) for s in specs}
    stable0 = _stable(params, m_hat, [base] * len(specs), [s.motions for s in specs])
    # bracket: walk away from the mission's value (outwards if stable, inwards if not) in doubling
    # steps until the verdict flips
    cands: list[BaseGains] = []
    meta: list[tuple[int, float]] = []
    for i, s in enumerate(specs):
        step = 0.02 * max(abs(k0[s.name]), 0.1)
        outward = -1.0 if s.direction == "min" else 1.0
        sign = outward if stable0[i] else -outward
        for j in range(EXPANSIONS):
            k = k0[s.name] + sign * step * 2.0**j
            if s.positive and k <= 0:
                k = k0[s.name] * 2.0 ** -(j + 1)
            cands.append(replace(base, **{s.gain: k}))
            meta.append((i, k))
    verdicts = _stable(params, m_hat, cands, [specs[i].motions for i, _ in meta])
    lo: list[float | None] = [None] * len(specs)  # the stable end
    hi: list[float | None] = [None] * len(specs)  # the unstable end
    for i, s in enumerate(specs):
        prev = k0[s.name]
        for (j, k), v in zip(meta, verdicts, strict=True):
            if j != i:
                continue
            if v != stable0[i]:
                lo[i], hi[i] = (prev, k) if stable0[i] else (k, prev)
                break
            prev = k
    live = [i for i in range(len(specs)) if lo[i] is not None]
    for _ in range(BISECTIONS):
        if not live:
            break
        mids = [0.5 * (float(lo[i]) + float(hi[i])) for i in live]  # type: ignore[arg-type]
        v = _stable(
            params,
            m_hat,
            [replace(base, **{specs[i].gain: k}) for i, k in zip(live, mids, strict=True)],
            [specs[i].motions for i in live],
        )
        for i, k, ok in zip(live, mids, v, strict=True):
            if ok:
                lo[i] = k
            else:
                hi[i] = k
    values = {
        s.name: (None if lo[i] is None else 0.5 * (float(lo[i]) + float(hi[i])))  # type: ignore[arg-type]
        for i, s in enumerate(specs)
    }
    return Thresholds(**values)
