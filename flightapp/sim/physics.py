"""SITL physics of the UAVs-bar system: two point-mass vehicles, a thin rigid bar, two cables.

Taut flight is the paper's model (section III): the bar is a thin rigid body (p, n, v, w with
w . n = 0), the vehicles point masses with thrust along their thrust direction r_i, and the cable
tensions T_i are the constraint forces that keep |p_i - (p + d_i n)| = l_i (eq. 4). They are computed
each step from the tangency condition (the closed form after eq. 9, generalised to external forces on
every body: gravity, drag, gusts, ground contact). Beyond the rigid model:

- cables are unilateral: a cable whose tension would turn negative goes slack (no force, free flight
  of the attachment); it re-tensions when the distance reaches l_i again, with an inelastic impulse
  (the relative radial velocity is removed, mass- and inertia-weighted);
- the bar rests on the ground plane z = 0 through three penalty contacts (both tips and the centre)
  with regularised Coulomb friction; vehicles rest on the ground through one such contact each;
- vehicles: attitude inner loop of eq. 7 (first order, gain k_r) towards the commanded thrust
  direction, first-order yaw tracking, first-order motor lag, thrust limits via ThrustModel,
  optional linear drag with a constant wind;
- disturbances: impulses, gusts (force for a duration), seeded random turbulence, cable breaks.

Integration: semi-implicit (symplectic) Euler at dt (default 1 ms), followed by an exact projection
onto the constraint manifold of the taut cables (positions and velocities, eq. 4) and of |n| = 1,
w . n = 0, |r_i| = 1. The kernel is scalar float math (no numpy in step()) for speed.

Pure: no I/O, no clock, time advances only through step(dt). Deterministic for a given seed.
World frame ENU, z up, SI units. Vehicle index 0 is the paper's vehicle 1.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.params import SystemParams
from flightapp.core.thrust import ThrustModel
from flightapp.sim.interfaces import ActuatorCommand, VehiclePort, VehicleTruth

FloatArray = NDArray[np.floating]
Vec3 = tuple[float, float, float]

DEFAULT_DT = 1e-3


class Body(StrEnum):
    """The three bodies disturbances and faults can act on."""

    BAR = "bar"
    VEHICLE1 = "vehicle1"
    VEHICLE2 = "vehicle2"


# ----------------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SimVehicleConfig:
    """Airframe properties the physics needs beyond the model's VehicleParams."""

    thrust: ThrustModel
    k_r: float = 10.0  # eq. 7 attitude inner-loop gain [1/s]
    k_yaw: float = 4.0  # first-order yaw tracking gain [1/s]
    motor_tau: float = 0.03  # first-order motor/thrust lag time constant [s]; 0 = instantaneous
    drag: float = 0.0  # linear drag coefficient [N s/m], force = -drag (v - wind)


@dataclass(frozen=True, slots=True)
class GroundConfig:
    """Penalty contact with the ground plane z = 0 (bar: tips and centre; vehicles: their point)."""

    enabled: bool = True
    frequency_hz: float = 50.0  # natural frequency of each contact spring with its share of mass
    damping_ratio: float = 1.0
    friction: float = 0.6  # Coulomb coefficient mu
    on_ground_eps: float = 2e-3  # height below which a body is reported on the ground [m]


@dataclass(frozen=True, slots=True)
class TurbulenceConfig:
    """Seeded random force on each body, piecewise constant, resampled every `interval` seconds."""

    force_std_n: dict[Body, float] = field(default_factory=dict)
    interval: float = 0.05


@dataclass(frozen=True, slots=True)
class WorldConfig:
    params: SystemParams
    vehicles: tuple[SimVehicleConfig, SimVehicleConfig]
    bar_length: float  # tip to tip [m]; the ground contacts sit at the tips and the centre
    bar_drag: float = 0.0  # [N s/m]
    wind: Vec3 = (0.0, 0.0, 0.0)  # [m/s], world
    ground: GroundConfig = field(default_factory=GroundConfig)
    turbulence: TurbulenceConfig = field(default_factory=TurbulenceConfig)
    # A taut cable whose relative radial velocity is below -slack_velocity_eps after a step (an
    # impulse pushed the bodies together) goes slack; smaller values are treated as drift.
    slack_velocity_eps: float = 1e-3  # [m/s]
    # Reference heights e3.p_i* of the integrators of eq. 8 (None: eq. 10, p_i* = d_i e1 + l_i e3).
    xi_ref_heights: tuple[float, float] | None = None
    seed: int = 0


def default_world_config(params: SystemParams, bar_length: float | None = None) -> WorldConfig:
    """A world with thrust limits of twice each vehicle's share of the hover load."""
    u_star = M.equilibrium_input(params)
    vcfg = tuple(
        SimVehicleConfig(thrust=ThrustModel(max_thrust=2.0 * float(u_star[3 * i + 2]) + 1e-9))
        for i in (0, 1)
    )
    length = bar_length if bar_length is not None else 2.0 * max(abs(params.d1), abs(params.d2))
    return WorldConfig(params=params, vehicles=(vcfg[0], vcfg[1]), bar_length=length)


# ----------------------------------------------------------------------------------------------
# Disturbances and faults (a typed schedule, so a world YAML can express it)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Impulse:
    """An instantaneous push: impulse [N s] on `body` at time t; on the bar at offset `at_d` along n."""

    t: float
    body: Body
    impulse_n_s: Vec3
    at_d: float = 0.0


@dataclass(frozen=True, slots=True)
class Gust:
    """A constant force [N] on `body` during [t, t + duration); on the bar at offset `at_d`."""

    t: float
    duration: float
    body: Body
    force_n: Vec3
    at_d: float = 0.0


@dataclass(frozen=True, slots=True)
class CableBreak:
    """Cable `cable` (0 or 1) breaks at time t and never carries tension again."""

    t: float
    cable: int


Disturbance = Impulse | Gust | CableBreak


# ----------------------------------------------------------------------------------------------
# Truth
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class BarTruth:
    t: float
    position: FloatArray  # centre of mass [m]
    velocity: FloatArray  # [m/s]
    axis: FloatArray  # n, unit
    angular_velocity: FloatArray  # w [rad/s], world, w . n = 0
    attitude: FloatArray  # rotation bar frame -> world: x = n, y horizontal (e3 x n), z = x x y
    on_ground: bool


@dataclass(frozen=True, slots=True)
class BodyPose:
    """Pose of one body for the mocap emitter (world ENU, m; quaternion (w, x, y, z))."""

    name: str
    position: Vec3
    quaternion: tuple[float, float, float, float]


def bar_rotation(n: FloatArray) -> FloatArray:
    """Rotation whose x axis is the bar axis n and whose y axis is horizontal (z = x x y, upward)."""
    x = np.asarray(n, dtype=float)
    x = x / np.linalg.norm(x)
    y = np.array([-x[1], x[0], 0.0])  # e3 x n
    ny = float(np.linalg.norm(y))
    if ny < 1e-9:  # bar vertical: pick world y
        y = np.array([0.0, 1.0, 0.0])
        y = y - (y @ x) * x
        ny = float(np.linalg.norm(y))
    y = y / ny
    return np.column_stack([x, y, np.cross(x, y)])


def yaw_of_attitude(R: FloatArray) -> float:
    """Inverse of frames.thrust_dir_yaw_to_rot for the heading: the heading h is horizontal and
    orthogonal to the body y axis, h = y_b x e3 / |.|, so yaw = atan2(-y_b.x, y_b.y)."""
    return math.atan2(-float(R[0, 1]), float(R[1, 1]))


def _rot_from_dir_yaw(rx: float, ry: float, rz: float, yaw: float) -> FloatArray:
    hx, hy = math.cos(yaw), math.sin(yaw)
    # y_b = r x h (h = (hx, hy, 0))
    yx, yy, yz = -rz * hy, rz * hx, rx * hy - ry * hx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz)
    if ny < 1e-9:
        yx, yy, yz = ry, -rx, 0.0  # r x e3
        ny = math.sqrt(yx * yx + yy * yy) or 1.0
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    xx, xy, xz = yy * rz - yz * ry, yz * rx - yx * rz, yx * ry - yy * rx  # y_b x r
    return np.array([[xx, yx, rx], [xy, yy, ry], [xz, yz, rz]])


# ----------------------------------------------------------------------------------------------
# Vehicle state and port
# ----------------------------------------------------------------------------------------------


class _Vehicle:
    """Mutable per-vehicle state (scalars for the kernel)."""

    __slots__ = (
        "armed",
        "f_cmd",
        "force_mode",
        "rd",
        "u",
        "yaw_d",
    )

    def __init__(self) -> None:
        self.armed = False
        self.f_cmd = 0.0  # commanded thrust [N] after the thrust model
        self.rd: Vec3 = (0.0, 0.0, 1.0)  # commanded thrust direction
        self.yaw_d = 0.0
        self.force_mode = False  # paper-ideal input u (section III) instead of ActuatorCommand
        self.u: Vec3 = (0.0, 0.0, 0.0)


class _Port:
    """VehiclePort of one tethered vehicle."""

    def __init__(self, world: World, i: int) -> None:
        self._world = world
        self._i = i

    def truth(self) -> VehicleTruth:
        return self._world.vehicle_truth(self._i)

    def command(self, cmd: ActuatorCommand) -> None:
        self._world.command(self._i, cmd)


# ----------------------------------------------------------------------------------------------
# The world
# ----------------------------------------------------------------------------------------------

# Layout of World._x, one flat list of plain floats (the kernel is scalar math for speed). The
# kernel unpacks a block into named locals, e.g. `px, py, pz, nx, ... = x[_BAR]`, and writes it back
# whole; everything else indexes by these names.
# The bar: p, n, v, w (eq. 1's p, n, v, w).
_BAR = slice(0, 12)
_BAR_P, _BAR_N, _BAR_V, _BAR_W = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
_BAR_VW = slice(6, 12)  # v and w together
# Vehicle i: a block of _NV floats from _VEH[i]: p_i, v_i, r_i (eq. 1), yaw_i, produced thrust F_i,
# the integrator xi_i of eq. 8; offsets inside the block:
_NV = 12
_OFF_P, _OFF_V, _OFF_R, _OFF_YAW, _OFF_F, _OFF_XI = 0, 3, 6, 9, 10, 11
_VEH = (12, 24)
_VEH_BLOCK = tuple(slice(b, b + _NV) for b in _VEH)
_VEH_P = tuple(slice(b + _OFF_P, b + _OFF_P + 3) for b in _VEH)
_VEH_V = tuple(slice(b + _OFF_V, b + _OFF_V + 3) for b in _VEH)
_VEH_R = tuple(slice(b + _OFF_R, b + _OFF_R + 3) for b in _VEH)
_VEH_PV = tuple(slice(b + _OFF_P, b + _OFF_V + 3) for b in _VEH)  # p_i and v_i together
_VEH_Z = tuple(b + _OFF_P + 2 for b in _VEH)  # height of p_i
_VEH_YAW = tuple(b + _OFF_YAW for b in _VEH)
_VEH_F = tuple(b + _OFF_F for b in _VEH)
_VEH_XI = tuple(b + _OFF_XI for b in _VEH)
_NX = 12 + 2 * _NV


class World:
    """Two vehicles + the bar. step(dt) advances time; commands arrive through vehicle_port(i)."""

    def __init__(
        self,
        config: WorldConfig,
        z0: FloatArray | None = None,
        *,
        yaw0: tuple[float, float] = (0.0, 0.0),
        thrust0: tuple[float, float] | None = None,
        disturbances: Sequence[Disturbance] = (),
    ) -> None:
        """z0: initial state as the core's 32-vector (eq. 1). Cables with |q_i| >= l_i - 1e-9 start
        taut, shorter ones slack. Default: resting on the ground (see on_ground_state()).
        thrust0: initial produced thrust per vehicle [N] (default: 0 on the ground, else the
        vertical component of the equilibrium input u* of eq. 11)."""
        self.cfg = config
        prm = config.params
        self._prm = prm
        self.t = 0.0
        self._veh = (_Vehicle(), _Vehicle())
        self._broken = [False, False]
        self._taut = [False, False]
        self._T = [0.0, 0.0]
        self._normal = [0.0, 0.0]  # vehicle ground normal force
        self._rdot = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        self._yawdot = [0.0, 0.0]
        self._rng = random.Random(config.seed)
        self._turb_f = [0.0] * 9
        self._turb_next = 0.0
        self._events: list[Impulse | CableBreak] = []
        self._gusts: list[Gust] = []
        self._alpha_dt = -1.0
        self._alpha = (0.0, 0.0)
        if config.xi_ref_heights is None:
            self._h = (prm.l1, prm.l2)
        else:
            self._h = config.xi_ref_heights
        g = config.ground
        w0 = 2 * math.pi * g.frequency_hz
        # per-contact stiffness/damping: bar 1/3 of its mass per contact, vehicles their own
        self._k_bar = prm.m / 3 * w0 * w0
        self._c_bar = 2 * g.damping_ratio * prm.m / 3 * w0
        self._k_veh = (prm.m1 * w0 * w0, prm.m2 * w0 * w0)
        self._c_veh = (2 * g.damping_ratio * prm.m1 * w0, 2 * g.damping_ratio * prm.m2 * w0)
        for d in disturbances:
            self.schedule(d)
        if z0 is None:
            z0 = on_ground_state(prm)
        self._x = [0.0] * _NX
        self.set_state(z0, yaw=yaw0, thrust=thrust0)

    # ------------------------------------------------------------------ state in / out
    def set_state(
        self,
        z: FloatArray,
        *,
        yaw: tuple[float, float] = (0.0, 0.0),
        thrust: tuple[float, float] | None = None,
    ) -> None:
        """Overwrite the state from a core 32-vector (eq. 1); cable modes re-derived from lengths."""
        z = np.asarray(z, dtype=float)
        x = self._x
        x[_BAR_P] = z[M.P].tolist()
        x[_BAR_N] = z[M.N].tolist()
        x[_BAR_V] = z[M.V].tolist()
        x[_BAR_W] = z[M.W].tolist()
        u_star = M.equilibrium_input(self._prm)
        for i in (0, 1):
            x[_VEH_P[i]] = z[M.POS[i]].tolist()
            x[_VEH_V[i]] = z[M.VEL[i]].tolist()
            x[_VEH_R[i]] = z[M.THR[i]].tolist()
            x[_VEH_YAW[i]] = yaw[i]
            if thrust is not None:
                x[_VEH_F[i]] = thrust[i]
            else:
                x[_VEH_F[i]] = 0.0 if z[M.POS[i]][2] <= 1e-6 else float(u_star[3 * i + 2])
            x[_VEH_XI[i]] = float(z[M.XI[i]])
            q = M.cable_vector(z, self._prm, i)
            self._taut[i] = (not self._broken[i]) and float(np.sqrt(q @ q)) >= self._prm.vehicles[
                i
            ].cable_length - 1e-9
            v = self._veh[i]
            rx, ry, rz = x[_VEH_R[i]]
            v.rd = (float(rx), float(ry), float(rz))
            v.yaw_d = yaw[i]
            v.f_cmd = x[_VEH_F[i]]

    def set_xi_ref_heights(self, h1: float, h2: float) -> None:
        """Reference heights e3.p_i* of the integrators of eq. 8 (change with the bar reference)."""
        self._h = (h1, h2)

    def state_z(self) -> FloatArray:
        """The true state as the core's 32-vector z (eq. 1). On the manifold Z (eq. 3) only while
        both cables are taut."""
        x = self._x
        z = np.empty(M.STATE_DIM)
        z[M.P] = x[_BAR_P]
        z[M.N] = x[_BAR_N]
        z[M.V] = x[_BAR_V]
        z[M.W] = x[_BAR_W]
        for i in (0, 1):
            z[M.POS[i]] = x[_VEH_P[i]]
            z[M.VEL[i]] = x[_VEH_V[i]]
            z[M.THR[i]] = x[_VEH_R[i]]
            z[M.XI[i]] = x[_VEH_XI[i]]
        return z

    def tensions(self) -> tuple[float, float]:
        """Cable tensions [N] of the last step (0 when slack or broken)."""
        return self._T[0], self._T[1]

    def cable_taut(self) -> tuple[bool, bool]:
        return self._taut[0], self._taut[1]

    def cable_broken(self) -> tuple[bool, bool]:
        return self._broken[0], self._broken[1]

    def vehicle_on_ground(self, i: int) -> bool:
        return self._x[_VEH_Z[i]] <= self.cfg.ground.on_ground_eps and self.cfg.ground.enabled

    def bar_on_ground(self) -> bool:
        if not self.cfg.ground.enabled:
            return False
        pz = self._x[_BAR_P][2]
        nz = self._x[_BAR_N][2]
        half = 0.5 * self.cfg.bar_length
        low = min(pz - half * abs(nz), pz)
        return low <= self.cfg.ground.on_ground_eps

    def contact_speeds(self) -> tuple[float, float, float]:
        """Speeds of the lowest point of the bar (its lower tip) and of each vehicle [m/s]."""
        x = self._x
        _px, _py, _pz, nx, ny, nz, vx, vy, vz, wx, wy, wz = x[_BAR]
        half = 0.5 * self.cfg.bar_length
        s = half if nz < 0 else -half  # the tip along +n is the lower one when n points down
        # v_tip = v + w x (s n)
        nx, ny, nz = s * nx, s * ny, s * nz
        vx = vx + wy * nz - wz * ny
        vy = vy + wz * nx - wx * nz
        vz = vz + wx * ny - wy * nx
        out = [math.sqrt(vx * vx + vy * vy + vz * vz)]
        for i in (0, 1):
            vix, viy, viz = x[_VEH_V[i]]
            out.append(math.sqrt(vix**2 + viy**2 + viz**2))
        return out[0], out[1], out[2]

    def bar_truth(self) -> BarTruth:
        x = self._x
        n = np.array(x[_BAR_N])
        return BarTruth(
            t=self.t,
            position=np.array(x[_BAR_P]),
            velocity=np.array(x[_BAR_V]),
            axis=n,
            angular_velocity=np.array(x[_BAR_W]),
            attitude=bar_rotation(n),
            on_ground=self.bar_on_ground(),
        )

    def vehicle_attitude(self, i: int) -> FloatArray:
        x = self._x
        rx, ry, rz = x[_VEH_R[i]]
        return _rot_from_dir_yaw(rx, ry, rz, x[_VEH_YAW[i]])

    def vehicle_truth(self, i: int) -> VehicleTruth:
        """The vehicle's true state. Scalar math: the mock autopilots ask for it several hundred
        times per simulated second (numpy on 3-vectors cost ~300 us a call, a tenth of a lockstep
        flight)."""
        x = self._x
        rx, ry, rz = x[_VEH_R[i]]
        yaw = x[_VEH_YAW[i]]
        R = _rot_from_dir_yaw(rx, ry, rz, yaw)
        # Body rate: w = r x rdot + s r, s the spin about r from the yaw rate (see docs/sim.md).
        rdx, rdy, rdz = self._rdot[i]
        ybx, yby, ybz = float(R[0, 1]), float(R[1, 1]), float(R[2, 1])
        c, sn = math.cos(yaw), math.sin(yaw)  # h = (c, sn, 0)
        ydot = self._yawdot[i]
        hdx, hdy = -ydot * sn, ydot * c
        # |r x h|
        cx, cy, cz = -rz * sn, rz * c, rx * sn - ry * c
        wn = math.sqrt(cx * cx + cy * cy + cz * cz)
        r_h = rx * c + ry * sn
        rdot_yb = rdx * ybx + rdy * yby + rdz * ybz
        s = ((hdx * ybx + hdy * yby) - r_h * rdot_yb) / wn if wn > 1e-9 else 0.0
        wx = ry * rdz - rz * rdy + s * rx
        wy = rz * rdx - rx * rdz + s * ry
        wz = rx * rdy - ry * rdx + s * rz
        return VehicleTruth(
            t=self.t,
            position=np.array(x[_VEH_P[i]]),
            velocity=np.array(x[_VEH_V[i]]),
            attitude=R,
            angular_rate_body=R.T @ np.array((wx, wy, wz)),
            on_ground=self.vehicle_on_ground(i),
            thrust_n=x[_VEH_F[i]],
        )

    def body_poses(self) -> tuple[BodyPose, BodyPose, BodyPose]:
        """Poses of bar, vehicle 1, vehicle 2 (what a mocap system would track)."""
        from flightapp.frames import rot_to_quat

        x = self._x
        qb = rot_to_quat(bar_rotation(np.array(x[_BAR_N])))
        px, py, pz = x[_BAR_P]
        out = [BodyPose("bar", (px, py, pz), _q4(qb))]
        for i in (0, 1):
            q = rot_to_quat(self.vehicle_attitude(i))
            pix, piy, piz = x[_VEH_P[i]]
            out.append(BodyPose(f"vehicle{i + 1}", (pix, piy, piz), _q4(q)))
        return out[0], out[1], out[2]

    # ------------------------------------------------------------------ commands
    def vehicle_port(self, i: int) -> VehiclePort:
        return _Port(self, i)

    def command(self, i: int, cmd: ActuatorCommand) -> None:
        """ActuatorCommand: desired body FLU -> ENU attitude and normalised throttle."""
        v = self._veh[i]
        R = np.asarray(cmd.attitude, dtype=float)
        rd = R[:, 2]
        nr = float(np.linalg.norm(rd))
        v.force_mode = False
        v.armed = bool(cmd.armed)
        if nr > 0 and math.isfinite(nr):
            v.rd = (float(rd[0]) / nr, float(rd[1]) / nr, float(rd[2]) / nr)
            v.yaw_d = yaw_of_attitude(R)
        thr = float(cmd.throttle)
        if not math.isfinite(thr):
            thr = 0.0
        v.f_cmd = self.cfg.vehicles[i].thrust.force(thr) if v.armed else 0.0

    def command_force(self, i: int, u_world: FloatArray | Sequence[float]) -> None:
        """The paper's ideal input u_i (section III): produced force (u_i . r_i) r_i, no lag, no
        limits, r_i tracks u_i/|u_i| by eq. 7. For tests and model-level closed loops."""
        v = self._veh[i]
        u = (float(u_world[0]), float(u_world[1]), float(u_world[2]))
        v.force_mode = True
        v.armed = True
        v.u = u
        nu = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        if nu > 0:
            v.rd = (u[0] / nu, u[1] / nu, u[2] / nu)

    # ------------------------------------------------------------------ disturbances
    def schedule(self, d: Disturbance) -> None:
        if isinstance(d, Gust):
            self._gusts.append(d)
        else:
            self._events.append(d)
            self._events.sort(key=lambda e: e.t)

    def apply_impulse(self, body: Body, impulse_n_s: Vec3, at_d: float = 0.0) -> None:
        """Push a body now (instantaneous change of momentum); cables respond at the next step."""
        x = self._x
        jx, jy, jz = impulse_n_s
        prm = self._prm
        if body is Body.BAR:
            vx, vy, vz = x[_BAR_V]
            x[_BAR_V] = (vx + jx / prm.m, vy + jy / prm.m, vz + jz / prm.m)
            if at_d:
                nx, ny, nz = x[_BAR_N]
                wx, wy, wz = x[_BAR_W]
                k = at_d / prm.J
                # dw = d n x J_imp / J, projected orthogonal to n (automatically)
                x[_BAR_W] = (
                    wx + k * (ny * jz - nz * jy),
                    wy + k * (nz * jx - nx * jz),
                    wz + k * (nx * jy - ny * jx),
                )
        else:
            i = 0 if body is Body.VEHICLE1 else 1
            mi = prm.vehicles[i].mass
            vix, viy, viz = x[_VEH_V[i]]
            x[_VEH_V[i]] = (vix + jx / mi, viy + jy / mi, viz + jz / mi)
        self._velocity_projection()

    def break_cable(self, cable: int) -> None:
        self._broken[cable] = True
        self._taut[cable] = False
        self._T[cable] = 0.0

    def _process_events(self) -> None:
        ev = self._events
        while ev and ev[0].t <= self.t + 1e-12:
            e = ev.pop(0)
            if isinstance(e, Impulse):
                self.apply_impulse(e.body, e.impulse_n_s, e.at_d)
            else:
                self.break_cable(e.cable)

    def _external_extra(self) -> tuple[list[float], list[float]]:
        """Gust and turbulence forces: 9 force components (bar, v1, v2) and the bar torque."""
        x = self._x
        t = self.t
        turb = self.cfg.turbulence
        if turb.force_std_n and t >= self._turb_next:
            self._turb_next = t + turb.interval
            g = self._rng.gauss
            tf = [0.0] * 9
            tz = [0.0] * 3
            for b, s in sorted(turb.force_std_n.items()):
                self._add_force(tf, tz, b, (g(0.0, s), g(0.0, s), g(0.0, s)), 0.0, x)
            self._turb_f = tf
        f = list(self._turb_f)
        tq = [0.0, 0.0, 0.0]
        for gst in self._gusts:
            if gst.t <= t < gst.t + gst.duration:
                self._add_force(f, tq, gst.body, gst.force_n, gst.at_d, x)
        return f, tq

    @staticmethod
    def _add_force(
        f: list[float], tq: list[float], body: Body, fv: Vec3, at_d: float, x: list[float]
    ) -> None:
        k = 0 if body is Body.BAR else (3 if body is Body.VEHICLE1 else 6)
        f[k] += fv[0]
        f[k + 1] += fv[1]
        f[k + 2] += fv[2]
        if k == 0 and at_d:
            nx, ny, nz = x[_BAR_N]
            tq[0] += at_d * (ny * fv[2] - nz * fv[1])
            tq[1] += at_d * (nz * fv[0] - nx * fv[2])
            tq[2] += at_d * (nx * fv[1] - ny * fv[0])

    # ------------------------------------------------------------------ the kernel
    def run(self, duration: float, dt: float = DEFAULT_DT) -> None:
        n = round(duration / dt)
        for _ in range(n):
            self.step(dt)

    def step(self, dt: float = DEFAULT_DT) -> None:
        """Advance by dt: forces, constraint tensions, semi-implicit Euler, projection."""
        if self._events and self._events[0].t <= self.t + 1e-12:
            self._process_events()
        cfg = self.cfg
        prm = self._prm
        g = prm.g
        m, J = prm.m, prm.J
        x = self._x
        t = self.t

        if dt != self._alpha_dt:
            self._alpha_dt = dt
            self._alpha = tuple(  # type: ignore[assignment]
                1.0 - math.exp(-dt / vc.motor_tau) if vc.motor_tau > 0 else 1.0
                for vc in cfg.vehicles
            )

        px, py, pz, nx, ny, nz, vx, vy, vz, wx, wy, wz = x[_BAR]

        # --- external (non-cable) forces on the bar: gravity, drag, gusts, ground; torque about c.o.m.
        Fbx, Fby, Fbz = 0.0, 0.0, -m * g
        tqx = tqy = tqz = 0.0
        wind = cfg.wind
        if cfg.bar_drag:
            c = cfg.bar_drag
            Fbx -= c * (vx - wind[0])
            Fby -= c * (vy - wind[1])
            Fbz -= c * (vz - wind[2])
        extra: list[float] | None = None
        if self._gusts or cfg.turbulence.force_std_n:
            extra, etq = self._external_extra()
            Fbx += extra[0]
            Fby += extra[1]
            Fbz += extra[2]
            tqx, tqy, tqz = etq
        # w x n (attachment velocities)
        wnx = wy * nz - wz * ny
        wny = wz * nx - wx * nz
        wnz = wx * ny - wy * nx
        gcfg = cfg.ground
        contacts: list[tuple[float, float]] = []  # (d along n, normal force) of the bar contacts
        if gcfg.enabled:
            half = 0.5 * cfg.bar_length
            kb, cb = self._k_bar, self._c_bar
            for dk in (-half, 0.0, half):
                cz = pz + dk * nz
                if cz < 0.0:
                    N = -kb * cz - cb * (vz + dk * wnz)
                    if N > 0.0:
                        contacts.append((dk, N))
                        Fbz += N
                        if dk:
                            tqx += dk * ny * N
                            tqy -= dk * nx * N

        # --- vehicles: produced thrust, attitude loop (eq. 7), yaw, external forces
        veh_f: list[tuple[float, float, float]] = []
        upd: list[tuple[float, float, float, float, float, bool]] = []  # rdot, yawdot, F_new, rest
        for i in (0, 1):
            vc = cfg.vehicles[i]
            cmd = self._veh[i]
            mi = prm.vehicles[i].mass
            _pix, _piy, piz, vix, viy, viz, rx, ry, rz, yaw, F_prod, _xi = x[_VEH_BLOCK[i]]
            if cmd.force_mode:
                u0, u1, u2 = cmd.u
                F = u0 * rx + u1 * ry + u2 * rz  # ubar = (u . r) r
                Fnew = F
            else:
                F = F_prod
                Fnew = F + (cmd.f_cmd - F) * self._alpha[i]
            fx, fy, fz = F * rx, F * ry, F * rz - mi * g
            if cmd.armed:
                # eq. 7: rdot = k_r (I - r r^T) rd
                dx_, dy_, dz_ = cmd.rd
                dot = rx * dx_ + ry * dy_ + rz * dz_
                k = vc.k_r
                rdx, rdy, rdz = k * (dx_ - dot * rx), k * (dy_ - dot * ry), k * (dz_ - dot * rz)
                ew = (cmd.yaw_d - yaw + math.pi) % (2 * math.pi) - math.pi
                ydot = vc.k_yaw * ew
            else:
                rdx = rdy = rdz = ydot = 0.0
            if vc.drag:
                fx -= vc.drag * (vix - wind[0])
                fy -= vc.drag * (viy - wind[1])
                fz -= vc.drag * (viz - wind[2])
            if extra is not None:
                fx += extra[3 + 3 * i]
                fy += extra[4 + 3 * i]
                fz += extra[5 + 3 * i]
            resting = False
            N = 0.0
            if gcfg.enabled and piz < 0.0:
                N = -self._k_veh[i] * piz - self._c_veh[i] * viz
                if N > 0.0:
                    fz += N
                    resting = True
                else:
                    N = 0.0
            self._normal[i] = N
            veh_f.append((fx, fy, fz))
            upd.append((rdx, rdy, rdz, ydot, Fnew, resting))

        # --- cable tensions: constraint forces of the taut cables (closed form after eq. 9,
        # generalised to external forces on every body; derivation in docs/sim.md)
        T = self._tensions(x, veh_f, (Fbx, Fby, Fbz), (tqx, tqy, tqz), wnx, wny, wnz)
        self._T[0], self._T[1] = T

        # --- accelerations and semi-implicit Euler
        ax, ay, az = Fbx / m, Fby / m, Fbz / m
        dwx, dwy, dwz = tqx / J, tqy / J, tqz / J
        for i in (0, 1):
            Ti = T[i]
            if Ti == 0.0:
                continue
            di = prm.vehicles[i].d
            pix, piy, piz = x[_VEH_P[i]]
            qx = pix - px - di * nx
            qy = piy - py - di * ny
            qz = piz - pz - di * nz
            L = math.sqrt(qx * qx + qy * qy + qz * qz)
            ex, ey, ez = qx / L, qy / L, qz / L
            ax += Ti * ex / m
            ay += Ti * ey / m
            az += Ti * ez / m
            k = di * Ti / J
            dwx += k * (ny * ez - nz * ey)
            dwy += k * (nz * ex - nx * ez)
            dwz += k * (nx * ey - ny * ex)
            fx, fy, fz = veh_f[i]
            veh_f[i] = (fx - Ti * ex, fy - Ti * ey, fz - Ti * ez)

        # velocities first (semi-implicit Euler), then Coulomb friction as velocity-level impulses
        # bounded by mu N dt (true stiction, no creep), then positions with the new velocities
        vx += ax * dt
        vy += ay * dt
        vz += az * dt
        wx += dwx * dt
        wy += dwy * dt
        wz += dwz * dt
        vveh: list[list[float]] = []
        for i in (0, 1):
            mi = prm.vehicles[i].mass
            fx, fy, fz = veh_f[i]
            vix, viy, viz = x[_VEH_V[i]]
            vv = [vix + fx / mi * dt, viy + fy / mi * dt, viz + fz / mi * dt]
            Ni = self._normal[i]
            if Ni > 0.0:
                _friction_point(vv, mi, gcfg.friction * Ni * dt)
            vveh.append(vv)
        if contacts:
            vx, vy, vz, wx, wy, wz = _bar_friction(
                (vx, vy, vz, wx, wy, wz), (nx, ny, nz), contacts, m, J, gcfg.friction * dt
            )
        px += vx * dt
        py += vy * dt
        pz += vz * dt
        # rotate n about w by |w| dt (exact for constant w; w is orthogonal to n)
        wn2 = wx * wx + wy * wy + wz * wz
        if wn2 > 0.0:
            wn = math.sqrt(wn2)
            th = wn * dt
            c, s = math.cos(th), math.sin(th) / wn
            cx_, cy_, cz_ = wy * nz - wz * ny, wz * nx - wx * nz, wx * ny - wy * nx
            nx, ny, nz = c * nx + s * cx_, c * ny + s * cy_, c * nz + s * cz_
        inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx * inv, ny * inv, nz * inv
        wd = wx * nx + wy * ny + wz * nz
        wx, wy, wz = wx - wd * nx, wy - wd * ny, wz - wd * nz
        x[_BAR] = (px, py, pz, nx, ny, nz, vx, vy, vz, wx, wy, wz)

        for i in (0, 1):
            rdx, rdy, rdz, ydot, Fnew, resting = upd[i]
            vvx, vvy, vvz = vveh[i]
            pix, piy, zi, _vix, _viy, _viz, rx, ry, rz, yaw, _F, xi = x[_VEH_BLOCK[i]]
            if resting:
                # landing gear on the ground: the vehicle stays level (yaw still tracks)
                rx, ry, rz = 0.0, 0.0, 1.0
                rdx = rdy = rdz = 0.0
            else:
                rx, ry, rz = rx + rdx * dt, ry + rdy * dt, rz + rdz * dt
                inv = 1.0 / math.sqrt(rx * rx + ry * ry + rz * rz)
                rx, ry, rz = rx * inv, ry * inv, rz * inv
            self._rdot[i] = (rdx, rdy, rdz)
            self._yawdot[i] = ydot
            x[_VEH_BLOCK[i]] = (
                pix + vvx * dt,
                piy + vvy * dt,
                zi + vvz * dt,
                vvx,
                vvy,
                vvz,
                rx,
                ry,
                rz,
                (yaw + ydot * dt + math.pi) % (2 * math.pi) - math.pi,
                Fnew,
                xi + (zi - self._h[i]) * dt,  # eq. 8 (with the pre-step height: explicit)
            )

        self.t = t + dt
        self._project(True)

    def _tensions(
        self,
        x: list[float],
        veh_f: list[tuple[float, float, float]],
        Fb: Vec3,
        tq: Vec3,
        wnx: float,
        wny: float,
        wnz: float,
    ) -> tuple[float, float]:
        """Solve M_T T = rhs over the taut cables; drop a cable whose tension would be negative.

        With q_i = p_i - (p + d_i n), n_i = q_i/l_i, the tangency condition (|q_i|^2)'' = 0 gives
            T_i/m_i + sum_j T_j n_i.n_j/m + d_i sum_j d_j T_j a_i.a_j/J
              = n_i.F_i/m_i - n_i.F/m - d_i n_i.(tau x n)/J + d_i |w|^2 n.n_i + |q_i'|^2/l_i
        (a_i = n x n_i; F_i, F, tau: non-cable forces/torque). Times m this is the paper's M_T and,
        with F_i = ubar_i - m_i g e3, F = -m g e3, tau = 0, exactly its right-hand side.
        """
        taut = self._taut
        if not (taut[0] or taut[1]):
            return 0.0, 0.0
        prm = self._prm
        m, J = prm.m, prm.J
        px, py, pz, nx, ny, nz, vx, vy, vz, wx, wy, wz = x[_BAR]
        Fbx, Fby, Fbz = Fb
        # (tau x n) / J
        tnx = (tq[1] * nz - tq[2] * ny) / J
        tny = (tq[2] * nx - tq[0] * nz) / J
        tnz = (tq[0] * ny - tq[1] * nx) / J
        ww = wx * wx + wy * wy + wz * wz
        e: list[Vec3] = []
        a: list[Vec3] = []
        rhs = [0.0, 0.0]
        for i in (0, 1):
            vp = prm.vehicles[i]
            if not taut[i]:
                e.append((0.0, 0.0, 0.0))
                a.append((0.0, 0.0, 0.0))
                continue
            di, li, mi = vp.d, vp.cable_length, vp.mass
            pix, piy, piz, vix, viy, viz = x[_VEH_PV[i]]
            qx = pix - px - di * nx
            qy = piy - py - di * ny
            qz = piz - pz - di * nz
            L = math.sqrt(qx * qx + qy * qy + qz * qz)
            ex, ey, ez = qx / L, qy / L, qz / L
            rx = vix - vx - di * wnx
            ry = viy - vy - di * wny
            rz = viz - vz - di * wnz
            fx, fy, fz = veh_f[i]
            en = ex * nx + ey * ny + ez * nz
            rhs[i] = (
                m / mi * (ex * fx + ey * fy + ez * fz)
                - (ex * Fbx + ey * Fby + ez * Fbz)
                - m * di * (ex * tnx + ey * tny + ez * tnz)
                + m * di * ww * en
                + m * (rx * rx + ry * ry + rz * rz) / li
            )
            e.append((ex, ey, ez))
            a.append((ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex))
        d1, d2 = prm.d1, prm.d2
        a1, a2 = a
        M11 = m / prm.m1 + 1.0 + m * d1 * d1 / J * (a1[0] * a1[0] + a1[1] * a1[1] + a1[2] * a1[2])
        M22 = m / prm.m2 + 1.0 + m * d2 * d2 / J * (a2[0] * a2[0] + a2[1] * a2[1] + a2[2] * a2[2])
        e1, e2 = e
        M12 = (e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]) + m * d1 * d2 / J * (
            a1[0] * a2[0] + a1[1] * a2[1] + a1[2] * a2[2]
        )
        T1, T2 = _solve2(taut[0], taut[1], M11, M12, M22, rhs[0], rhs[1])
        if T1 < 0.0 or T2 < 0.0:
            # unilateral: a cable that would have to push goes slack; re-solve with the other
            if T1 < 0.0 and T2 < 0.0:
                taut[0] = taut[1] = False
                return 0.0, 0.0
            k = 0 if T1 < 0.0 else 1
            taut[k] = False
            T1, T2 = _solve2(taut[0], taut[1], M11, M12, M22, rhs[0], rhs[1])
            if T1 < 0.0 or T2 < 0.0:
                taut[0] = taut[1] = False
                return 0.0, 0.0
        return T1, T2

    def _velocity_projection(self) -> None:
        self._project(False)

    def _project(self, positions: bool) -> None:
        """Projection onto the taut-cable manifold (eq. 4), after each step and each impulse.

        Positions (positions=True): each vehicle on a taut cable is put at exactly l_i from its
        attachment point; a slack cable reaching its length becomes taut here.
        Velocities: the relative radial velocity s_i = n_i . q_i' of the taut cables is removed by a
        mass- and inertia-weighted impulse Lambda = m M_T^{-1} s (the paper's M_T: inelastic
        re-tensioning, and drift control). A taut cable closing faster than slack_velocity_eps, or
        needing a pushing impulse, goes slack instead.
        """
        taut = self._taut
        broken = self._broken
        x = self._x
        prm = self._prm
        m, J = prm.m, prm.J
        px, py, pz, nx, ny, nz, vx, vy, vz, wx, wy, wz = x[_BAR]
        wnx = wy * nz - wz * ny
        wny = wz * nx - wx * nz
        wnz = wx * ny - wy * nx
        eps = self.cfg.slack_velocity_eps
        zero = (0.0, 0.0, 0.0)
        e: list[Vec3] = [zero, zero]
        a: list[Vec3] = [zero, zero]
        s = [0.0, 0.0]
        for i in (0, 1):
            if broken[i] or not (taut[i] or positions):
                continue
            vp = prm.vehicles[i]
            di = vp.d
            ax_, ay_, az_ = px + di * nx, py + di * ny, pz + di * nz
            pix, piy, piz, vix, viy, viz = x[_VEH_PV[i]]
            qx, qy, qz = pix - ax_, piy - ay_, piz - az_
            L = math.sqrt(qx * qx + qy * qy + qz * qz)
            if L == 0.0:
                continue
            ex, ey, ez = qx / L, qy / L, qz / L
            if positions:
                li = vp.cable_length
                if not taut[i]:
                    if li > L:
                        continue
                    taut[i] = True
                x[_VEH_P[i]] = (ax_ + li * ex, ay_ + li * ey, az_ + li * ez)
            si = (
                ex * (vix - vx - di * wnx) + ey * (viy - vy - di * wny) + ez * (viz - vz - di * wnz)
            )
            if si < -eps:
                taut[i] = False
                continue
            s[i] = si
            e[i] = (ex, ey, ez)
            a[i] = (ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex)
        if not (taut[0] or taut[1]):
            return
        d1, d2 = prm.d1, prm.d2
        a1, a2 = a
        e1, e2 = e
        M11 = m / prm.m1 + 1.0 + m * d1 * d1 / J * (a1[0] * a1[0] + a1[1] * a1[1] + a1[2] * a1[2])
        M22 = m / prm.m2 + 1.0 + m * d2 * d2 / J * (a2[0] * a2[0] + a2[1] * a2[1] + a2[2] * a2[2])
        M12 = (e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]) + m * d1 * d2 / J * (
            a1[0] * a2[0] + a1[1] * a2[1] + a1[2] * a2[2]
        )
        L1, L2 = _solve2(taut[0], taut[1], M11, M12, M22, m * s[0], m * s[1])
        lam_min = -eps * min(m, prm.m1, prm.m2)
        if taut[0] and taut[1] and (lam_min > L1 or lam_min > L2):
            k = 0 if L1 < L2 else 1
            taut[k] = False
            L1, L2 = _solve2(taut[0], taut[1], M11, M12, M22, m * s[0], m * s[1])
        lam = (L1, L2)
        for i in (0, 1):
            li = lam[i]
            if not taut[i] or li == 0.0:
                continue
            mi = prm.vehicles[i].mass
            ex, ey, ez = e[i]
            vix, viy, viz = x[_VEH_V[i]]
            x[_VEH_V[i]] = (vix - li * ex / mi, viy - li * ey / mi, viz - li * ez / mi)
            # the impulse's reaction on the bar, read back from x: the other cable's is in it
            vx, vy, vz, wx, wy, wz = x[_BAR_VW]
            kw = prm.vehicles[i].d * li / J
            ai = a[i]
            x[_BAR_VW] = (
                vx + li * ex / m,
                vy + li * ey / m,
                vz + li * ez / m,
                wx + kw * ai[0],
                wy + kw * ai[1],
                wz + kw * ai[2],
            )


def _friction_point(v: list[float], mass: float, p_max: float) -> None:
    """Horizontal Coulomb impulse on a point mass: stop it if |m v_t| <= mu N dt, else slow it."""
    vt = math.sqrt(v[0] * v[0] + v[1] * v[1])
    if vt == 0.0:
        return
    k = 1.0 if mass * vt <= p_max else p_max / (mass * vt)
    v[0] -= k * v[0]
    v[1] -= k * v[1]


def _bar_friction(
    vw: tuple[float, float, float, float, float, float],
    n: Vec3,
    contacts: list[tuple[float, float]],
    m: float,
    J: float,
    mu_dt: float,
) -> tuple[float, float, float, float, float, float]:
    """Coulomb friction impulses at the bar's ground contacts (two Gauss-Seidel sweeps).

    A horizontal impulse P at d n changes the contact velocity by K P with
    K = I/m + d^2/J (I - n n^T); K^-1 = (I + (b/a) n n^T)/(a + b), a = 1/m, b = d^2/J.
    Each contact's impulse stops its sliding, clamped to |P| <= mu N dt (accumulated).
    """
    vx, vy, vz, wx, wy, wz = vw
    nx, ny, nz = n
    acc = [[0.0, 0.0] for _ in contacts]
    a = 1.0 / m
    for _sweep in range(2):
        for c, (dk, N) in enumerate(contacts):
            # contact point velocity v + d w x n, horizontal part
            cvx = vx + dk * (wy * nz - wz * ny)
            cvy = vy + dk * (wz * nx - wx * nz)
            b = dk * dk / J
            nv = nx * cvx + ny * cvy
            r = b / a
            Px = -(cvx + r * nv * nx) / (a + b)
            Py = -(cvy + r * nv * ny) / (a + b)
            ox, oy = acc[c]
            tx, ty = ox + Px, oy + Py
            tn = math.sqrt(tx * tx + ty * ty)
            pmax = mu_dt * N
            if tn > pmax:
                tx, ty = tx * pmax / tn, ty * pmax / tn
            Px, Py = tx - ox, ty - oy
            acc[c] = [tx, ty]
            vx += Px * a
            vy += Py * a
            if dk:
                k = dk / J
                # dw = d n x P / J (P horizontal)
                wx += k * (-nz * Py)
                wy += k * (nz * Px)
                wz += k * (nx * Py - ny * Px)
    return vx, vy, vz, wx, wy, wz


def _solve2(
    t0: bool, t1: bool, M11: float, M12: float, M22: float, r1: float, r2: float
) -> tuple[float, float]:
    if t0 and t1:
        det = M11 * M22 - M12 * M12
        return (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    if t0:
        return r1 / M11, 0.0
    if t1:
        return 0.0, r2 / M22
    return 0.0, 0.0


def _q4(q: FloatArray) -> tuple[float, float, float, float]:
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


# ----------------------------------------------------------------------------------------------
# Initial states
# ----------------------------------------------------------------------------------------------


def on_ground_state(
    params: SystemParams, yaw: float = 0.0, vehicle_offset: Vec3 = (0.0, 0.0, 0.0)
) -> FloatArray:
    """Bar lying on the ground along (cos yaw, sin yaw, 0), centre at the origin; each vehicle on
    the ground at its attachment point + vehicle_offset (rotated by yaw); cables slack; level."""
    z = np.zeros(M.STATE_DIM)
    c, s = math.cos(yaw), math.sin(yaw)
    z[M.N] = (c, s, 0.0)
    ox, oy, _ = vehicle_offset
    for i in (0, 1):
        d = params.vehicles[i].d
        z[M.POS[i]] = (d * c + c * ox - s * oy, d * s + s * ox + c * oy, 0.0)
        z[M.THR[i]] = (0.0, 0.0, 1.0)
    return z


def hover_state(params: SystemParams, position: Vec3 = (0.0, 0.0, 2.0)) -> FloatArray:
    """The equilibrium z* of eq. 10 moved to `position` (Remark 1): bar along e1, cables vertical."""
    z = M.equilibrium_state(params)
    for sl in (M.P, M.P1, M.P2):
        z[sl] = z[sl] + np.asarray(position)
    return z
