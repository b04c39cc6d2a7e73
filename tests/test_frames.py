"""Frame conventions: ENU world <-> NED MAVLink, FLU <-> FRD bodies."""

from __future__ import annotations

import math

import numpy as np

from flightapp import frames as F


def test_enu_to_ned_is_a_proper_involution() -> None:
    assert np.linalg.det(F.ENU_TO_NED) == 1.0
    np.testing.assert_array_equal(F.ENU_TO_NED @ F.ENU_TO_NED, np.eye(3))
    # one metre north, east, up
    np.testing.assert_array_equal(F.enu_to_ned(np.array([0.0, 1.0, 0.0])), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(F.enu_to_ned(np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(F.enu_to_ned(np.array([0.0, 0.0, 1.0])), [0.0, 0.0, -1.0])


def test_heading_conversion_matches_the_attitude_conversion() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        yaw_enu = rng.uniform(-math.pi, math.pi)
        R_enu_flu = F.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), yaw_enu)
        R_ned_frd = F.rot_enu_flu_to_ned_frd(R_enu_flu)
        assert np.linalg.det(R_ned_frd) > 0
        roll, pitch, yaw_ned = F.euler_zyx_from_rot(R_ned_frd)
        assert abs(roll) < 1e-12
        assert abs(pitch) < 1e-12
        assert abs(F.wrap_pi(yaw_ned - F.yaw_enu_to_ned(yaw_enu))) < 1e-12
        np.testing.assert_allclose(F.rot_ned_frd_to_enu_flu(R_ned_frd), R_enu_flu, atol=1e-15)


def test_forward_tilt_is_nose_down_pitch_in_ned() -> None:
    """A vehicle heading north whose thrust leans north is pitched nose-down (negative pitch, FRD)."""
    r = np.array([0.0, math.sin(0.2), math.cos(0.2)])  # ENU: leaning towards +y = north
    R = F.rot_enu_flu_to_ned_frd(F.thrust_dir_yaw_to_rot(r, math.pi / 2))
    roll, pitch, yaw = F.euler_zyx_from_rot(R)
    assert abs(pitch + 0.2) < 1e-12
    assert abs(roll) < 1e-12
    assert abs(yaw) < 1e-12


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(2)
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(F.rot_to_quat(F.quat_to_rot(q)), q, atol=1e-12)
