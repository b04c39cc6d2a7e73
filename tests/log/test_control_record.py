"""The runtime's /control record: encoded on the loop from plain types, byte-identical to what the
log's general path (to_jsonable + json.dumps) makes of the record with its numpy arrays."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from flightapp import frames
from flightapp.config import load_mission
from flightapp.core.params import BarReference
from flightapp.flight.cycle import CycleOutput, FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose, StateEstimate
from flightapp.flight.profile import Phase
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.log.flightlog import FlightLogWriter, JsonBytes, encode_plain, to_jsonable
from flightapp.mocap.receiver import MocapObservation
from flightapp.runtime.app import _control_record


def _reference_layout(
    t: float,
    phase: Phase,
    obs: MocapObservation,
    est: StateEstimate,
    cmd: MotionCommand | None,
    out: CycleOutput | None,
    sps: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint],
    latency: float,
    plan_t: float | None,
) -> dict[str, Any]:
    """The record as the runtime built it before it was encoded on the loop (arrays in place)."""
    rec: dict[str, Any] = {
        "t": t,
        "phase": phase.value,
        "frame": obs.frame_number,
        "latency_s": latency,
        "bar": {
            "p": est.bar.position,
            "v": est.bar.velocity,
            "n": est.n,
            "w": est.omega,
            "age": est.bar.age,
        },
        "vehicles": [
            {
                "p": est.vehicles[i].position,
                "v": est.vehicles[i].velocity,
                "r": est.vehicles[i].rotation[:, 2],
            }
            for i in (0, 1)
        ],
        "setpoints": [
            {
                "q": sp.q_ned_frd,
                "thrust": sp.thrust,
                "thrust_n": sp.thrust_n,
                "tilt": sp.tilt,
                "tilt_limited": sp.tilt_limited,
                "thrust_saturated": sp.thrust_saturated,
            }
            for sp in sps
        ],
    }
    if cmd is not None:
        rec["ref"] = {
            "p": cmd.reference.position,
            "yaw": cmd.reference.yaw,
            "load": cmd.load_fraction,
        }
    if out is not None:
        rec["u"] = out.u_world
        rec["xi"] = out.xi
        rec["tensions"] = out.tensions
        rec["cables"] = out.cable_length_measured
        rec["err"] = {"p": out.position_error, "yaw": out.yaw_error}
        rec["saturation"] = [
            {"x": s.x, "y": s.y, "z": s.z, "i": s.integral} for s in out.saturation
        ]
    rec["plan_t"] = plan_t
    return rec


def _cycles(n: int) -> list[tuple[Any, ...]]:
    m = load_mission("missions/paper_experiment.yaml")
    tms = m.thrust_models()
    ctrl = FlightController(m.controller_config(), (VehicleLimits(tms[0]), VehicleLimits(tms[1])))
    est = MocapEstimator(250.0)
    rng = np.random.default_rng(3)
    q_bar = frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), 1.5))
    level = frames.rot_to_quat(np.eye(3))
    base = [np.array([0.4, -0.5, 0.4]), np.array([0.4, 0.5, 1.85]), np.array([0.4, -1.5, 1.6])]
    cmd = MotionCommand(BarReference((0.4, -0.5, 0.4), 1.5))
    out = []
    for k in range(n):
        t = k / 250.0
        noise = rng.normal(0.0, 1e-3, size=(3, 3))
        poses = [Pose(base[i] + noise[i], q_bar if i == 0 else level) for i in range(3)]
        est.update(t, *poses)
        e = est.estimate(t)
        o = ctrl.step(t, e, cmd)
        obs = MocapObservation(k + 1, k + 7, t, t, 0.001, poses[0], (poses[1], poses[2]))
        out.append((t, Phase.PLAN, obs, e, cmd, o, o.setpoints, 7e-4 + 1e-6 * k, 0.01 * k))
    return out


def _general(rec: dict[str, Any]) -> bytes:
    return json.dumps(to_jsonable(rec), separators=(",", ":"), allow_nan=False).encode()


def test_control_record_bytes_match_the_general_path() -> None:
    for args in _cycles(60):
        fast = FlightLogWriter.encode(_control_record(*args))
        assert isinstance(fast, JsonBytes)
        assert fast == _general(_reference_layout(*args))
        # on the ground: no command, no cycle output, no plan time
        ground = (args[0], Phase.GROUND, args[2], args[3], None, None, args[6], args[7], None)
        assert FlightLogWriter.encode(_control_record(*ground)) == _general(
            _reference_layout(*ground)
        )


def test_non_finite_values_are_null_as_before() -> None:
    args = list(_cycles(3)[-1])
    est: StateEstimate = args[3]
    args[3] = StateEstimate(
        est.t, est.bar, est.vehicles, est.n, np.array([math.nan, 0.0, math.inf]), est.valid
    )
    args[7] = math.inf
    fast = FlightLogWriter.encode(_control_record(*args))
    assert fast == _general(_reference_layout(*args))
    data = json.loads(fast)
    assert data["bar"]["w"] == [None, 0.0, None]
    assert data["latency_s"] is None


@pytest.mark.parametrize(
    "payload",
    [
        {"a": np.float64(0.1) + np.float64(0.2), "b": (1, 2.5, True, None)},
        {"x": np.float32(0.1), "y": np.bool_(True), "z": [np.int64(3)]},  # not plain: falls back
        {"n": [math.nan, 1.0], "s": "text"},
        [np.array([1.0, 2.0]), np.array([[1, 2], [3, 4]]), np.array([1e308, 1e308])],
    ],
)
def test_encode_plain_equals_the_general_path(payload: Any) -> None:
    assert encode_plain(payload) == _general(payload)
