"""The linearization of sections V-VI for many systems at once (numpy batches, no Python loop per system).

`flightapp.core.analysis` linearizes one system in ~5 ms (32 complex-step calls of the model). The
robustness certificate (10,000 parameter samples), the numeric thresholds (bisection) and the gain
design (a global search) need that for thousands of (parameters, gains) pairs, so this module
evaluates eq. 16's closed loop Z^cl(z) = Z(z, u^cl(z)) on arrays whose trailing axes are
(system, complex-step column): the same equations as `core.model.vector_field` and
`core.control.control_law_local` (unsaturated law, eqs. 11 and 13 corrected; xi* of eq. 15 corrected),
written on component arrays. tests/core/test_batch.py checks every Jacobian against
`analysis.closed_loop_jacobian` to 1e-12.

The 24 physical eigenvalues are split by motion exactly as in `analysis.split_by_motion`: the
longitudinal (8) and lateral (10) parts of the tangent space are coordinate subspaces, the vertical
part (6) is the null space of f'(z*) on the vertical coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.analysis import LATERAL_IDX, LONGITUDINAL_IDX, VERTICAL_IDX
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains, SystemParams, VehicleGains

FloatArray = NDArray[np.float64]
GAIN_ORDER = ("k_r", "kp_x", "kd_x", "kp_y", "kd_y", "kp_psi", "kd_psi", "kp_z", "kd_z", "ki_z")
STEP = 1e-30  # complex step (as core.linearize)
PARAM_NAMES = ("m", "J", "m1", "m2", "l1", "l2", "d1", "d2", "g", "m_hat")


@dataclass(frozen=True, slots=True)
class ParamBatch:
    """B systems: each field an array of shape (B,), SI units (as SystemParams, plus m_hat [kg])."""

    m: FloatArray
    J: FloatArray
    m1: FloatArray
    m2: FloatArray
    l1: FloatArray
    l2: FloatArray
    d1: FloatArray
    d2: FloatArray
    g: FloatArray
    m_hat: FloatArray

    @property
    def size(self) -> int:
        return int(self.m.shape[0])

    @classmethod
    def repeat(cls, params: SystemParams, m_hat: float, n: int) -> ParamBatch:
        """n copies of one system."""
        vals = (params.m, params.J, params.m1, params.m2, params.l1, params.l2, params.d1,
                params.d2, params.g, m_hat)  # fmt: skip
        return cls(*(np.full(n, float(v)) for v in vals))

    @classmethod
    def of(cls, systems: Sequence[SystemParams], m_hats: Sequence[float]) -> ParamBatch:
        """One batch of the given systems, each with its m_hat."""
        cols = [
            [p.m, p.J, p.m1, p.m2, p.l1, p.l2, p.d1, p.d2, p.g, mh]
            for p, mh in zip(systems, m_hats, strict=True)
        ]
        return cls(*(np.array(c, dtype=float) for c in zip(*cols, strict=True)))

    def take(self, sel: slice | NDArray[np.intp]) -> ParamBatch:
        """The systems sel (a slice or an index array)."""
        return ParamBatch(*(getattr(self, f)[sel] for f in PARAM_NAMES))

    def system(self, k: int) -> tuple[SystemParams, float]:
        """System k as the scalar types (for the single-system analysis and the reports)."""
        from flightapp.core.params import VehicleParams

        v = (
            VehicleParams(float(self.m1[k]), float(self.l1[k]), float(self.d1[k])),
            VehicleParams(float(self.m2[k]), float(self.l2[k]), float(self.d2[k])),
        )
        return SystemParams(float(self.m[k]), float(self.J[k]), v, float(self.g[k])), float(
            self.m_hat[k]
        )


def gain_array(gains: tuple[VehicleGains, VehicleGains]) -> FloatArray:
    """Per-vehicle gains as an array (2, 10) in GAIN_ORDER."""
    return np.array([[float(getattr(g, n)) for n in GAIN_ORDER] for g in gains])


def designed_gain_arrays(params: SystemParams, bases: Sequence[BaseGains]) -> FloatArray:
    """(B, 2, 10): the per-vehicle gains of eqs. 30, 33, 35 (corrected) for each base gain set."""
    return np.stack([gain_array(design_gains(params, b)) for b in bases])


def _dot(a: Any, b: Any) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _closed_loop_field(z: Any, p: ParamBatch, G: FloatArray) -> Any:
    """Z^cl(z) on z of shape (32, B, K) (K complex-step columns per system); G is (B, 2, 10)."""
    col = (slice(None), None)  # (B,) -> (B, 1): broadcast over the columns
    g, m, J = p.g[col], p.m[col], p.J[col]
    ms, ls, ds = (p.m1[col], p.m2[col]), (p.l1[col], p.l2[col]), (p.d1[col], p.d2[col])
    n, w, pb, vb = z[M.N], z[M.W], z[M.P], z[M.V]
    u, q, qd = [], [], []
    for i in (0, 1):
        k = {name: G[:, i, j][col] for j, name in enumerate(GAIN_ORDER)}
        mi, li, di, dj = ms[i], ls[i], ds[i], ds[1 - i]
        pi, vi = z[M.POS[i]], z[M.VEL[i]]
        # eq. 13 (corrected) in the canonical frame, plus the feedforward of eq. 11 with m_hat
        ux = -mi * (k["kp_x"] * (pi[0] - di) + k["kd_x"] * vi[0])
        uy = -mi * (k["kp_y"] * pi[1] + k["kd_y"] * vi[1]) - mi * di * li * (
            k["kp_psi"] * n[1] + k["kd_psi"] * w[2]
        )
        uz = (mi + p.m_hat[col] * dj / (dj - di)) * g - mi * (
            k["kp_z"] * (pi[2] - li) + k["kd_z"] * vi[2] + k["ki_z"] * z[M.XI[i]]
        )
        u.append(np.array([ux, uy, uz]))
        q.append(pi - (pb + di * n))
        qd.append(vi - (vb + di * M.cross(w, n)))
    r = (z[M.R1], z[M.R2])
    ub = [_dot(u[i], r[i]) * r[i] for i in (0, 1)]
    nn = [q[i] / ls[i] for i in (0, 1)]
    # cable tensions: the closed form after eq. 9 (core.model.tensions_from_forces)
    a, b = M.cross(n, nn[0]), M.cross(n, nn[1])
    d1, d2 = ds
    M11 = m / ms[0] + 1.0 + m * d1 * d1 / J * _dot(a, a)
    M22 = m / ms[1] + 1.0 + m * d2 * d2 / J * _dot(b, b)
    M12 = _dot(nn[0], nn[1]) + m * d1 * d2 / J * _dot(a, b)
    ww = _dot(w, w)
    rhs = [
        m / ms[i] * _dot(nn[i], ub[i])
        + m * _dot(qd[i], qd[i]) / ls[i]
        + m * ww * ds[i] * _dot(n, nn[i])
        for i in (0, 1)
    ]
    det = M11 * M22 - M12 * M12
    T = ((M22 * rhs[0] - M12 * rhs[1]) / det, (M11 * rhs[1] - M12 * rhs[0]) / det)
    e3 = np.array([0.0, 0.0, 1.0])[:, None, None]
    dz = np.empty_like(z)
    dz[M.P] = z[M.V]
    dz[M.N] = M.cross(w, n)
    dz[M.P1] = z[M.V1]
    dz[M.P2] = z[M.V2]
    dz[M.V] = (T[0] * nn[0] + T[1] * nn[1]) / m - g * e3
    dz[M.W] = (d1 * T[0] * M.cross(n, nn[0]) + d2 * T[1] * M.cross(n, nn[1])) / J
    for i in (0, 1):
        dz[M.VEL[i]] = (ub[i] - T[i] * nn[i]) / ms[i] - g * e3
        uhat = u[i] / np.sqrt(_dot(u[i], u[i]))
        dz[M.THR[i]] = G[:, i, 0][col] * M.cross(M.cross(r[i], uhat), r[i])  # eq. 7
        dz[M.XI[i]] = z[M.POS[i]][2] - ls[i]
    return dz


def equilibria(p: ParamBatch, G: FloatArray) -> FloatArray:
    """z* of eq. 10 (corrected, r_i* = e3) with xi* of eq. 15 (corrected): shape (32, B)."""
    z = np.zeros((M.STATE_DIM, p.size))
    z[3] = 1.0
    z[6], z[8] = p.d1, p.l1
    z[9], z[11] = p.d2, p.l2
    z[26] = z[29] = 1.0
    err = -p.g * (p.m - p.m_hat)
    z[30] = err * p.d2 / (G[:, 0, 9] * p.m1 * (p.d2 - p.d1))
    z[31] = err * p.d1 / (G[:, 1, 9] * p.m2 * (p.d1 - p.d2))
    return z


def jacobians(p: ParamBatch, G: FloatArray) -> FloatArray:
    """A = D Z^cl(z*) (eq. 16) by complex step for every system: shape (B, 32, 32)."""
    z0 = equilibria(p, G)
    eye = np.eye(M.STATE_DIM)
    z = z0[:, :, None] + 1j * STEP * eye[:, None, :]  # (32, B, 32): column k perturbs state k
    dz = _closed_loop_field(z, p, G)
    return np.ascontiguousarray(np.transpose(np.imag(dz) / STEP, (1, 0, 2)))


def constraint_jacobians(p: ParamBatch) -> FloatArray:
    """f'(z*) of eq. 4 at the equilibrium (n = e1, w = 0, q_i = l_i e3, r_i = e3): (B, 8, 32)."""
    F = np.zeros((p.size, M.CONSTRAINT_DIM, M.STATE_DIM))
    F[:, 0, 3] = 2.0
    F[:, 1, 15] = 1.0
    for i, (li, di) in enumerate(((p.l1, p.d1), (p.l2, p.d2))):
        o, ov = 6 + 3 * i, 18 + 3 * i
        F[:, 2 + i, 2] = -2 * li
        F[:, 2 + i, 5] = -2 * di * li
        F[:, 2 + i, o + 2] = 2 * li
        F[:, 4 + i, 14] = -li
        F[:, 4 + i, 16] = di * li
        F[:, 4 + i, ov + 2] = li
        F[:, 6 + i, 26 + 3 * i] = 2.0
    return F


@dataclass(frozen=True, slots=True)
class BatchSpectra:
    """The 24 physical eigenvalues of each system, by motion: (B, 8), (B, 10), (B, 6) complex."""

    longitudinal: NDArray[np.complex128]
    lateral: NDArray[np.complex128]
    vertical: NDArray[np.complex128]

    @property
    def all(self) -> NDArray[np.complex128]:
        return np.concatenate([self.longitudinal, self.lateral, self.vertical], axis=1)

    def margin(
        self, motions: Sequence[str] = ("longitudinal", "lateral", "vertical")
    ) -> FloatArray:
        """Largest real part over the given motions [1/s], per system."""
        re = np.concatenate([getattr(self, k).real for k in motions], axis=1)
        return np.asarray(np.max(re, axis=1), dtype=np.float64)

    def min_damping(self) -> FloatArray:
        """Smallest damping ratio -Re/|lambda| over the 24 modes, per system (1 for a mode at 0)."""
        e = self.all
        mag = np.abs(e)
        zeta = np.where(mag > 1e-12, -e.real / np.where(mag > 1e-12, mag, 1.0), 1.0)
        return np.asarray(np.min(zeta, axis=1), dtype=np.float64)


CHUNK = 512  # systems per numpy pass: (32, CHUNK, 32) complex temporaries stay ~8 MB each


def spectra(p: ParamBatch, G: FloatArray) -> BatchSpectra:
    """Eigenvalues of the linearization restricted to the tangent space, split by motion."""
    if p.size > CHUNK:
        parts = [
            _spectra(p.take(slice(k, k + CHUNK)), G[k : k + CHUNK]) for k in range(0, p.size, CHUNK)
        ]
        return BatchSpectra(
            *(np.concatenate([getattr(x, f) for x in parts]) for f in BatchSpectra.__slots__)
        )
    return _spectra(p, G)


def _spectra(p: ParamBatch, G: FloatArray) -> BatchSpectra:
    return spectra_of(jacobians(p, G), p)


def spectra_of(A: FloatArray, p: ParamBatch) -> BatchSpectra:
    """The by-motion spectra of given Jacobians A (B, 32, 32) of the systems p."""
    lx, ly, lz = list(LONGITUDINAL_IDX), list(LATERAL_IDX), list(VERTICAL_IDX)
    Fz = constraint_jacobians(p)[:, 2:, lz]  # rows 0-1 (n, w) have no vertical entries
    _, _, vt = np.linalg.svd(Fz)  # (B, 12, 12); Fz has full row rank 6
    Bz = np.transpose(vt[:, 6:, :], (0, 2, 1))  # (B, 12, 6): null space
    Az = np.transpose(Bz, (0, 2, 1)) @ A[:, lz][:, :, lz] @ Bz

    def ev(X: FloatArray) -> NDArray[np.complex128]:
        return np.asarray(np.linalg.eigvals(X), dtype=np.complex128)

    return BatchSpectra(
        longitudinal=ev(A[:, lx][:, :, lx]), lateral=ev(A[:, ly][:, :, ly]), vertical=ev(Az)
    )
