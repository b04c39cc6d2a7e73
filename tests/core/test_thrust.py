from __future__ import annotations

import numpy as np
import pytest

from flightapp.core.thrust import ThrustModel


@pytest.mark.parametrize("curve", [0.0, 0.3, 0.7, 1.0])
def test_throttle_inverts_force(curve: float) -> None:
    tm = ThrustModel(max_thrust=50.0, curve=curve)
    for t in np.linspace(0.0, 1.0, 21):
        assert tm.throttle(tm.force(float(t))) == pytest.approx(t, abs=1e-12)
    assert tm.force(1.5) == 50.0  # clamped
    assert tm.throttle(80.0) == 1.0
    assert tm.throttle(-3.0) == 0.0


def test_quadratic_model_needs_more_throttle_at_low_thrust() -> None:
    lin, quad = ThrustModel(50.0, 0.0), ThrustModel(50.0, 0.6)
    assert quad.hover_throttle(20.0) > lin.hover_throttle(20.0)
