"""The mock autopilots' inner loops (controllers.py), as the pure functions they are: measured
state, setpoint and time step in, attitude, throttle and the integrator out. Synthetic numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.sim.autopilot import controllers as ctl

HOVER = 0.4
E3 = np.array([0.0, 0.0, 1.0])


def measured(
    vz: float = 0.0,
    p: tuple[float, float, float] | None = (0.0, 0.0, 2.0),
    v: tuple[float, float, float] = (0.0, 0.0, 0.0),
    dt: float = 0.01,
) -> ctl.Measured:
    if p is None:
        return ctl.Measured(vz, None, None, dt)
    return ctl.Measured(vz, np.array(p), np.array(v), dt)


def tilt_deg(att: np.ndarray) -> float:
    return math.degrees(math.acos(float(att[2, 2])))


def test_climb_rate_pi_around_hover() -> None:
    # on the demanded rate: throttle = hover + integrator, integrator unchanged
    thr, i = ctl.climb_rate_throttle(measured(vz=0.5), 0.5, 1.0, HOVER, 0.1)
    assert (thr, i) == pytest.approx((HOVER + 0.1, 0.1))
    # 1 m/s short: the P term and one integrator step
    thr, i = ctl.climb_rate_throttle(measured(vz=0.0, dt=0.1), 1.0, 1.0, HOVER, 0.0)
    assert i == pytest.approx(ctl.CLIMB_I * 1.0 * 0.1)
    assert thr == pytest.approx(HOVER + i + ctl.CLIMB_P * 1.0)
    # tilted: divided by the tilt's cosine, but never by less than 0.5
    thr_t, _ = ctl.climb_rate_throttle(measured(), 0.0, 0.8, HOVER, 0.0)
    assert thr_t == pytest.approx(HOVER / 0.8)
    thr_t, _ = ctl.climb_rate_throttle(measured(), 0.0, 0.1, HOVER, 0.0)
    assert thr_t == pytest.approx(HOVER / 0.5)


def test_climb_integrator_is_bounded() -> None:
    i = 0.0
    for _ in range(1000):
        _, i = ctl.climb_rate_throttle(measured(vz=-5.0, dt=0.1), 1.0, 1.0, HOVER, i)
    assert i == pytest.approx(ctl.CLIMB_I_LIMIT)
    for _ in range(1000):
        _, i = ctl.climb_rate_throttle(measured(vz=5.0, dt=0.1), -1.0, 1.0, HOVER, i)
    assert i == pytest.approx(-ctl.CLIMB_I_LIMIT)


def test_position_hold_at_the_point_is_level_at_hover() -> None:
    out = ctl.position_control(measured(), np.array([0.0, 0.0, 2.0]), None, 0.7, HOVER, 0.0, 0.5)
    np.testing.assert_allclose(out.attitude[:, 2], E3, atol=1e-12)
    assert math.atan2(out.attitude[1, 0], out.attitude[0, 0]) == pytest.approx(0.7)
    assert out.throttle == pytest.approx(HOVER)
    assert out.vz_integral == 0.0


def test_position_error_tilts_towards_the_point_within_the_limit() -> None:
    out = ctl.position_control(measured(), np.array([0.2, 0.0, 2.0]), None, 0.0, HOVER, 0.0, 0.5)
    r = out.attitude[:, 2]
    assert r[0] > 0  # towards +x
    assert abs(r[1]) < 1e-12
    a = ctl.VELOCITY_GAIN * ctl.POSITION_GAIN * 0.2
    assert tilt_deg(out.attitude) == pytest.approx(math.degrees(math.atan2(a, ctl.GRAVITY)))
    far = ctl.position_control(measured(), np.array([50.0, 0, 2]), None, 0.0, HOVER, 0.0, 0.5)
    assert tilt_deg(far.attitude) == pytest.approx(math.degrees(ctl.MAX_TILT_RAD))


def test_position_loop_limits_speed_and_climb() -> None:
    # already at the horizontal speed limit towards a far point: no more acceleration
    m = measured(v=(ctl.MAX_HORIZONTAL_SPEED, 0.0, 0.0))
    out = ctl.position_control(m, np.array([100.0, 0.0, 2.0]), None, 0.0, HOVER, 0.0, 0.5)
    np.testing.assert_allclose(out.attitude[:, 2], E3, atol=1e-12)
    # a point far above asks for the climb limit, not more
    up = ctl.position_control(measured(), np.array([0, 0, 100.0]), None, 0.0, HOVER, 0.0, 0.5)
    assert up.throttle == pytest.approx(HOVER + ctl.CLIMB_P * ctl.CLIMB_LIMITS[1] + up.vz_integral)


def test_velocity_feed_forward_is_tracked() -> None:
    out = ctl.position_control(measured(), None, np.array([0.0, 1.0, 0.0]), 0.0, HOVER, 0.0, 0.5)
    assert out.attitude[1, 2] > 0  # accelerating towards +y
    assert out.throttle == pytest.approx(HOVER / out.attitude[2, 2])


def test_no_position_descends_level() -> None:
    out = ctl.position_control(measured(p=None), np.array([5.0, 0, 2]), None, 0.3, HOVER, 0.0, 0.6)
    np.testing.assert_allclose(out.attitude[:, 2], E3, atol=1e-12)
    assert out.throttle == pytest.approx(HOVER - ctl.CLIMB_P * 0.6 - 0.6 * 0.01)
    assert out.vz_integral == pytest.approx(-0.6 * 0.01)


def test_land_descends_at_its_speed_over_the_point() -> None:
    speed, dt = 0.5, 0.1
    out = ctl.land_control(measured(vz=-speed, dt=dt), np.array([0.3, 0, 0]), 0.0, speed, HOVER, 0)
    assert out.attitude[0, 2] > 0  # x, y held over the point
    # on the descent rate the descent adds nothing; the position loop's integrator step (towards
    # its climb limit, -1 m/s) is kept: the integrator moves twice per landing step
    assert out.vz_integral == pytest.approx(ctl.CLIMB_I * (ctl.CLIMB_LIMITS[0] + speed) * dt)
    assert out.throttle == pytest.approx((HOVER + out.vz_integral) / out.attitude[2, 2])
    blind = ctl.land_control(measured(vz=-speed, p=None), None, 0.0, speed, HOVER, 0.0)
    assert (blind.throttle, blind.vz_integral) == pytest.approx((HOVER, 0.0))


def test_integrate_rates_frd() -> None:
    # a positive FRD yaw rate (z down) turns clockwise seen from above: ENU yaw decreases
    r = ctl.integrate_rates(np.eye(3), np.array([0.0, 0.0, 1.0]), 0.1)
    assert math.atan2(r[1, 0], r[0, 0]) == pytest.approx(-0.1)
    # a positive roll rate (right wing down) raises the body's left axis (FLU y)
    r = ctl.integrate_rates(np.eye(3), np.array([0.5, 0.0, 0.0]), 0.1)
    assert r[2, 1] == pytest.approx(math.sin(0.05), rel=1e-9)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)


def test_learn_hover_first_order_and_only_in_steady_flight() -> None:
    h = ctl.learn_hover(None, 0.5, 0.6, 1.0, 0.0, False, 0.1)
    assert h == pytest.approx(0.5 + 0.1 * 0.1 / ctl.HOVER_LEARN_TAU_S)
    for _ in range(5000):  # 25 time constants
        h = ctl.learn_hover(h, 0.5, 0.8, 0.75, 0.0, False, 0.01)
    assert h == pytest.approx(0.6, abs=1e-6)  # the vertical part of 0.8 at cos 0.75
    assert ctl.learn_hover(0.55, 0.5, 0.9, 1.0, 0.0, True, 0.1) == 0.55  # on the ground
    assert ctl.learn_hover(0.55, 0.5, 0.9, 1.0, 1.0, False, 0.1) == 0.55  # climbing
    assert ctl.learn_hover(None, 0.5, 0.9, 1.0, 0.0, False, 0.0) is None  # no time passed
