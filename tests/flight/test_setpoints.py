from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp import frames
from flightapp.core.thrust import ThrustModel
from flightapp.flight.setpoints import force_to_setpoint, limit_tilt

TM = ThrustModel(max_thrust=60.0, curve=0.4)


def test_hover_force_gives_level_attitude_and_hover_throttle() -> None:
    u = np.array([0.0, 0.0, 30.0])
    sp = force_to_setpoint(
        u, np.array([0.0, 0.0, 1.0]), yaw_enu=math.pi / 2, thrust_model=TM, max_tilt=0.5
    )
    assert abs(sp.roll) < 1e-12
    assert abs(sp.pitch) < 1e-12
    assert abs(sp.yaw_ned) < 1e-12  # heading north in ENU is yaw 0 in NED
    assert TM.force(sp.thrust) == pytest.approx(30.0, rel=1e-12)
    assert not sp.tilt_limited
    assert not sp.thrust_saturated


def test_throttle_uses_the_measured_thrust_direction() -> None:
    """U_i = u_i . r_i (section III): a tilted vehicle gets less thrust than |u|."""
    u = np.array([0.0, 0.0, 30.0])
    r = np.array([math.sin(0.3), 0.0, math.cos(0.3)])
    sp = force_to_setpoint(u, r, 0.0, TM, max_tilt=0.6)
    assert sp.thrust_n == pytest.approx(30.0 * math.cos(0.3), rel=1e-12)


def test_tilt_is_limited_to_the_cone_and_flagged() -> None:
    u = np.array([30.0, 0.0, 10.0])  # 71.6 deg from vertical
    sp = force_to_setpoint(u, None, 0.0, TM, max_tilt=math.radians(30))
    assert sp.tilt_limited
    assert sp.tilt == pytest.approx(math.radians(30), abs=1e-12)
    # leaning east (+x ENU) while heading east is nose-down pitch in FRD
    assert sp.pitch == pytest.approx(-math.radians(30), abs=1e-9)
    d, lim = limit_tilt(np.array([0.0, 0.0, -1.0]), 0.5)
    assert lim
    np.testing.assert_array_equal(d, [0.0, 0.0, 1.0])


def test_thrust_saturation_is_flagged_and_clamped() -> None:
    sp = force_to_setpoint(np.array([0.0, 0.0, 100.0]), None, 0.0, TM, max_tilt=0.5)
    assert sp.thrust_saturated
    assert sp.thrust == pytest.approx(1.0, abs=1e-15)
    sp = force_to_setpoint(np.array([0.0, 0.0, -5.0]), None, 0.0, TM, max_tilt=0.5)
    assert sp.thrust_saturated
    assert sp.thrust == 0.0


def test_non_finite_force_never_produces_a_non_finite_setpoint() -> None:
    sp = force_to_setpoint(np.array([np.nan, 0.0, 1.0]), None, 0.0, TM, max_tilt=0.5)
    assert np.all(np.isfinite(sp.q_ned_frd))
    assert sp.thrust == 0.0


def test_yaw_offset_turns_the_setpoint_into_the_autopilot_heading_frame() -> None:
    u = np.array([5.0, 0.0, 30.0])
    a = force_to_setpoint(u, None, 0.0, TM, max_tilt=0.6)
    b = force_to_setpoint(u, None, 0.0, TM, max_tilt=0.6, yaw_offset=0.25)
    assert frames.wrap_pi(b.yaw_ned - a.yaw_ned) == pytest.approx(-0.25, abs=1e-9)  # NED yaw is CW
    assert b.roll == pytest.approx(a.roll, abs=1e-9)
    assert b.pitch == pytest.approx(a.pitch, abs=1e-9)
