"""Stability maps for the figures of `flightapp check --plot` (pure: grids in, margins out).

- stability_region: the margin over a grid of two base gains (e.g. kp_x and k_r, the thresholds of
  section VI-A; kp_y and k_r, section VI-B), the others fixed, per-vehicle gains by eqs. 30, 33, 35.
- asymmetry_map: the margin over the vehicles' mass ratio m1/m2 and cable ratio l1/l2 (sums kept),
  each system with its own designed gains, and the exact good / bad verdict of Remark 7
  (docs/paper-corrections.md, item 16) at every point: the paper's Fig. 4 made quantitative.
- root_locus: the 24 eigenvalues as one base gain sweeps its range.
All by the batched linearization of flightapp.core.batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flightapp.core.analysis import asymmetry_verdict, linear_constants
from flightapp.core.batch import ParamBatch, designed_gain_arrays, gain_array, spectra
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains, SystemParams, VehicleParams

FloatArray = NDArray[np.float64]
MOTIONS = ("longitudinal", "lateral", "vertical")


def stability_region(
    params: SystemParams,
    base: BaseGains,
    m_hat: float,
    gain_x: str,
    xs: Sequence[float] | NDArray[Any],
    gain_y: str,
    ys: Sequence[float] | NDArray[Any],
) -> FloatArray:
    """Margin (largest Re of the 24 eigenvalues) [1/s], shape (len(ys), len(xs))."""
    bases = [replace(base, **{gain_x: float(x), gain_y: float(y)}) for y in ys for x in xs]
    s = spectra(ParamBatch.repeat(params, m_hat, len(bases)), designed_gain_arrays(params, bases))
    return s.margin().reshape(len(ys), len(xs))


def with_ratios(params: SystemParams, mass_ratio: float, cable_ratio: float) -> SystemParams:
    """The system with m1/m2 and l1/l2 set, m1 + m2 and l1 + l2 kept."""
    ms, ls = params.m1 + params.m2, params.l1 + params.l2
    m1, l1 = ms * mass_ratio / (1 + mass_ratio), ls * cable_ratio / (1 + cable_ratio)
    v1, v2 = params.vehicles
    return replace(
        params,
        vehicles=(VehicleParams(m1, l1, v1.d), VehicleParams(ms - m1, ls - l1, v2.d)),
    )


@dataclass(frozen=True, slots=True)
class AsymmetryMap:
    mass_ratios: FloatArray  # m1/m2 (rows)
    cable_ratios: FloatArray  # l1/l2 (columns)
    margin: FloatArray  # (rows, columns) [1/s]
    bad: NDArray[np.bool_]  # Remark 7 exact: a p1 < 0 (a proportional gain needs a positive floor)
    p1_min: FloatArray  # min(p1_x, p1_y): its zero contour is the good / bad boundary


def asymmetry_map(
    params: SystemParams,
    base: BaseGains,
    m_hat: float,
    mass_ratios: Sequence[float] | NDArray[Any],
    cable_ratios: Sequence[float] | NDArray[Any],
) -> AsymmetryMap:
    systems = [with_ratios(params, mr, cr) for mr in mass_ratios for cr in cable_ratios]
    G = np.stack([gain_array(design_gains(p, base)) for p in systems])
    batch = ParamBatch.of(systems, [m_hat] * len(systems))
    shape = (len(mass_ratios), len(cable_ratios))
    bad = np.array([asymmetry_verdict(p) == "bad" for p in systems]).reshape(shape)
    lcs = [linear_constants(p) for p in systems]
    p1 = np.array([min(c.p1_x, c.p1_x if c.p1_y is None else c.p1_y) for c in lcs]).reshape(shape)
    return AsymmetryMap(
        np.asarray(mass_ratios, dtype=float),
        np.asarray(cable_ratios, dtype=float),
        spectra(batch, G).margin().reshape(shape),
        bad,
        p1,
    )


def root_locus(
    params: SystemParams,
    base: BaseGains,
    m_hat: float,
    gain: str,
    values: Sequence[float] | NDArray[Any],
) -> tuple[NDArray[np.complex128], NDArray[np.int_]]:
    """Eigenvalues (len(values), 24) and their motion index (0 long., 1 lat., 2 vert.; (24,))."""
    bases = [replace(base, **{gain: float(v)}) for v in values]
    s = spectra(ParamBatch.repeat(params, m_hat, len(bases)), designed_gain_arrays(params, bases))
    motion = np.concatenate(
        [np.full(getattr(s, name).shape[1], k) for k, name in enumerate(MOTIONS)]
    )
    return s.all, motion
