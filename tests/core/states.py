"""Builders of states on the constraint manifold (eq. 3) for the core tests."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.params import SystemParams


def unit(v: NDArray[np.floating]) -> NDArray[np.floating]:
    return v / np.linalg.norm(v)


def random_manifold_state(
    rng: np.random.Generator, params: SystemParams, speed: float = 1.0, upward_cables: bool = False
) -> NDArray[np.floating]:
    """A random z with f(z) = 0: unit n, w orthogonal to n, cables at length, cable-rate orthogonal."""
    z = np.zeros(M.STATE_DIM)
    z[M.P] = rng.normal(size=3)
    n = unit(rng.normal(size=3))
    z[M.N] = n
    w = speed * rng.normal(size=3)
    z[M.W] = w - (w @ n) * n
    z[M.V] = speed * rng.normal(size=3)
    for i in (0, 1):
        vp = params.vehicles[i]
        ni = unit(rng.normal(size=3) + (np.array([0, 0, 3.0]) if upward_cables else 0.0))
        z[M.POS[i]] = z[M.P] + vp.d * n + vp.cable_length * ni
        rel = speed * rng.normal(size=3)
        rel -= (rel @ ni) * ni
        z[M.VEL[i]] = z[M.V] + vp.d * np.cross(z[M.W], n) + rel
        z[M.THR[i]] = unit(rng.normal(size=3))
    z[M.XI1], z[M.XI2] = rng.normal(size=2)
    return z
