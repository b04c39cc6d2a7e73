"""Numerical linearization of the closed loop at the equilibrium (eqs. 24-26).

Jacobians by complex step (exact to machine precision for these analytic maps). The 24 physical
eigenvalues are those of the Jacobian restricted to the tangent space of the constraint manifold at
z* (eq. 3); eq. 24's augmentation adds 8 artificial -lambda modes, kept only for cross-checking.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating]


def complex_step_jacobian(
    fun: Callable[[NDArray[Any]], NDArray[Any]],
    x: FloatArray,
    h: float = 1e-30,
) -> FloatArray:
    """d fun / dx at x by complex step: Im(fun(x + i h e_k)) / h, no subtractive cancellation."""
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        xc = x.astype(complex)
        xc[k] += 1j * h
        cols.append(np.imag(fun(xc)) / h)
    return np.array(cols).T


def tangent_basis(constraint_jacobian: FloatArray) -> FloatArray:
    """Orthonormal basis (columns) of the null space of f'(z*): the tangent space of the manifold."""
    _, s, vt = np.linalg.svd(constraint_jacobian)
    rank = int(np.sum(s > 1e-10 * s[0]))
    return vt[rank:].T


def restricted_jacobian(A: FloatArray, F: FloatArray) -> FloatArray:
    """A on the tangent space T of the manifold at z*.

    Differentiating eq. 9 along the manifold at an equilibrium gives f'(z*) A t = 0 for every tangent
    t: A maps T into itself (off the manifold f'Z need not vanish, so f'(z*) A != 0 in general). In a
    basis [T, N], A is block upper triangular and eig(A) = eig(T^T A T) U eig(N^T A N); the first are
    the 24 physical modes, the second depend on how Z is extended off the manifold (eq. 24 sets them
    to -lambda)."""
    T = tangent_basis(F)
    return T.T @ A @ T


def augmented_jacobian(A: FloatArray, F: FloatArray, lam: float) -> FloatArray:
    """Jacobian of eq. 25 at z*: A - F^T (F F^T)^{-1} (F A + lam F) (F A = 0 there, kept for fidelity)."""
    G = F.T @ np.linalg.solve(F @ F.T, F @ A + lam * F)
    return A - G
