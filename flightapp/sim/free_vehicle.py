"""A free point-mass multirotor behind the VehiclePort seam: the null "perfect tracking" backend.

No bar, no cables: the vehicle is a point mass with
- first-order attitude tracking: body rate = k_r * (rotation error to the commanded attitude),
- thrust along body z (FLU) from its ThrustModel, with a first-order motor lag (time constant tau),
- linear air drag, gravity, and a flat ground at z = ground_z (ENU) that the vehicle rests on.

`step(dt)` is pure (no asyncio, no clock): the world runner (or a test fixture) steps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightapp.core.thrust import ThrustModel
from flightapp.sim.interfaces import ActuatorCommand, FloatArray, VehicleTruth

GRAVITY = 9.81  # [m/s^2]


def _skew(w: FloatArray) -> FloatArray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _expm_so3(w: FloatArray) -> FloatArray:
    """Rodrigues: exp(skew(w))."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3) + _skew(w)
    k = _skew(w / th)
    return np.eye(3) + math.sin(th) * k + (1.0 - math.cos(th)) * (k @ k)


def _log_so3(R: FloatArray) -> FloatArray:
    """Rotation vector of R (inverse of _expm_so3), robust near 0 and pi."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        return v / 2.0
    if math.pi - th < 1e-6:  # axis from the symmetric part
        a = np.sqrt(np.maximum(0.0, (np.diag(R) + 1.0) / 2.0))
        i = int(np.argmax(a))
        axis = (R[:, i] + np.eye(3)[:, i]) / 2.0
        axis = axis / np.linalg.norm(axis)
        return axis * th
    return v * (th / (2.0 * math.sin(th)))


def level_with_yaw(R: FloatArray) -> FloatArray:
    """The level attitude (body z = world up) with the heading of R."""
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class FreeVehicleParams:
    mass_kg: float = 1.5
    thrust: ThrustModel = field(default_factory=lambda: ThrustModel(max_thrust=30.0))
    k_r: float = 10.0  # attitude tracking gain [1/s]
    motor_tau_s: float = 0.03  # first-order motor lag [s]
    drag_n_per_mps: float = 0.05  # linear drag [N/(m/s)]
    ground_z_m: float = 0.0  # ENU height of the ground
    max_rate_rad_s: float = 10.0  # body-rate saturation of the attitude tracker


class FreeVehicle:
    """VehiclePort for one free vehicle. Not thread-safe; call from one task."""

    def __init__(
        self,
        params: FreeVehicleParams | None = None,
        position: FloatArray | None = None,
        yaw_enu: float = 0.0,
        t0: float = 0.0,
    ) -> None:
        self.params = params or FreeVehicleParams()
        self._t = float(t0)
        self._p: FloatArray = np.zeros(3) if position is None else np.array(position, dtype=float)
        self._p[2] = max(self._p[2], self.params.ground_z_m)
        self._v: FloatArray = np.zeros(3)
        c, s = math.cos(yaw_enu), math.sin(yaw_enu)
        self._R: FloatArray = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._w: FloatArray = np.zeros(3)
        self._thrust_n = 0.0
        self._cmd = ActuatorCommand(armed=False, attitude=self._R.copy(), throttle=0.0)
        self._on_ground = self._p[2] <= self.params.ground_z_m + 1e-9
        self.rejected_commands = 0

    # ---- VehiclePort ----
    def truth(self) -> VehicleTruth:
        return VehicleTruth(
            t=self._t,
            position=self._p.copy(),
            velocity=self._v.copy(),
            attitude=self._R.copy(),
            angular_rate_body=self._w.copy(),
            on_ground=bool(self._on_ground),
            thrust_n=self._thrust_n,
        )

    def command(self, cmd: ActuatorCommand) -> None:
        att = np.asarray(cmd.attitude, dtype=float)
        if att.shape != (3, 3) or not np.all(np.isfinite(att)) or not math.isfinite(cmd.throttle):
            self.rejected_commands += 1
            return
        # re-orthonormalize (commands may carry rounding from quaternion round trips)
        u, _, vt = np.linalg.svd(att)
        rot = u @ vt
        if np.linalg.det(rot) < 0:
            self.rejected_commands += 1
            return
        self._cmd = ActuatorCommand(armed=cmd.armed, attitude=rot, throttle=cmd.throttle)

    # ---- physics ----
    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        p = self.params
        cmd = self._cmd
        # motor lag
        target_n = p.thrust.force(cmd.throttle) if cmd.armed else 0.0
        self._thrust_n += (target_n - self._thrust_n) * (1.0 - math.exp(-dt / p.motor_tau_s))
        weight = p.mass_kg * GRAVITY
        # attitude: on the ground with less thrust than weight the airframe sits level
        if self._on_ground and self._thrust_n < weight:
            self._R = level_with_yaw(self._R)
            r_des = level_with_yaw(np.asarray(cmd.attitude))
            # yaw may still turn on the ground (free yaw); keep it simple: track the heading
            err = _log_so3(self._R.T @ r_des)
            err[0] = err[1] = 0.0
        else:
            err = _log_so3(self._R.T @ np.asarray(cmd.attitude))
        w = p.k_r * err
        n = float(np.linalg.norm(w))
        if n > p.max_rate_rad_s:
            w = w * (p.max_rate_rad_s / n)
        # exact first-order step for the unsaturated case
        k = (1.0 - math.exp(-p.k_r * dt)) / p.k_r if n <= p.max_rate_rad_s else dt
        self._R = self._R @ _expm_so3(w * k)
        self._w = w
        # translation
        f = (
            self._R[:, 2] * self._thrust_n
            - np.array([0.0, 0.0, weight])
            - p.drag_n_per_mps * self._v
        )
        a = f / p.mass_kg
        self._v = self._v + a * dt
        self._p = self._p + self._v * dt
        if self._p[2] <= p.ground_z_m and self._v[2] <= 0.0:
            self._p[2] = p.ground_z_m
            self._v = np.zeros(3)  # ground friction stops the vehicle
            self._on_ground = True
        else:
            self._on_ground = False
        self._t += dt
