"""State estimation from motion capture: the paper's state z (eq. 1) from three rigid-body poses.

- Positions come from mocap directly; velocities from an alpha-beta (g-h) filter per body, which
  predicts across dropped frames and handles a variable frame interval.
- The bar axis n is the bar rigid body's x axis (the body must be defined with +x pointing towards
  the attachment with positive d, i.e. vehicle 1 in the paper's experiment); the angular velocity is
  w = n x dn/dt, the component perpendicular to the bar (spin about the bar is not in the model).
- Each vehicle's thrust direction r_i is its body z axis (FLU rigid body: x forward, z up).
- xi (eq. 8) is integrated by the controller, not here: it depends on the reference.

Time is an argument (the frame's arrival time on the injected clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp import frames
from flightapp.core import model as M

FloatArray = NDArray[np.floating]


@dataclass(frozen=True, slots=True)
class Pose:
    """A rigid body's pose in the world frame (ENU, metres)."""

    position: FloatArray
    q_wxyz: FloatArray  # body -> world


class AlphaBeta:
    """g-h filter for a vector signal: x_k = x_pred + a r, v_k = v + b r / dt.

    The fading-memory (critically damped) g-h filter: alpha = 1 - theta^2, beta = (1 - theta)^2 with
    discount theta = exp(-2 pi bandwidth / rate). It is stable for every theta in (0, 1).
    """

    def __init__(self, dim: int, bandwidth_hz: float, rate_hz: float) -> None:
        wn = 2 * math.pi * bandwidth_hz
        dt = 1.0 / rate_hz
        p = math.exp(-wn * dt)  # theta: both poles of the error dynamics sit here
        self.alpha = 1.0 - p * p
        self.beta = (1.0 - p) ** 2
        self.x = np.zeros(dim)
        self.v = np.zeros(dim)
        self.t: float | None = None

    def reset(self, x: FloatArray, t: float) -> None:
        self.x = np.array(x, dtype=float)
        self.v = np.zeros_like(self.x)
        self.t = t

    def update(self, x_meas: FloatArray, t: float) -> None:
        if self.t is None:
            self.reset(x_meas, t)
            return
        dt = t - self.t
        if dt <= 0.0:
            return  # duplicate or out-of-order frame: keep the newer estimate
        x_pred = self.x + self.v * dt
        r = x_meas - x_pred
        self.x = x_pred + self.alpha * r
        self.v = self.v + (self.beta / dt) * r
        self.t = t

    def predict(self, t: float) -> FloatArray:
        if self.t is None:
            return self.x.copy()
        return self.x + self.v * max(0.0, t - self.t)


@dataclass(frozen=True, slots=True)
class BodyEstimate:
    position: FloatArray
    velocity: FloatArray
    rotation: FloatArray  # body -> world
    age: float  # seconds since this body was last seen
    seen: bool


@dataclass(frozen=True, slots=True)
class StateEstimate:
    """Everything the control law and the supervisor need, in the world frame."""

    t: float
    bar: BodyEstimate
    vehicles: tuple[BodyEstimate, BodyEstimate]
    n: FloatArray  # bar axis
    omega: FloatArray  # bar angular velocity, perpendicular to n
    valid: bool  # all three bodies seen at least once and none older than the staleness limit

    def z(self, xi: tuple[float, float]) -> FloatArray:
        """Assemble the paper's 32-vector (eq. 1)."""
        z = np.zeros(M.STATE_DIM)
        z[M.P] = self.bar.position
        z[M.N] = self.n
        z[M.V] = self.bar.velocity
        z[M.W] = self.omega
        for i in (0, 1):
            z[M.POS[i]] = self.vehicles[i].position
            z[M.VEL[i]] = self.vehicles[i].velocity
            z[M.THR[i]] = self.vehicles[i].rotation[:, 2]
        z[M.XI1], z[M.XI2] = xi
        return z

    def vehicle_yaw(self, i: int) -> float:
        R = self.vehicles[i].rotation
        return math.atan2(float(R[1, 0]), float(R[0, 0]))


class MocapEstimator:
    """Newest-frame estimator for the bar and both vehicles."""

    def __init__(self, rate_hz: float, bandwidth_hz: float = 8.0, stale_after: float = 0.1) -> None:
        self._pos = [AlphaBeta(3, bandwidth_hz, rate_hz) for _ in range(3)]
        self._axis = AlphaBeta(3, bandwidth_hz, rate_hz)
        self._rot: list[FloatArray | None] = [None, None, None]
        self._last_seen: list[float | None] = [None, None, None]
        self.stale_after = stale_after

    def update(self, t: float, bar: Pose | None, v1: Pose | None, v2: Pose | None) -> None:
        for k, pose in enumerate((bar, v1, v2)):
            if pose is None:
                continue
            R = frames.quat_to_rot(pose.q_wxyz)
            self._pos[k].update(np.asarray(pose.position, dtype=float), t)
            self._rot[k] = R
            self._last_seen[k] = t
            if k == 0:
                n = R[:, 0]
                prev = self._axis.t
                self._axis.update(n, t)
                if prev is not None:
                    # keep the filtered axis on the sphere
                    self._axis.x = self._axis.x / math.sqrt(float(self._axis.x @ self._axis.x))

    def estimate(self, t: float) -> StateEstimate:
        bodies = []
        valid = True
        for k in range(3):
            seen = self._last_seen[k]
            rot = self._rot[k]
            if seen is None or rot is None:
                valid = False
                bodies.append(BodyEstimate(np.zeros(3), np.zeros(3), np.eye(3), math.inf, False))
                continue
            age = t - seen
            if age > self.stale_after:
                valid = False
            f = self._pos[k]
            bodies.append(BodyEstimate(f.x.copy(), f.v.copy(), rot, age, True))
        n = self._axis.x.copy()
        nn = math.sqrt(float(n @ n))
        n = n / nn if nn > 0 else np.array([1.0, 0.0, 0.0])
        ndot = self._axis.v - (self._axis.v @ n) * n
        omega = M.cross(n, ndot)
        return StateEstimate(
            t=t,
            bar=bodies[0],
            vehicles=(bodies[1], bodies[2]),
            n=n,
            omega=omega,
            valid=valid,
        )
