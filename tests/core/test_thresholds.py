"""Numeric thresholds (bisection on the 24 eigenvalues) against the closed forms of section VI."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightapp.core import analysis as AN
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains, SystemParams, VehicleParams
from flightapp.core.thresholds import SPECS, numeric_thresholds
from tests.conftest import paper_system, random_system

GAMMA5_BASE = BaseGains(k_r=6.0, kp_x=1.2, kd_x=1.6, kp_y=1.1, kd_y=1.5, kp_psi=1.2, kd_psi=0.2,
                        kp_z=2.0, kd_z=2.5, ki_z=0.6)  # kp_psi = k_r kd_psi: A_psi is a Gamma5
SHIPPED_BASE = BaseGains(k_r=5.0, kp_x=2.0, kd_x=3.0, kp_y=2.0, kd_y=3.0, kp_psi=0.5, kd_psi=0.0,
                         kp_z=3.0, kd_z=3.0, ki_z=1.0)  # config/paper_experiment.yaml: A_psi a C5
CLOSED = ("kp_x_min", "kp_y_min", "ki_z_max", "kd_x_min", "kd_y_min", "kd_z_min")


def _closed(params: SystemParams, base: BaseGains) -> AN.Thresholds:
    return AN.conditions_and_thresholds(params, base)[1]


def _margin(params: SystemParams, base: BaseGains, motion: str) -> float:
    r = AN.analyze(params, design_gains(params, base), params.m)
    return float(max(e.real for e in getattr(r.eigenvalues_by_motion, motion)))


# seeds whose system is stable under GAMMA5_BASE (the thresholds bound a stable interval)
@pytest.mark.parametrize("seed", [None, 21, 25, 29, 33, 34, 35, 40, 44])
def test_numeric_equals_closed_form_within_0p1_percent(seed: int | None) -> None:
    params = paper_system() if seed is None else random_system(np.random.default_rng(seed))
    closed = _closed(params, GAMMA5_BASE)
    num = numeric_thresholds(params, GAMMA5_BASE, params.m)
    compared = 0
    for name in CLOSED:
        c, n = getattr(closed, name), getattr(num, name)
        assert n is not None, name
        assert c is not None, name
        # the closed form is the boundary of its own block; the numeric one of the whole motion:
        # they coincide unless another block of that motion binds first (checked: then numeric is
        # the stricter one)
        if abs(n - c) > 1e-3 * max(abs(c), 1e-9):
            other_binds = (n > c) if name.endswith("_min") else (n < c)
            assert other_binds, (name, c, n)
            continue
        compared += 1
    assert compared >= 5


def test_kp_y_min_numeric_exists_when_the_yaw_block_is_a_general_c5() -> None:
    params = paper_system()
    closed = _closed(params, SHIPPED_BASE)
    assert closed.kp_y_min is None  # kp_psi != k_r kd_psi
    num = numeric_thresholds(params, SHIPPED_BASE, params.m)
    assert num.kp_y_min is not None
    k = num.kp_y_min
    # a real boundary: lateral stable just above, unstable just below
    assert _margin(params, replace(SHIPPED_BASE, kp_y=k * 1.001), "lateral") < 0
    assert _margin(params, replace(SHIPPED_BASE, kp_y=k * 0.999), "lateral") > 0
    # every spec found a boundary on the shipped gains, each one a sign change of its motion
    for s in SPECS:
        v = getattr(num, s.name)
        assert v is not None, s.name
        eps = 1e-3 * max(abs(v), 1e-2)
        inside = v + eps if s.direction == "min" else v - eps
        outside = v - eps if s.direction == "min" else v + eps
        mo = s.motions
        m_in = max(_margin(params, replace(SHIPPED_BASE, **{s.gain: inside}), x) for x in mo)
        m_out = max(_margin(params, replace(SHIPPED_BASE, **{s.gain: outside}), x) for x in mo)
        assert m_in < 0 < m_out, s.name


def test_kr_min_is_found_from_an_unstable_start() -> None:
    params = paper_system()
    base = replace(GAMMA5_BASE, kp_x=2.0, kd_x=1.0, k_r=1.0)  # kr_min = kp_x/kd_x = 2 > k_r
    num = numeric_thresholds(params, base, params.m)
    assert num.kr_min == pytest.approx(2.0, rel=1e-3)


def test_bad_longitudinal_asymmetry_threshold_is_positive() -> None:
    params = SystemParams(m=3.0, J=1.0, vehicles=(VehicleParams(4.0, 2.0, 1.0), VehicleParams(1.2, 0.8, -1.0)))
    num = numeric_thresholds(params, GAMMA5_BASE, params.m)
    closed = _closed(params, GAMMA5_BASE)
    assert closed.kp_x_min is not None
    assert num.kp_x_min is not None
    assert num.kp_x_min > 0.05
    assert num.kp_x_min == pytest.approx(closed.kp_x_min, rel=1e-3)
