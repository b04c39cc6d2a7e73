"""State estimation from motion capture: the paper's state z (eq. 1) from three rigid-body poses.

- Positions come from mocap directly; velocities from an alpha-beta (g-h) filter per body, which
  predicts across dropped frames and handles a variable frame interval.
- The bar axis n is the bar rigid body's x axis (the body must be defined with +x pointing towards
  the attachment with positive d, i.e. vehicle 1 in the paper's experiment); the angular velocity is
  w = n x dn/dt, the component perpendicular to the bar (spin about the bar is not in the model).
- Each vehicle's thrust direction r_i is its body z axis (FLU rigid body: x forward, z up).
- xi (eq. 8) is integrated by the controller, not here: it depends on the reference.
- Outlier and jump rejection (`MocapGate`): a measured position farther from the filter's
  prediction than the physically possible error since the last accepted frame, an orientation
  that turned more than possible, or a non-finite pose is rejected and counted per body and reason
  (`rejected`). A rejected frame does not refresh the body's age: a body rejected for good goes
  stale and the supervisor's mocap rules take over. The gate widens with the time since the last
  accepted frame (re-acquisition after a gap), and `reacquire_after` consecutive rejected frames
  that agree with each other (a consistent new pose, not noise) re-initialize the body's filter
  there (counted in `reacquired`).

Time is an argument (the frame's arrival time on the injected clock).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flightapp import frames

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

    The state is kept as lists of floats (`xs`, `vs`): the filter runs for every body of every
    frame, and numpy's per-call overhead on 3-vectors costs more than the arithmetic. `x` and `v`
    are numpy copies for callers that want arrays.
    """

    def __init__(self, dim: int, bandwidth_hz: float, rate_hz: float) -> None:
        wn = 2 * math.pi * bandwidth_hz
        dt = 1.0 / rate_hz
        p = math.exp(-wn * dt)  # theta: both poles of the error dynamics sit here
        self.alpha = 1.0 - p * p
        self.beta = (1.0 - p) ** 2
        self.xs = [0.0] * dim
        self.vs = [0.0] * dim
        self.t: float | None = None

    @property
    def x(self) -> FloatArray:
        return np.array(self.xs)

    @property
    def v(self) -> FloatArray:
        return np.array(self.vs)

    def reset(self, x: Sequence[float] | FloatArray, t: float) -> None:
        self.xs = [float(c) for c in x]
        self.vs = [0.0] * len(self.xs)
        self.t = t

    def update(self, x_meas: Sequence[float] | FloatArray, t: float) -> None:
        if self.t is None:
            self.reset(x_meas, t)
            return
        dt = t - self.t
        if dt <= 0.0:
            return  # duplicate or out-of-order frame: keep the newer estimate
        a, b = self.alpha, self.beta / dt
        xs, vs = self.xs, self.vs
        if len(xs) == 3 and type(x_meas) is tuple:  # a position or an axis, every frame: unrolled
            m0, m1, m2 = x_meas
            v0, v1, v2 = vs
            p0, p1, p2 = xs[0] + v0 * dt, xs[1] + v1 * dt, xs[2] + v2 * dt
            r0, r1, r2 = float(m0) - p0, float(m1) - p1, float(m2) - p2
            self.xs = [p0 + a * r0, p1 + a * r1, p2 + a * r2]
            self.vs = [v0 + b * r0, v1 + b * r1, v2 + b * r2]
            self.t = t
            return
        for j, m in enumerate(x_meas):
            v = vs[j]
            pred = xs[j] + v * dt
            r = float(m) - pred
            xs[j] = pred + a * r
            vs[j] = v + b * r
        self.t = t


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
        return np.array(self.z_floats(xi))

    def z_floats(self, xi: tuple[float, float]) -> list[float]:
        """The paper's 32-vector (eq. 1) as Python floats, in M's layout (p, n, p1, p2, v, w, v1,
        v2, r1, r2, xi1, xi2): what the control cycle computes on (no numpy per 3-vector)."""
        b, (v1, v2) = self.bar, self.vehicles
        return [
            *b.position.tolist(),
            *self.n.tolist(),
            *v1.position.tolist(),
            *v2.position.tolist(),
            *b.velocity.tolist(),
            *self.omega.tolist(),
            *v1.velocity.tolist(),
            *v2.velocity.tolist(),
            *v1.rotation[:, 2].tolist(),
            *v2.rotation[:, 2].tolist(),
            float(xi[0]),
            float(xi[1]),
        ]

    def vehicle_yaw(self, i: int) -> float:
        R = self.vehicles[i].rotation
        return math.atan2(float(R[1, 0]), float(R[0, 0]))


BODY_NAMES = ("bar", "vehicle_1", "vehicle_2")  # the estimator's order of bodies


class GateReason:
    """Why a body's frame was rejected (keys of `MocapEstimator.rejected`)."""

    NON_FINITE = "non_finite"  # NaN / inf in the position or the quaternion
    BAD_QUATERNION = "bad_quaternion"  # |q| far from 1: not a rotation
    OUT_OF_RANGE = "out_of_range"  # a position coordinate beyond MocapGate.max_abs_m
    POSITION_JUMP = "position_jump"  # innovation beyond MocapGate.position_gate(dt)
    ORIENTATION_JUMP = "orientation_jump"  # rotation beyond MocapGate.angle_gate(dt)
    FROZEN = "frozen"  # the same pose, bit for bit, MocapGate.freeze_frames frames running


@dataclass(frozen=True, slots=True)
class MocapGate:
    """How far a new frame may be from what the last accepted one predicts, dt after it.

    Position: |p_meas - (x + v dt)| <= position_m + max_speed dt + max_accel dt^2 / 2. The floor
    position_m covers the measurement noise, the filter's lag behind an acceleration (a T^2 / beta
    at the frame interval T: a few mm at 5 m/s^2) and a jerk allowance; max_speed bounds how wrong
    the filter's velocity can be (a body that was still may now move at up to max_speed); max_accel
    bounds the unmodelled acceleration over the interval. Orientation: the rotation angle between
    the last accepted orientation and the new one (q and -q are the same rotation) <= angle_rad +
    max_rate dt. Both widen with the time the body was *not seen* since the last accepted frame,
    so a body seen again after a gap is accepted where it could physically have got to; time spent
    rejecting its frames does not widen the gate (else scattered outliers would eventually get in
    and make a body that should go stale look fresh): a body that really moved meanwhile is
    re-acquired instead.

    reacquire_after: that many consecutive rejected frames of a body, each within the gate of the
    previous rejected one (a consistent new pose, not noise), re-initialize its filter there. At
    100 Hz the default (8) re-acquires in 80 ms, before the supervisor's mocap-lost limit, while
    scattered outliers never agree and leave the body to go stale.
    """

    position_m: float = 0.15
    max_speed: float = 5.0  # [m/s]
    max_accel: float = 20.0  # [m/s^2]
    angle_rad: float = math.radians(30.0)
    max_rate: float = 2.0 * math.pi  # [rad/s]
    reacquire_after: int = 8
    max_abs_m: float = 1e4  # no mocap volume is larger: absurd values never reach the filter
    enabled: bool = True  # False: no jump gate (non-finite, non-unit and absurd poses still out)
    # A tracked body's pose always carries measurement noise: the same floats, bit for bit, this
    # many frames running is a tracker holding its last solution (a stuck or frozen source), and
    # the body is treated as not seen. Off (0) by default for synthetic, noise-free inputs; the
    # flight runtime turns it on (FREEZE_FRAMES_LIVE).
    freeze_frames: int = 0

    def position_gate(self, dt: float) -> float:
        dt = max(0.0, dt)
        return self.position_m + self.max_speed * dt + 0.5 * self.max_accel * dt * dt

    def angle_gate(self, dt: float) -> float:
        return self.angle_rad + self.max_rate * max(0.0, dt)


FREEZE_FRAMES_LIVE = 10  # a live mocap stream: 10 identical frames (0.1 s at 100 Hz) is frozen

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _floats(v: Sequence[float] | FloatArray) -> list[float]:
    """A pose's components as Python floats: an array's through tolist (one call, not one numpy
    scalar per component), anything else component by component."""
    return list(map(float, v.tolist() if type(v) is np.ndarray else v))


def rotation_angle(q_a: Quat, q_b: Quat) -> float:
    """Angle [rad] of the rotation between two unit quaternions; q and -q are the same rotation."""
    d = abs(q_a[0] * q_b[0] + q_a[1] * q_b[1] + q_a[2] * q_b[2] + q_a[3] * q_b[3])
    return 2.0 * math.acos(min(1.0, d))


@dataclass(slots=True)
class _Candidate:
    """A rejected measurement kept as evidence for a re-acquisition."""

    t: float
    position: Vec3
    q: Quat


@dataclass(slots=True)
class _BodyGate:
    q: Quat | None = None  # last accepted orientation (unit, w x y z)
    candidates: list[_Candidate] = field(default_factory=list)
    streak_start: float | None = None  # first rejected frame since the last accepted one
    raw: tuple[float, ...] | None = None  # the last frame's pose as received (freeze detection)
    repeats: int = 0  # how many frames running it came bit-identical


class MocapEstimator:
    """Newest-frame estimator for the bar and both vehicles, with outlier and jump rejection.

    `rejected[k]` counts body k's rejected frames by reason (GateReason; k in BODY_NAMES order) and
    `reacquired[k]` its re-initializations on a consistent new pose. `update` returns each body's
    verdict for this frame: None (not in the frame), "ok", a GateReason or "reacquired".
    """

    def __init__(
        self,
        rate_hz: float,
        bandwidth_hz: float = 8.0,
        stale_after: float = 0.1,
        gate: MocapGate | None = None,
    ) -> None:
        self._pos = [AlphaBeta(3, bandwidth_hz, rate_hz) for _ in range(3)]
        self._axis = AlphaBeta(3, bandwidth_hz, rate_hz)
        self._rot: list[FloatArray | None] = [None, None, None]
        self._last_seen: list[float | None] = [None, None, None]
        self.stale_after = stale_after
        self.gate = gate if gate is not None else MocapGate()
        self._gates = [_BodyGate() for _ in range(3)]
        self.rejected: tuple[Counter[str], Counter[str], Counter[str]] = (
            Counter(),
            Counter(),
            Counter(),
        )
        self.reacquired = [0, 0, 0]

    def gate_counts(self, names: tuple[str, str, str] = BODY_NAMES) -> dict[str, dict[str, int]]:
        """{body: {reason: count, ..., "reacquired": n}}: plain data for a log record."""
        return {
            names[k]: {**dict(sorted(self.rejected[k].items())), "reacquired": self.reacquired[k]}
            for k in range(3)
        }

    def update(
        self, t: float, bar: Pose | None, v1: Pose | None, v2: Pose | None
    ) -> tuple[str | None, str | None, str | None]:
        verdicts: list[str | None] = []
        for k, pose in enumerate((bar, v1, v2)):
            verdicts.append(None if pose is None else self._update_body(k, t, pose))
        return verdicts[0], verdicts[1], verdicts[2]

    def _update_body(self, k: int, t: float, pose: Pose) -> str:
        # plain floats: this runs for every body of every frame (numpy on 3-vectors is slower)
        try:
            px, py, pz = _floats(pose.position)
            qw, qx, qy, qz = _floats(pose.q_wxyz)
        except (TypeError, ValueError):  # not a 3-vector and a 4-vector
            return self._reject(k, t, GateReason.NON_FINITE)
        # one sum is finite when every term is (the usual frame); only when it is not (NaN, inf,
        # or finite terms that overflow) is each term judged
        if not math.isfinite(px + py + pz + qw + qx + qy + qz) and not all(
            map(math.isfinite, (px, py, pz, qw, qx, qy, qz))
        ):
            return self._reject(k, t, GateReason.NON_FINITE)
        qn = math.hypot(qw, qx, qy, qz)  # no overflow for huge components
        if abs(qn - 1.0) > 0.1:
            return self._reject(k, t, GateReason.BAD_QUATERNION)
        if max(abs(px), abs(py), abs(pz)) > self.gate.max_abs_m:
            return self._reject(k, t, GateReason.OUT_OF_RANGE)
        p3: Vec3 = (px, py, pz)
        q4: Quat = (qw / qn, qx / qn, qy / qn, qz / qn)
        g = self._gates[k]
        raw = (px, py, pz, qw, qx, qy, qz)
        g.repeats = g.repeats + 1 if raw == g.raw else 0
        g.raw = raw
        if 0 < self.gate.freeze_frames <= g.repeats:
            g.candidates.clear()  # a frozen pose is no evidence for a re-acquisition
            return self._reject(k, t, GateReason.FROZEN)
        seen = self._last_seen[k]
        reason = None
        if seen is not None and self.gate.enabled:
            unseen = (t if g.streak_start is None else g.streak_start) - seen
            reason = self._check(k, t - seen, unseen, p3, q4)
        if reason is None:
            g.candidates.clear()
            self._accept(k, t, p3, q4)
            return "ok"
        if g.candidates and self._inconsistent(g.candidates[-1], t, p3, q4):
            g.candidates.clear()  # not the same new pose as the last rejected one: start again
        g.candidates.append(_Candidate(t, p3, q4))
        if len(g.candidates) >= max(1, self.gate.reacquire_after):
            g.candidates.clear()
            self._pos[k].t = None  # re-initialize at the new pose
            if k == 0:
                self._axis.t = None
            self._accept(k, t, p3, q4)
            self.reacquired[k] += 1
            return "reacquired"
        return self._reject(k, t, reason)

    def _reject(self, k: int, t: float, reason: str) -> str:
        g = self._gates[k]
        if g.streak_start is None:
            g.streak_start = t
        self.rejected[k][reason] += 1
        return reason

    def _check(self, k: int, dt: float, unseen: float, p: Vec3, q: Quat) -> str | None:
        """dt: since the last accepted frame (the prediction); unseen: the part of it the body was
        not seen at all (the gate's width)."""
        f = self._pos[k]
        dt = max(0.0, dt)
        x, v = f.xs, f.vs
        r = math.hypot(p[0] - x[0] - v[0] * dt, p[1] - x[1] - v[1] * dt, p[2] - x[2] - v[2] * dt)
        if not r <= self.gate.position_gate(unseen):  # NaN (an overflowing filter state): out
            return GateReason.POSITION_JUMP
        q_last = self._gates[k].q
        if q_last is not None and rotation_angle(q_last, q) > self.gate.angle_gate(unseen):
            return GateReason.ORIENTATION_JUMP
        return None

    def _inconsistent(self, prev: _Candidate, t: float, p: Vec3, q: Quat) -> bool:
        dt = t - prev.t
        a = prev.position
        return math.hypot(p[0] - a[0], p[1] - a[1], p[2] - a[2]) > self.gate.position_gate(
            dt
        ) or rotation_angle(prev.q, q) > self.gate.angle_gate(dt)

    def _accept(self, k: int, t: float, p: Vec3, q: Quat) -> None:
        self._pos[k].update(p, t)
        self._rot[k] = frames.quat_to_rot(q)
        g = self._gates[k]
        g.q = q
        g.streak_start = None
        seen = self._last_seen[k]
        self._last_seen[k] = t if seen is None else max(seen, t)
        if k == 0:
            w, x, y, z = q  # the bar axis n: the first column of R(q)
            n = (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y))
            axis = self._axis
            prev = axis.t
            axis.update(n, t)
            if prev is not None:
                # keep the filtered axis on the sphere
                a = axis.xs
                nn = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
                axis.xs = [a[0] / nn, a[1] / nn, a[2] / nn]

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
            bodies.append(BodyEstimate(np.array(f.xs), np.array(f.vs), rot, age, True))
        ax, ay, az = self._axis.xs
        nn = math.sqrt(ax * ax + ay * ay + az * az)
        n = (ax / nn, ay / nn, az / nn) if nn > 0 else (1.0, 0.0, 0.0)
        # omega = n x dn/dt, dn/dt being the filter's axis rate with its component along n removed
        vx, vy, vz = self._axis.vs
        d = vx * n[0] + vy * n[1] + vz * n[2]
        px, py, pz = vx - d * n[0], vy - d * n[1], vz - d * n[2]
        omega = (n[1] * pz - n[2] * py, n[2] * px - n[0] * pz, n[0] * py - n[1] * px)
        return StateEstimate(
            t=t,
            bar=bodies[0],
            vehicles=(bodies[1], bodies[2]),
            n=np.array(n),
            omega=np.array(omega),
            valid=valid,
        )
