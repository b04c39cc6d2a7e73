"""Sampling: sample k depends only on (seed, k); values stay in their distributions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightapp.campaign.sampling import SIM_SEED, draw
from flightapp.campaign.spec import CampaignSpec
from flightapp.config import parse_override


def spec(**kw: object) -> CampaignSpec:
    doc: dict[str, object] = {
        "format_version": 1,
        "name": "t",
        "mission": "m.yaml",
        "samples": 400,
        "seed": 3,
        "vary": {
            "bar.mass": {"uniform": [1.0, 2.0]},
            "gains.base.kp_x": {"normal": {"mean": 2.0, "std": 0.5, "min": 1.5}},
            "sim.mocap_latency_s": {"choice": [0.002, 0.01, 0.02]},
        },
        "faults": [
            {
                "kind": ["mocap_drop", "mocap_freeze"],
                "target": ["bar", "tarot"],
                "at": {"uniform": [2.0, 8.0]},
                "duration": {"uniform": [0.1, 0.5]},
                "probability": 0.25,
            }
        ],
    }
    doc.update(kw)
    return CampaignSpec.model_validate(doc)


def test_sample_k_is_the_same_whatever_the_order_or_size() -> None:
    s = spec()
    forward = [draw(s, k) for k in range(50)]
    backward = [draw(s, k) for k in reversed(range(50))][::-1]
    assert forward == backward
    bigger = spec(samples=10_000)
    assert [draw(bigger, k) for k in range(50)] == forward
    other_seed = spec(seed=4)
    assert draw(other_seed, 0).values != forward[0].values
    assert len({smp.values for smp in forward}) == 50  # no two samples alike


def test_values_follow_their_distributions() -> None:
    s = spec()
    samples = [draw(s, k) for k in range(s.samples)]
    vals = {path: np.array([dict(smp.values)[path] for smp in samples]) for path in s.vary}
    mass = vals["bar.mass"].astype(float)
    assert mass.min() >= 1.0
    assert mass.max() < 2.0
    assert abs(mass.mean() - 1.5) < 0.05  # 400 draws: std of the mean 0.014
    kp = vals["gains.base.kp_x"].astype(float)
    assert kp.min() == 1.5  # clipped at min, and some are
    assert set(vals["sim.mocap_latency_s"].tolist()) == {0.002, 0.01, 0.02}
    n_faults = sum(len(smp.faults) for smp in samples)
    assert 60 < n_faults < 140  # p = 0.25 of 400: 100 +- 8.7
    for smp in samples:
        for f in smp.faults:
            assert f.kind in ("mocap_drop", "mocap_freeze")
            assert f.target in ("bar", "tarot")
            assert 2.0 <= f.at < 8.0
            assert f.duration is not None
            assert 0.1 <= f.duration < 0.5


def test_overrides_parse_and_round_trip_the_values() -> None:
    s = spec()
    smp = next(draw(s, k) for k in range(400) if draw(s, k).faults)
    parsed = [parse_override(o) for o in smp.overrides]
    by_path = {o.path_text: o.value for o in parsed}
    for path, value in smp.values:
        assert by_path[path] == value  # exact: floats written with repr
    faults = by_path["sim.faults"]
    assert isinstance(faults, list)
    assert faults[0]["kind"] == smp.faults[0].kind
    assert json.loads(smp.faults[0].as_yaml())["at"] == smp.faults[0].at
    assert isinstance(dict(smp.values)[SIM_SEED], int)  # each sample its own world seed


def test_a_fixed_world_seed_is_kept() -> None:
    s = spec(set=["sim.seed=5"])
    assert SIM_SEED not in dict(draw(s, 0).values)


def test_sample_out_of_range() -> None:
    with pytest.raises(IndexError, match="outside"):
        draw(spec(samples=3), 3)
