from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp import frames
from flightapp.flight.estimator import AlphaBeta, MocapEstimator, Pose

LEVEL = frames.rot_to_quat(np.eye(3))


def _pose(p: np.ndarray, yaw: float = 0.0) -> Pose:
    return Pose(p, frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), yaw)))


def test_alpha_beta_tracks_a_constant_velocity_exactly_in_steady_state() -> None:
    f = AlphaBeta(3, bandwidth_hz=8.0, rate_hz=100.0)
    v = np.array([0.5, -0.2, 0.1])
    for k in range(300):
        t = k * 0.01
        f.update(v * t, t)
    np.testing.assert_allclose(f.v, v, atol=1e-9)


def test_alpha_beta_predicts_across_dropouts_and_ignores_stale_frames() -> None:
    f = AlphaBeta(1, 8.0, 100.0)
    for k in range(200):
        f.update(np.array([0.3 * k * 0.01]), k * 0.01)
    x_before = f.x.copy()
    f.update(np.array([123.0]), 1.0)  # older than the last frame: ignored
    np.testing.assert_array_equal(f.x, x_before)
    f.update(np.array([0.3 * 2.5]), 2.5)  # half a second gap
    assert f.v[0] == pytest.approx(0.3, rel=1e-6)


def test_bar_axis_and_angular_velocity_from_a_yawing_bar() -> None:
    est = MocapEstimator(rate_hz=200.0, bandwidth_hz=10.0)
    rate = 0.4  # rad/s about z
    for k in range(600):
        t = k / 200.0
        est.update(
            t,
            _pose(np.zeros(3), rate * t),
            _pose(np.array([0, 0, 2.0])),
            _pose(np.array([0, 0, 2.0])),
        )
    s = est.estimate(3.0 - 1 / 200.0)
    yaw = rate * (3.0 - 1 / 200.0)
    np.testing.assert_allclose(s.n, [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-3)
    np.testing.assert_allclose(s.omega, [0.0, 0.0, rate], atol=2e-3)
    assert s.valid


def test_state_is_invalid_until_every_body_is_seen_and_when_stale() -> None:
    est = MocapEstimator(rate_hz=100.0, stale_after=0.1)
    est.update(0.0, _pose(np.zeros(3)), _pose(np.ones(3)), None)
    assert not est.estimate(0.0).valid
    est.update(0.01, None, None, _pose(np.ones(3)))
    assert est.estimate(0.01).valid
    s = est.estimate(0.2)
    assert not s.valid
    assert s.bar.age == pytest.approx(0.2)


def test_z_assembles_the_paper_state() -> None:
    est = MocapEstimator(rate_hz=100.0)
    p1 = np.array([1.0, 0.0, 1.45])
    p2 = np.array([-1.0, 0.0, 1.2])
    est.update(0.0, _pose(np.zeros(3)), _pose(p1, 0.7), _pose(p2))
    z = est.estimate(0.0).z((0.1, -0.2))
    from flightapp.core import model as M

    np.testing.assert_allclose(z[M.N], [1, 0, 0])
    np.testing.assert_allclose(z[M.P1], p1)
    np.testing.assert_allclose(z[M.R1], [0, 0, 1], atol=1e-12)
    assert (z[M.XI1], z[M.XI2]) == (0.1, -0.2)
