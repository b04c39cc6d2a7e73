"""The robustness certificate (flightapp.core.robust): box syntax, batched margins, worst case."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightapp.core.analysis import analyze
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains, SystemParams, VehicleParams
from flightapp.core.robust import RobustSyntaxError, certify, margins, parse_box
from tests.conftest import paper_system

IDS = ("astec", "tarot")
SHIPPED = BaseGains(k_r=5.0, kp_x=2.0, kd_x=3.0, kp_y=2.0, kd_y=3.0, kp_psi=0.5, kd_psi=0.0,
                    kp_z=3.0, kd_z=3.0, ki_z=1.0)


def test_box_syntax() -> None:
    p = paper_system()
    box = parse_box(["mass=10%", "cable.tarot=0.05", "m_hat=0..m", "bar_J=0.5..2"], p, 0.3, IDS)
    got = {iv.label: (iv.key, iv.nominal, iv.lo, iv.hi) for iv in box.intervals}
    assert got["mass.astec"][0] == "m1"
    assert got["mass.astec"][1:] == pytest.approx((2.22, 1.998, 2.442))
    assert got["mass.tarot"][2:] == pytest.approx((3.177, 3.883))
    assert got["cable.tarot"][1:] == pytest.approx((1.2, 1.15, 1.25))
    assert got["m_hat"][1:] == pytest.approx((0.3, 0.0, p.m))
    assert got["bar_J"][2:] == (0.5, 2.0)
    assert "cable.astec" not in got


@pytest.mark.parametrize(
    ("term", "needle"),
    [
        ("mass", "expected NAME=SPEC"),
        ("mass=", "expected NAME=SPEC"),
        ("weight=10%", "unknown parameter 'weight'"),
        ("mass=ten", "is not P%"),
        ("cable=2", "must stay > 0"),
        ("bar_J=2..1", "LO <= HI"),
        ("m_hat=-1..m", "< 0 kg"),
        ("mass.nobody=5%", "unknown parameter"),
    ],
)
def test_bad_box_terms_are_named(term: str, needle: str) -> None:
    with pytest.raises(RobustSyntaxError, match="--robust") as e:
        parse_box([term], paper_system(), paper_system().m, IDS)
    assert needle in str(e.value)
    assert term in str(e.value)


def test_batched_margins_equal_the_one_system_analysis() -> None:
    p = paper_system()
    gains = design_gains(p, SHIPPED)
    box = parse_box(["mass=30%", "cable=0.3", "bar_mass=30%", "bar_J=30%", "m_hat=0..m"], p, p.m, IDS)
    rng = np.random.default_rng(3)
    lo = np.array([iv.lo for iv in box.intervals])
    hi = np.array([iv.hi for iv in box.intervals])
    X = lo + rng.random((6, len(lo))) * (hi - lo)
    got = margins(p, gains, p.m, box, X)
    for x, mg in zip(X, got, strict=True):
        v = dict(zip((iv.key for iv in box.intervals), x, strict=True))
        true = SystemParams(v["m"], v["J"], (VehicleParams(v["m1"], v["l1"], 1.0),
                                             VehicleParams(v["m2"], v["l2"], -1.0)))
        # the gains stay those designed for the nominal system: only the plant changes
        assert mg == pytest.approx(analyze(true, gains, v["m_hat"]).margin, abs=1e-10)


def test_worst_case_and_its_driving_parameter() -> None:
    p = paper_system()
    gains = design_gains(p, SHIPPED)
    # m_hat does not enter the unsaturated linearization: the cable must be what drives
    box = parse_box(["cable.astec=25%", "m_hat=0..m"], p, p.m, IDS)
    r = certify(p, gains, p.m, box, samples=300, seed=1)
    assert r.driving_parameter == "cable.astec"
    assert r.worst_margin > r.nominal_margin
    sweep = np.linspace(box.intervals[0].lo, box.intervals[0].hi, 201)
    X = np.column_stack([sweep, np.full_like(sweep, p.m)])
    dense = margins(p, gains, p.m, box, X).max()
    assert r.worst_margin >= dense - 1e-6  # the local search is at least as good as a fine sweep
    assert r.certified == (r.worst_margin < 0)
    assert dict(r.per_parameter)["m_hat"] == pytest.approx(r.nominal_margin, abs=1e-12)
    # repeatable: the same box and seed give the same certificate
    assert certify(p, gains, p.m, box, samples=300, seed=1) == r


def test_a_box_across_the_lateral_threshold_is_not_certified() -> None:
    p = paper_system()
    base = replace(SHIPPED, kp_y=0.06)  # just above kp_y_min = 0.0505 (bad lateral asymmetry)
    gains = design_gains(p, base)
    assert analyze(p, gains, p.m).stable
    box = parse_box(["cable=20%", "mass=20%"], p, p.m, IDS)
    r = certify(p, gains, p.m, box, samples=2000, seed=0)
    assert not r.certified
    assert r.worst_margin > 0
    assert r.unstable_fraction > 0
    assert r.nominal_margin < 0
    # the worst point really is unstable (checked one system at a time)
    v = dict(r.worst_point)
    true = SystemParams(p.m, p.J, (VehicleParams(v["mass.astec"], v["cable.astec"], 1.0),
                                   VehicleParams(v["mass.tarot"], v["cable.tarot"], -1.0)))
    assert analyze(true, gains, p.m).margin == pytest.approx(r.worst_margin, abs=1e-10)
