"""control_law has a float fast path for real states (the flight's per-cycle call,
control_law_floats); it must equal the array path (to_reference_frame + pid_local + feedforward,
the form the analysis differentiates) to rounding, with the same saturation flags, saturated or
not, for any reference (Remark 1). So must the tensions' float form (model.tensions_floats) equal
the closed form after eq. 9."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightapp.config import load_mission
from flightapp.core import control as C
from flightapp.core import model as M
from flightapp.core.params import BarReference, Saturations
from tests.conftest import random_system
from tests.core.states import random_manifold_state

EQ14 = Saturations(p_x=0.3, d_x=0.5, p_y=0.3, d_y=0.5, omega_y=0.8, p_z=0.2, d_z=0.4, i_z=0.5)


def _array_path(
    z: np.ndarray, ref: BarReference, cfg: object
) -> tuple[np.ndarray, tuple[object, ...]]:
    zl = C.to_reference_frame(z, ref)
    R = C.rot_z(ref.yaw)
    ff = C.feedforward(cfg.params, cfg.m_hat)  # type: ignore[attr-defined]
    out = np.empty(6)
    flags = []
    for i in (0, 1):
        u, fl = C.pid_local(zl, i, cfg.params, cfg.gains[i], cfg.saturations)  # type: ignore[attr-defined]
        out[3 * i : 3 * i + 3] = ff[3 * i : 3 * i + 3] + R @ u
        flags.append(fl)
    return out, tuple(flags)


@pytest.mark.parametrize("saturated", [False, True])
def test_fast_path_equals_the_array_path(saturated: bool) -> None:
    cfg = load_mission("missions/paper_experiment.yaml").controller_config()
    if saturated:
        cfg = replace(cfg, saturations=EQ14)
    rng = np.random.default_rng(7)
    n_sat = 0
    for k in range(2000):
        scale = 0.05 if k % 2 else 2.0  # small errors, and large ones that saturate eq. 14
        z = rng.normal(0.0, scale, 32)
        ref = BarReference(tuple(rng.normal(0.0, 1.0, 3)), float(rng.uniform(-4.0, 4.0)))
        fast = C.control_law(z, ref, cfg)
        u, flags = _array_path(z, ref, cfg)
        np.testing.assert_allclose(fast.u_world, u, rtol=1e-13, atol=1e-12)
        assert fast.saturation == flags
        n_sat += any(f.any for f in flags)
    assert (n_sat > 100) == saturated  # eq. 14's branches were exercised


@pytest.mark.parametrize("saturated", [False, True])
def test_fast_path_with_a_scaled_feedforward_mass(saturated: bool) -> None:
    """control_law_floats with m_hat given (the flight's load_fraction on the ground) equals the
    array path of a config with that m_hat."""
    cfg = load_mission("missions/paper_experiment.yaml").controller_config()
    if saturated:
        cfg = replace(cfg, saturations=EQ14)
    rng = np.random.default_rng(11)
    for k in range(500):
        z = rng.normal(0.0, 0.05 if k % 2 else 2.0, 32)
        ref = BarReference(tuple(rng.normal(0.0, 1.0, 3)), float(rng.uniform(-4.0, 4.0)))
        m_hat = cfg.m_hat * float(rng.uniform(0.0, 1.0))
        fast = C.control_law_floats(z.tolist(), ref, cfg, m_hat)
        u, flags = _array_path(z, ref, replace(cfg, m_hat=m_hat))
        np.testing.assert_allclose(fast.u_world, u, rtol=1e-13, atol=1e-12)
        assert fast.saturation == flags


def test_scalar_tensions_equal_the_array_formula() -> None:
    """model.tensions_floats (the flight's per-cycle estimate) is the closed form after eq. 9 of
    model.tensions_from_forces, to rounding: on the manifold and off it (measured states are not
    exactly on it), for random systems."""
    rng = np.random.default_rng(3)
    for k in range(1000):
        params = random_system(rng, symmetric_d=bool(k % 2))
        z = random_manifold_state(rng, params) if k % 3 else rng.normal(0.0, 1.0, 32)
        u = rng.normal(0.0, 20.0, 6)
        ref = M.tensions(z, u, params)
        fast = M.tensions_floats(z.tolist(), u.tolist(), params)
        np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-9 * float(np.abs(ref).max()))
