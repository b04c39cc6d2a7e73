"""FreeVehicle: the null physics backend (point mass, first-order attitude, motor lag, ground)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.core.thrust import ThrustModel
from flightapp.frames import thrust_dir_yaw_to_rot
from flightapp.sim.free_vehicle import GRAVITY, FreeVehicle, FreeVehicleParams
from flightapp.sim.interfaces import ActuatorCommand

P = FreeVehicleParams(mass_kg=1.5, thrust=ThrustModel(max_thrust=30.0, curve=0.3), k_r=8.0,
                      motor_tau_s=0.05, drag_n_per_mps=0.0)


def hover_throttle() -> float:
    return P.thrust.hover_throttle(P.mass_kg * GRAVITY)


def run(v: FreeVehicle, seconds: float, dt: float = 0.002) -> None:
    for _ in range(round(seconds / dt)):
        v.step(dt)


def test_rests_on_ground_when_disarmed() -> None:
    v = FreeVehicle(P, position=np.array([1.0, 2.0, 0.0]))
    v.command(ActuatorCommand(False, np.eye(3), 1.0))  # throttle ignored while disarmed
    run(v, 2.0)
    tr = v.truth()
    assert tr.on_ground
    assert tr.thrust_n == 0.0
    np.testing.assert_allclose(tr.position, [1.0, 2.0, 0.0])


def test_hover_throttle_holds_altitude_and_motor_lag_is_first_order() -> None:
    v = FreeVehicle(P)
    v.command(ActuatorCommand(True, np.eye(3), hover_throttle()))
    run(v, P.motor_tau_s)
    # after one time constant the thrust is at 1 - 1/e of its target
    assert v.truth().thrust_n == pytest.approx((1 - math.exp(-1)) * P.mass_kg * GRAVITY, rel=0.02)
    run(v, 1.0)
    assert v.truth().on_ground  # thrust == weight never lifts off
    v.command(ActuatorCommand(True, np.eye(3), hover_throttle() + 0.1))
    run(v, 1.0)
    tr = v.truth()
    assert not tr.on_ground
    assert tr.position[2] > 0.3
    z1 = tr.position[2]
    vz1 = tr.velocity[2]
    v.command(ActuatorCommand(True, np.eye(3), hover_throttle()))
    run(v, 1.0)
    # at hover thrust the climb rate stays (no drag): position grows linearly
    assert v.truth().velocity[2] == pytest.approx(vz1, abs=0.15)
    assert v.truth().position[2] > z1


def test_attitude_tracks_first_order_with_gain_k_r() -> None:
    v = FreeVehicle(P)
    v.command(ActuatorCommand(True, np.eye(3), hover_throttle() + 0.2))
    run(v, 0.5)  # airborne
    tilt = math.radians(20.0)
    r_des = thrust_dir_yaw_to_rot(np.array([math.sin(tilt), 0.0, math.cos(tilt)]), 0.0)
    v.command(ActuatorCommand(True, r_des, hover_throttle() + 0.2))
    run(v, 1.0 / P.k_r)
    err = math.acos(min(1.0, (np.trace(v.truth().attitude.T @ r_des) - 1) / 2))
    assert err == pytest.approx(tilt * math.exp(-1), rel=0.05)
    run(v, 1.0)
    tr = v.truth()
    assert np.allclose(tr.attitude, r_des, atol=1e-3)
    assert tr.velocity[0] > 0.5  # thrust tilted toward +x (east) accelerates east


def test_falls_and_stops_on_ground_and_rejects_bad_commands() -> None:
    v = FreeVehicle(P, position=np.array([0.0, 0.0, 3.0]))
    run(v, 0.2)
    assert not v.truth().on_ground
    assert v.truth().velocity[2] < -1.0
    run(v, 2.0)
    tr = v.truth()
    assert tr.on_ground
    assert tr.position[2] == 0.0
    assert np.all(tr.velocity == 0.0)
    v.command(ActuatorCommand(True, np.full((3, 3), np.nan), 0.5))
    v.command(ActuatorCommand(True, -np.eye(3), 0.5))  # improper rotation
    assert v.rejected_commands == 2
    with pytest.raises(ValueError, match="dt"):
        v.step(0.0)
