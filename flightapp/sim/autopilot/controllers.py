"""The mock autopilots' inner loops, as pure functions of the measured state, the setpoint and the
time step: a climb-rate PI loop around the hover throttle, a velocity/position cascade to a thrust
direction and yaw (30 deg tilt limit), body-rate integration, and the hover-throttle learner.
World frame ENU z up, body FLU, SI units. The integrator is state passed in and returned.

These are the mock's own simple loops, not PX4's or ArduPilot's cascades (docs/mock-autopilots.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightapp.frames import FLU_TO_FRD, thrust_dir_yaw_to_rot
from flightapp.sim.free_vehicle import _expm_so3, level_with_yaw
from flightapp.sim.interfaces import FloatArray

GRAVITY = 9.81
MAX_TILT_RAD = math.radians(30.0)  # of the position loop's thrust direction
MAX_HORIZONTAL_SPEED = 3.0  # of the position loop's velocity demand [m/s]
POSITION_GAIN = 1.0  # velocity demand per position error [1/s]
VELOCITY_GAIN = 2.0  # acceleration demand per velocity error [1/s]
CLIMB_P = 0.25  # throttle per climb-rate error [1/(m/s)]
CLIMB_I = 1.0  # integrator rate per climb-rate error
CLIMB_I_LIMIT = 0.3  # |integrator| bound [throttle]
CLIMB_LIMITS = (-1.0, 1.5)  # climb-rate demand of the position loop [m/s]
HOVER_LEARN_TAU_S = 2.0  # time constant of the learned hover throttle [s]
HOVER_LEARN_MAX_VZ = 0.3  # learn only while nearly level in height [m/s]

_UP = np.array([0, 0, 1.0])


@dataclass(frozen=True, slots=True)
class Measured:
    """What the loops measure in one step.

    vz is the true vertical speed: the EKF's vertical velocity is driven by the accelerometers at
    high bandwidth, vision and baro only correct its drift. (Using the last vision-derived velocity
    instead, held for the vision timeout and differentiated from 30 Hz positions, made the
    climb-rate loop oscillate and a vehicle whose vision had stopped fall at ~5 m/s.)
    position/velocity: the vision estimate in ENU, None without a valid one.
    """

    vz: float
    position: FloatArray | None
    velocity: FloatArray | None
    dt: float


@dataclass(frozen=True, slots=True)
class Output:
    attitude: FloatArray  # desired body FLU -> ENU
    throttle: float  # normalized, before the final [0, 1] clamp
    vz_integral: float  # the climb loop's integrator after this step


def level(yaw: float) -> FloatArray:
    """Level attitude at a yaw [rad, ENU]."""
    return level_with_yaw(thrust_dir_yaw_to_rot(_UP, yaw))


def climb_rate_throttle(
    m: Measured, vz_des: float, tilt_cos: float, hover: float, vz_integral: float
) -> tuple[float, float]:
    """(throttle, integrator) for a climb rate [m/s, up]: PI around the hover throttle, divided by
    the tilt's cosine (at most by 0.5) so the vertical thrust stays."""
    err = vz_des - m.vz
    vz_integral = max(-CLIMB_I_LIMIT, min(CLIMB_I_LIMIT, vz_integral + CLIMB_I * err * m.dt))
    return (hover + vz_integral + CLIMB_P * err) / max(0.5, tilt_cos), vz_integral


def hold_height(m: Measured, attitude: FloatArray, hover: float, vz_integral: float) -> Output:
    """The given attitude, zero climb rate (the throttle as for level flight)."""
    thr, integ = climb_rate_throttle(m, 0.0, 1.0, hover, vz_integral)
    return Output(attitude, thr, integ)


def descend_level(
    m: Measured, yaw: float, speed: float, hover: float, vz_integral: float
) -> Output:
    """Level, descending at `speed` [m/s] (both autopilots' fallback without a position)."""
    thr, integ = climb_rate_throttle(m, -speed, 1.0, hover, vz_integral)
    return Output(level(yaw), thr, integ)


def position_control(
    m: Measured,
    p_des: FloatArray | None,
    v_ff: FloatArray | None,
    yaw: float,
    hover: float,
    vz_integral: float,
    no_position_descent: float,
) -> Output:
    """Velocity demand = v_ff + POSITION_GAIN (p_des - p) (climb limited to CLIMB_LIMITS, horizontal
    speed to MAX_HORIZONTAL_SPEED), acceleration = VELOCITY_GAIN (v_des - v) within MAX_TILT_RAD,
    thrust along (a_x, a_y, g). Without a position: level, descending at no_position_descent."""
    if m.position is None or m.velocity is None:
        return descend_level(m, yaw, no_position_descent, hover, vz_integral)
    p, v = m.position, m.velocity
    v_des = np.zeros(3) if v_ff is None else v_ff.copy()
    if p_des is not None:
        v_des = v_des + POSITION_GAIN * (p_des - p)
    v_des[2] = max(CLIMB_LIMITS[0], min(CLIMB_LIMITS[1], v_des[2]))
    hn = float(np.linalg.norm(v_des[:2]))
    if hn > MAX_HORIZONTAL_SPEED:
        v_des[:2] *= MAX_HORIZONTAL_SPEED / hn
    a_xy = VELOCITY_GAIN * (v_des[:2] - v[:2])
    a_max = GRAVITY * math.tan(MAX_TILT_RAD)
    an = float(np.linalg.norm(a_xy))
    if an > a_max:
        a_xy *= a_max / an
    r = np.array([a_xy[0], a_xy[1], GRAVITY])
    r = r / np.linalg.norm(r)
    att = thrust_dir_yaw_to_rot(r, yaw)
    thr, integ = climb_rate_throttle(m, float(v_des[2]), float(r[2]), hover, vz_integral)
    return Output(att, thr, integ)


def land_control(
    m: Measured,
    over: FloatArray | None,
    yaw: float,
    speed: float,
    hover: float,
    vz_integral: float,
) -> Output:
    """Descend at `speed` [m/s]; with a point to land on, the position loop holds x, y over it.

    The position loop is run towards a point far below (so it asks for its fastest descent) only
    for its attitude; its climb-rate integrator step is kept, and the descent's added on top: the
    integrator moves twice per step while landing (as it always has; changing it changes the
    landings that the SITL tests and the fault table measure)."""
    if over is None:
        return descend_level(m, yaw, speed, hover, vz_integral)
    target = np.array([over[0], over[1], -1e3])
    horizontal = position_control(m, target, None, yaw, hover, vz_integral, speed)
    att = horizontal.attitude
    thr, integ = climb_rate_throttle(m, -speed, float(att[2, 2]), hover, horizontal.vz_integral)
    return Output(att, thr, integ)


def integrate_rates(base: FloatArray, rates_frd: FloatArray, dt: float) -> FloatArray:
    """The attitude after turning at body rates (FRD) [rad/s] for dt from `base` (body FLU)."""
    return base @ _expm_so3((FLU_TO_FRD @ rates_frd) * dt)


def learn_hover(
    learned: float | None,
    default: float,
    throttle: float,
    tilt_cos: float,
    vz: float,
    on_ground: bool,
    dt: float,
) -> float | None:
    """The hover throttle learned in flight (PX4's hover thrust estimator, MPC_USE_HTE; ArduCopter's
    MOT_HOVER_LEARN): a first-order filter (HOVER_LEARN_TAU_S) of the vertical part of the throttle,
    only while airborne and nearly level in height. With the bar's load the vehicle needs more than
    its parameter says, and a LAND entered with the bare-airframe value sinks hard."""
    if on_ground or abs(vz) > HOVER_LEARN_MAX_VZ or dt <= 0:
        return learned
    thr = throttle * max(0.5, tilt_cos)
    h = learned if learned is not None else default
    return h + (thr - h) * min(1.0, dt / HOVER_LEARN_TAU_S)
