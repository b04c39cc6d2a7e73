"""The batched linearization (flightapp.core.batch) against the one-system analysis of core.analysis."""

from __future__ import annotations

import numpy as np
import pytest

from flightapp.core import analysis as AN
from flightapp.core import batch as BT
from flightapp.core import model as M
from flightapp.core.control import xi_star
from flightapp.core.gains import PAPER_RECOMMENDED_BASE, design_gains
from tests.conftest import paper_system, random_system


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_batched_jacobians_equal_the_complex_step_of_the_model(seed: int) -> None:
    rng = np.random.default_rng(seed)
    systems = [random_system(rng, symmetric_d=bool(k % 2)) for k in range(4)]
    m_hats = [p.m * rng.uniform(0.0, 1.3) for p in systems]
    gains = [design_gains(p, PAPER_RECOMMENDED_BASE) for p in systems]
    batch = BT.ParamBatch.of(systems, m_hats)
    G = np.stack([BT.gain_array(g) for g in gains])
    A = BT.jacobians(batch, G)
    F = BT.constraint_jacobians(batch)
    for k, (p, mh, g) in enumerate(zip(systems, m_hats, gains, strict=True)):
        A1, F1 = AN.closed_loop_jacobian(p, g, mh)
        assert np.abs(A[k] - A1).max() <= 1e-12 * np.abs(A1).max()
        np.testing.assert_allclose(F[k], F1, atol=1e-14)
        z0 = M.equilibrium_state(p, xi_star(p, g, mh))
        np.testing.assert_allclose(BT.equilibria(batch, G)[:, k], z0, rtol=1e-13, atol=1e-15)
        assert batch.system(k) == (p, mh)


def test_batched_spectra_split_by_motion_like_the_analysis() -> None:
    rng = np.random.default_rng(7)
    for p in [paper_system(), random_system(rng), random_system(rng, symmetric_d=False)]:
        g = design_gains(p, PAPER_RECOMMENDED_BASE)
        r = AN.analyze(p, g, p.m)
        s = BT.spectra(BT.ParamBatch.repeat(p, p.m, 2), np.stack([BT.gain_array(g)] * 2))
        for name in ("longitudinal", "lateral", "vertical"):
            ref = np.sort_complex(np.array(getattr(r.eigenvalues_by_motion, name)))
            np.testing.assert_allclose(np.sort_complex(getattr(s, name)[1]), ref, atol=1e-8)
        assert s.margin()[0] == pytest.approx(r.margin, abs=1e-10)
        zeta = min(-e.real / abs(e) for e in r.eigenvalues)
        assert s.min_damping()[0] == pytest.approx(zeta, abs=1e-9)
