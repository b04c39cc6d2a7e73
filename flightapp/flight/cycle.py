"""One control cycle: estimate + reference -> the paper's law -> setpoints, with the integrators.

Pure: time is an argument, no I/O. The runtime calls `FlightController.step` once per cycle.

- u^cl of section IV from flightapp.core.control (with eq. 14's saturations).
- xi_i (eq. 8) integrated here: xi_i' = e3 . (p_i - p_i*) with p_i* from Remark 1. Conditional
  integration (anti-windup): xi stops growing once |xi| exceeds `xi_limit` in the same direction.
- Take-off and landing with the bar on the ground: the sequencer offsets each vehicle's target from
  the taut position above its attachment (offset_i, world frame) and scales the bar's feedforward
  mass (load_fraction in [0, 1]). Offsets are applied by shifting the vehicle's measured state, so the
  law itself is the paper's.
- A moving reference: MotionCommand.reference_rates (velocity and acceleration of p*, psi*) go to
  core.control.control_law_tracking (damping on the velocity errors, feedforward); zero rates, the
  default, are the paper's law exactly. MotionCommand.integral_load presets the integrators to
  carry a given bar mass (eq. 15): the profile's pick-up of a bar of unknown mass.
- The cable tensions are estimated with the paper's formula (after eq. 9) from the measured state and
  the commanded forces: only meaningful while both cables are taut and the bar is airborne.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from flightapp.core import model as M
from flightapp.core.control import (
    ZERO_RATES,
    ControlOutput,
    ReferenceRates,
    SaturationFlags,
    control_law_floats,
    control_law_tracking,
    xi_star_saturated,
)
from flightapp.core.params import BarReference, ControllerConfig, SystemParams
from flightapp.core.thrust import ThrustModel
from flightapp.flight.estimator import StateEstimate
from flightapp.flight.setpoints import AttitudeThrustSetpoint, force_to_setpoint
from flightapp.frames import wrap_pi

FloatArray = NDArray[np.floating]
ZERO3 = np.zeros(3)
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class VehicleLimits:
    thrust_model: ThrustModel
    max_tilt: float = math.radians(35.0)  # [rad]
    min_thrust: float = 0.0  # [N]


@dataclass(frozen=True, slots=True)
class MotionCommand:
    """What the sequencer asks of this cycle."""

    reference: BarReference
    offsets: tuple[FloatArray, FloatArray] = (ZERO3, ZERO3)  # vehicle target offsets [m], world
    offset_rates: tuple[FloatArray, FloatArray] = (ZERO3, ZERO3)  # their time derivatives [m/s]
    load_fraction: float = 1.0  # share of m_hat in the feedforward (0 on the ground, 1 airborne)
    integrate: bool = True  # run the integrators of eq. 8
    integral_scale: float = 1.0  # share of the integral term (ramped down when releasing the bar)
    yaw_hold: tuple[float, float] | None = None  # each vehicle's heading [rad, ENU]; None: keep
    # the reference's velocity and acceleration (core.control.control_law_tracking); zero: the
    # paper's law exactly
    reference_rates: ReferenceRates = ZERO_RATES
    # set the integrators, this cycle, to the values that carry a bar of this mass [kg] (eq. 15
    # with m = integral_load); None: integrate as usual. LIFT uses it to pick up a bar whose mass
    # the feedforward does not know (m_hat < m) while the ground still carries it.
    integral_load: float | None = None


@dataclass(frozen=True, slots=True)
class CycleOutput:
    t: float
    u_world: FloatArray  # (6,) commanded forces [N], world ENU
    setpoints: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint]
    saturation: tuple[SaturationFlags, SaturationFlags]
    xi: tuple[float, float]
    tensions: FloatArray  # (2,) estimated [N], paper formula
    cable_length_measured: tuple[float, float]  # |p_i - (p + d_i n)| [m]
    position_error: FloatArray  # bar position - reference [m]
    yaw_error: float  # bar heading - reference [rad]
    vehicle_errors: tuple[float, float]  # |p_i - target_i| [m], target = p_i* + offset_i


class FlightController:
    def __init__(
        self,
        cfg: ControllerConfig,
        limits: tuple[VehicleLimits, VehicleLimits],
        xi_limit: float | None = None,
        yaw_offsets: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.cfg = cfg
        self.limits = limits
        s_i = cfg.saturations.i_z
        self.xi_limit = (
            xi_limit if xi_limit is not None else (3.0 * s_i if s_i is not None else math.inf)
        )
        self.xi = [0.0, 0.0]
        self.yaw_offsets = yaw_offsets
        self._yaw_hold: tuple[float, float] | None = None
        self._t_last: float | None = None
        self._pending: _Pending | None = None

    def _integrate(
        self,
        t: float,
        z: list[float],
        targets: tuple[Vec3, Vec3],
        cmd: MotionCommand,
    ) -> None:
        if self._t_last is None:
            self._t_last = t
            return
        dt = t - self._t_last
        self._t_last = t
        if not cmd.integrate or dt <= 0.0 or dt > 0.5:  # a gap longer than 0.5 s is not integrated
            return
        for i in (0, 1):
            err = z[8 + 3 * i] - (targets[i][2] + float(cmd.offsets[i][2]))  # e3 . p_i
            nxt = self.xi[i] + dt * err
            if abs(nxt) <= self.xi_limit or abs(nxt) < abs(self.xi[i]):
                self.xi[i] = nxt

    def _preload(self, t: float, cmd: MotionCommand) -> None:
        """Put the weight of a bar of mass cmd.integral_load on the integrators: eq. 15 (corrected,
        saturated form of eq. 14) with the feedforward's share m_hat * load_fraction. A load the
        integral saturation cannot carry is capped at the anti-windup limit."""
        assert cmd.integral_load is not None
        self._t_last = t
        cfg = self.cfg
        m_ff = cfg.m_hat * min(1.0, max(0.0, cmd.load_fraction))
        xi = xi_star_saturated(
            cfg.params.with_bar_mass(cmd.integral_load), cfg.gains, m_ff, cfg.saturations.i_z
        )
        if xi is None:
            xi = xi_star_saturated(
                cfg.params.with_bar_mass(cmd.integral_load), cfg.gains, m_ff, None
            )
            assert xi is not None
        lim = self.xi_limit
        self.xi = [min(lim, max(-lim, x)) for x in xi]

    def step(self, t: float, est: StateEstimate, cmd: MotionCommand) -> CycleOutput:
        """One cycle: `step_setpoints` then `step_finish`."""
        self.step_setpoints(t, est, cmd)
        return self.step_finish()

    def step_setpoints(
        self, t: float, est: StateEstimate, cmd: MotionCommand
    ) -> tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint]:
        """The first half of a cycle: the law, the integrators and both setpoints, all the
        runtime needs before it sends. `step_finish` must follow before the next cycle: it
        computes the rest of the CycleOutput (tensions, cable lengths, errors).

        On Python floats (the state as est.z_floats, the law as core.control.control_law_floats):
        numpy's per-call overhead on 3-vectors was most of a cycle's cost; the array forms
        (est.z, control_law_tracking) give the same numbers to rounding."""
        ref = cmd.reference
        z = est.z_floats((self.xi[0], self.xi[1]))
        targets = _reference_positions(self.cfg.params, ref)
        if cmd.integral_load is None:
            self._integrate(t, z, targets, cmd)
        else:
            self._preload(t, cmd)
        z_law = z.copy()
        for i in (0, 1):
            # subtracting the shared zero offset is exact: skip it
            if cmd.offsets[i] is not ZERO3:
                o = 6 + 3 * i  # p_i
                ox, oy, oz = np.asarray(cmd.offsets[i], dtype=float).tolist()
                z_law[o], z_law[o + 1], z_law[o + 2] = z[o] - ox, z[o + 1] - oy, z[o + 2] - oz
            if cmd.offset_rates[i] is not ZERO3:
                o = 18 + 3 * i  # v_i
                ox, oy, oz = np.asarray(cmd.offset_rates[i], dtype=float).tolist()
                z_law[o], z_law[o + 1], z_law[o + 2] = z[o] - ox, z[o + 1] - oy, z[o + 2] - oz
        z_law[M.XI1] = self.xi[0] * cmd.integral_scale
        z_law[M.XI2] = self.xi[1] * cmd.integral_scale
        cfg = self.cfg
        m_hat = cfg.m_hat
        if cmd.load_fraction != 1.0:
            m_hat = cfg.m_hat * min(1.0, max(0.0, cmd.load_fraction))
        out: ControlOutput
        rates = cmd.reference_rates
        # zero rates: the paper's law (control_law_tracking's own shortcut)
        if rates is ZERO_RATES or rates.is_zero:
            out = control_law_floats(z_law, ref, cfg, m_hat)
        else:
            if m_hat != cfg.m_hat:
                cfg = replace(cfg, m_hat=m_hat)
            out = control_law_tracking(np.array(z_law), ref, rates, cfg)
        if cmd.yaw_hold is not None:
            self._yaw_hold = cmd.yaw_hold
        if self._yaw_hold is None:
            self._yaw_hold = (est.vehicle_yaw(0), est.vehicle_yaw(1))
        u = out.u_world.tolist()
        l0, l1 = self.limits
        y0, y1 = self._yaw_hold
        setpoints = (
            force_to_setpoint(
                u[0:3],
                z[24:27],
                y0,
                l0.thrust_model,
                l0.max_tilt,
                self.yaw_offsets[0],
                l0.min_thrust,
            ),
            force_to_setpoint(
                u[3:6],
                z[27:30],
                y1,
                l1.thrust_model,
                l1.max_tilt,
                self.yaw_offsets[1],
                l1.min_thrust,
            ),
        )
        self._pending = _Pending(
            t, est, cmd, z, u, out, setpoints, targets, (self.xi[0], self.xi[1])
        )
        return setpoints

    def step_finish(self) -> CycleOutput:
        """The second half of the cycle `step_setpoints` began: what only observers need (on
        floats too: core.model.tensions_floats, the paper formula)."""
        p = self._pending
        if p is None:
            raise RuntimeError("step_finish without step_setpoints")
        self._pending = None
        z, out, cmd, targets = p.z, p.out, p.cmd, p.targets
        params = self.cfg.params
        ref = cmd.reference
        t1, t2 = M.tensions_floats(z, p.u, params)
        px, py, pz, nx, ny, nz = z[0:6]
        cables = []
        verr = []
        for i, vp in enumerate(params.vehicles):
            o, d = 6 + 3 * i, vp.d
            qx, qy, qz = z[o] - (px + d * nx), z[o + 1] - (py + d * ny), z[o + 2] - (pz + d * nz)
            cables.append(math.sqrt(qx * qx + qy * qy + qz * qz))
            tx, ty, tz = targets[i]
            off = cmd.offsets[i]
            ox, oy, oz = (0.0, 0.0, 0.0) if off is ZERO3 else np.asarray(off, dtype=float).tolist()
            ex, ey, ez = z[o] - tx - ox, z[o + 1] - ty - oy, z[o + 2] - tz - oz
            verr.append(math.sqrt(ex * ex + ey * ey + ez * ez))
        rx, ry, rz = ref.position
        return CycleOutput(
            t=p.t,
            u_world=out.u_world,
            setpoints=p.setpoints,
            saturation=out.saturation,
            xi=p.xi,
            tensions=np.array((t1, t2)),
            cable_length_measured=(cables[0], cables[1]),
            position_error=np.array((px - rx, py - ry, pz - rz)),
            yaw_error=wrap_pi(math.atan2(ny, nx) - ref.yaw),
            vehicle_errors=(verr[0], verr[1]),
        )


def _reference_positions(params: SystemParams, ref: BarReference) -> tuple[Vec3, Vec3]:
    """core.control.vehicle_reference_positions (p_i* = p* + R_z(psi*) d_i e1 + l_i e3) as float
    tuples, the same arithmetic."""
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    px, py, pz = ref.position
    v1, v2 = params.vehicles
    return (
        (px + c * v1.d, py + s * v1.d, pz + v1.cable_length),
        (px + c * v2.d, py + s * v2.d, pz + v2.cable_length),
    )


@dataclass(frozen=True, slots=True)
class _Pending:
    """What step_setpoints leaves for step_finish."""

    t: float
    est: StateEstimate
    cmd: MotionCommand
    z: list[float]  # the measured state (eq. 1), est.z_floats
    u: list[float]  # out.u_world's floats
    out: ControlOutput
    setpoints: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint]
    targets: tuple[Vec3, Vec3]  # p_i* [m], world
    xi: tuple[float, float]
