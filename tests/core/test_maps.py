"""Stability maps behind the --plot figures (flightapp.core.maps) against the one-system analysis."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightapp.core.analysis import analyze, asymmetry_verdict
from flightapp.core.gains import design_gains
from flightapp.core.maps import asymmetry_map, root_locus, stability_region, with_ratios
from flightapp.core.params import BaseGains, SystemParams
from tests.conftest import paper_system

SHIPPED = BaseGains(k_r=5.0, kp_x=2.0, kd_x=3.0, kp_y=2.0, kd_y=3.0, kp_psi=0.5, kd_psi=0.0,
                    kp_z=3.0, kd_z=3.0, ki_z=1.0)


def _margin(params: SystemParams, base: BaseGains) -> float:
    return analyze(params, design_gains(params, base), params.m).margin


def test_stability_region_grid_points_are_the_analysis_margins() -> None:
    p = paper_system()
    xs, ys = [-0.5, 1.0, 3.0], [0.5, 5.0]
    grid = stability_region(p, SHIPPED, p.m, "kp_x", xs, "k_r", ys)
    assert grid.shape == (2, 3)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            assert grid[j, i] == pytest.approx(_margin(p, replace(SHIPPED, kp_x=x, k_r=y)), abs=1e-10)
    assert grid[1, 1] < 0 < grid[0, 0]  # stable inside, unstable at a slow attitude loop


def test_asymmetry_map_keeps_sums_and_uses_the_exact_verdict() -> None:
    p = paper_system()
    q = with_ratios(p, 2.0, 0.5)
    assert (q.m1 + q.m2, q.l1 + q.l2) == pytest.approx((p.m1 + p.m2, p.l1 + p.l2))
    assert (q.m1 / q.m2, q.l1 / q.l2) == pytest.approx((2.0, 0.5))
    mrs, crs = [0.5, 1.0, 2.0], [0.6, 1.0, 1.7]
    amap = asymmetry_map(p, SHIPPED, p.m, mrs, crs)
    for a, mr in enumerate(mrs):
        for b, cr in enumerate(crs):
            s = with_ratios(p, mr, cr)
            assert amap.bad[a, b] == (asymmetry_verdict(s) == "bad")
            assert amap.margin[a, b] == pytest.approx(_margin(s, SHIPPED), abs=1e-10)
            assert (amap.p1_min[a, b] < -1e-9) == amap.bad[a, b]  # the contour's sign is the verdict
    assert not amap.bad[1, 1]  # symmetric
    assert amap.bad.any()


def test_root_locus_at_the_mission_gain_is_the_mission_spectrum() -> None:
    p = paper_system()
    eig, motion = root_locus(p, SHIPPED, p.m, "kp_y", [0.0, SHIPPED.kp_y])
    assert eig.shape == (2, 24)
    assert list(np.bincount(motion)) == [8, 10, 6]
    ref = analyze(p, design_gains(p, SHIPPED), p.m).eigenvalues
    np.testing.assert_allclose(np.sort_complex(eig[1]), np.sort_complex(np.array(ref)), atol=1e-8)
    assert eig[0].real.max() > 0 > eig[1].real.max()  # kp_y = 0 is below kp_y_min (bad lateral)
    # the longitudinal and vertical eigenvalues do not move with kp_y (exact motion split)
    np.testing.assert_allclose(eig[0][motion != 1], eig[1][motion != 1], atol=1e-9)
