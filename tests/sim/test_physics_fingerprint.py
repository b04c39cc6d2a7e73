"""The physics kernel gives the numbers it gave before its refactor to named state fields
(issue 12 §3): the trajectory of tests/sim/physics_fingerprint.py (ground, lift-off, catch, gust,
turbulence, impulses, slack, landing) against the values it produced then."""

from __future__ import annotations

import json

import numpy as np

from tests.sim.physics_fingerprint import DATA, fingerprint


def test_trajectory_fingerprint_unchanged() -> None:
    expected = json.loads(DATA.read_text())
    got = fingerprint()
    assert len(got) == len(expected)
    # coverage: steps with a slack cable and with the bar on the ground, in each phase
    for k in (0, 1, 6, 12, 13):
        assert got[k] > 0, k
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12)
