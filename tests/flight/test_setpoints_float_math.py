"""force_to_setpoint computes on plain floats (hot path); it must equal the frames module's numpy
conversions (thrust_dir_yaw_to_rot, rot_enu_flu_to_ned_frd, euler_zyx_from_rot, rot_to_quat) to
rounding, with the same flags, for every kind of input: hover, tilted, tilt-limited, straight
down, zero, non-finite, saturated, with and without a measured thrust direction and yaw offset."""

from __future__ import annotations

import math

import numpy as np

from flightapp import frames
from flightapp.core.thrust import ThrustModel
from flightapp.flight.setpoints import force_to_setpoint, limit_tilt

TM = ThrustModel(max_thrust=60.0, curve=0.4)


def _reference(
    u_world: np.ndarray,
    r_measured: np.ndarray | None,
    yaw_enu: float,
    max_tilt: float,
    yaw_offset: float,
    min_thrust: float,
) -> tuple[np.ndarray, float, float, float, float, float, float, bool, bool]:
    u = np.asarray(u_world, dtype=float)
    un = math.sqrt(float(u @ u))
    if un < 1e-9 or not np.all(np.isfinite(u)):
        direction, limited = np.array([0.0, 0.0, 1.0]), True
    else:
        direction, limited = limit_tilt(u / un, max_tilt)
    r = direction if r_measured is None else np.asarray(r_measured, dtype=float)
    U = float(u @ r) if un >= 1e-9 else 0.0
    lo, hi = max(min_thrust, 0.0), TM.max_thrust
    saturated = not (lo <= U <= hi)
    U_c = min(hi, max(lo, U))
    R = frames.thrust_dir_yaw_to_rot(direction, yaw_enu)
    if yaw_offset != 0.0:
        c, s = math.cos(yaw_offset), math.sin(yaw_offset)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    R_ned = frames.rot_enu_flu_to_ned_frd(R)
    roll, pitch, yaw_ned = frames.euler_zyx_from_rot(R_ned)
    tilt = math.acos(max(-1.0, min(1.0, float(direction[2]))))
    q = frames.rot_to_quat(R_ned)
    return q, roll, pitch, yaw_ned, TM.throttle(U_c), U_c, tilt, limited, saturated


def _close(a: float, b: float, tol: float = 1e-12) -> bool:
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def test_float_math_equals_the_frames_conversions() -> None:
    rng = np.random.default_rng(11)
    specials = [
        np.array([0.0, 0.0, 30.0]),
        np.array([0.0, 0.0, 0.0]),
        np.array([0.0, 0.0, -5.0]),
        np.array([math.nan, 0.0, 1.0]),
        np.array([math.inf, 0.0, 1.0]),
        np.array([30.0, 0.0, 10.0]),
        np.array([0.0, 0.0, 100.0]),
        np.array([1e-10, 0.0, 0.0]),
    ]
    for k in range(3000):
        u = (
            specials[k]
            if k < len(specials)
            else rng.normal(0.0, 8.0, 3) + np.array([0.0, 0.0, 20.0])
        )
        r = (
            None
            if k % 3 == 0
            else frames.thrust_dir_yaw_to_rot(
                rng.normal(0, 0.2, 3) + np.array([0.0, 0.0, 1.0]), 0.0
            )[:, 2]
        )
        yaw = float(rng.uniform(-math.pi, math.pi))
        tilt = float(rng.uniform(0.1, 1.2))
        off = float(rng.uniform(-0.3, 0.3)) if k % 2 else 0.0
        tmin = 0.5 if k % 5 == 0 else 0.0
        sp = force_to_setpoint(u, r, yaw, TM, tilt, off, tmin)
        q, roll, pitch, yaw_ned, thr, thr_n, tl, limited, saturated = _reference(
            u, r, yaw, tilt, off, tmin
        )
        assert (sp.tilt_limited, sp.thrust_saturated) == (limited, saturated), k
        assert all(_close(a, b) for a, b in zip(sp.q_ned_frd, q, strict=True)), k
        assert _close(sp.roll, roll), k
        assert _close(sp.pitch, pitch), k
        assert _close(frames.wrap_pi(sp.yaw_ned - yaw_ned), 0.0), k
        assert _close(sp.thrust, thr), k
        assert _close(sp.thrust_n, thr_n), k
        assert abs(sp.tilt - tl) <= 1e-9, k  # acos near 1: a rounding of cos is ~1e-8 rad
        assert isinstance(sp.q_ned_frd, np.ndarray)
        assert sp.q_ned_frd.shape == (4,)
        assert np.all(np.isfinite(sp.q_ned_frd))
