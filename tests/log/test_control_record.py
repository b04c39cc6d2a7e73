"""The runtime's /control record (flightapp.log.records.ControlRecord): built from a real cycle of
the flight controller, encoded with the one encoder, decoded with the one decoder, and the decoded
values compared with the cycle's (not bytes)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from flightapp import frames
from flightapp.config import load_mission
from flightapp.core.params import BarReference
from flightapp.flight.cycle import FlightController, MotionCommand, VehicleLimits
from flightapp.flight.estimator import MocapEstimator, Pose, StateEstimate
from flightapp.flight.profile import Phase
from flightapp.log.flightlog import FlightLogWriter
from flightapp.log.records import CONTROL, ControlRecord, encode_record
from flightapp.log.records import control_record as _control_record
from flightapp.mocap.receiver import MocapObservation


def cycles(n: int) -> list[tuple[Any, ...]]:
    """n cycles of the paper's controller on a noisy hover estimate: _control_record's arguments."""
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


def _nan_is_none(x: Any) -> Any:
    """What a value becomes in the log: arrays as lists, NaN / inf as None."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, list | tuple):
        return [_nan_is_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _close(a: Any, b: Any) -> bool:
    a, b = _nan_is_none(a), _nan_is_none(b)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_close, a, b))
    if a is None or b is None:
        return a is b
    return bool(a == b)  # exact: JSON keeps every digit of a float


def _decoded(rec: ControlRecord) -> ControlRecord:
    return CONTROL.decoder().decode(FlightLogWriter.encode(rec))


def _check_against_the_cycle(d: ControlRecord, args: tuple[Any, ...]) -> None:
    t, phase, obs, est, cmd, out, sps, latency, plan_t = args
    assert (d.t, d.phase, d.frame, d.plan_t) == (t, phase, obs.frame_number, plan_t)
    assert _close(d.latency_s, latency)
    pairs: list[tuple[Any, Any]] = [
        (d.bar.p, est.bar.position),
        (d.bar.v, est.bar.velocity),
        (d.bar.n, est.n),
        (d.bar.w, est.omega),
        (d.bar.age, est.bar.age),
    ]
    for i in (0, 1):
        pairs += [
            (d.vehicles[i].p, est.vehicles[i].position),
            (d.vehicles[i].v, est.vehicles[i].velocity),
            (d.vehicles[i].r, est.vehicles[i].rotation[:, 2]),
            (d.setpoints[i].q, sps[i].q_ned_frd),
            (d.setpoints[i].thrust, sps[i].thrust),
            (d.setpoints[i].thrust_n, sps[i].thrust_n),
            (d.setpoints[i].tilt, sps[i].tilt),
        ]
        assert d.setpoints[i].tilt_limited is sps[i].tilt_limited
        assert d.setpoints[i].thrust_saturated is sps[i].thrust_saturated
    if cmd is None:
        assert d.ref is None
    else:
        assert d.ref is not None
        pairs += [(d.ref.p, cmd.reference.position), (d.ref.yaw, cmd.reference.yaw)]
        pairs += [(d.ref.load, cmd.load_fraction)]
    if out is None:
        assert (d.u, d.xi, d.tensions, d.cables, d.err, d.saturation) == (None,) * 6
    else:
        assert d.err is not None
        assert d.saturation is not None
        pairs += [
            (d.u, out.u_world),
            (d.xi, out.xi),
            (d.tensions, out.tensions),
            (d.cables, out.cable_length_measured),
            (d.err.p, out.position_error),
            (d.err.yaw, out.yaw_error),
        ]
        for s, f in zip(d.saturation, out.saturation, strict=True):
            assert (s.x, s.y, s.z, s.i) == (f.x, f.y, f.z, f.integral)
    for got, want in pairs:
        assert _close(got, want), (got, want)


def test_control_record_round_trip_keeps_every_value() -> None:
    for args in cycles(60):
        rec = _control_record(*args)
        d = _decoded(rec)
        _check_against_the_cycle(d, args)
        assert d == rec  # all finite: the decoded record is the one built
        # on the ground: no command, no cycle output, no plan time
        ground = (args[0], Phase.GROUND, args[2], args[3], None, None, args[6], args[7], None)
        _check_against_the_cycle(_decoded(_control_record(*ground)), ground)


def test_non_finite_values_are_null_in_the_log_and_none_decoded() -> None:
    args = list(cycles(3)[-1])
    est: StateEstimate = args[3]
    args[3] = StateEstimate(
        est.t, est.bar, est.vehicles, est.n, np.array([math.nan, 0.0, math.inf]), est.valid
    )
    args[7] = -math.inf
    data = FlightLogWriter.encode(_control_record(*args))
    raw = json.loads(data)
    assert raw["bar"]["w"] == [None, 0.0, None]  # as the v1 log wrote them
    assert raw["latency_s"] is None
    d = CONTROL.decoder().decode(data)
    assert d.bar.w == (None, 0.0, None)
    assert d.latency_s is None
    _check_against_the_cycle(d, tuple(args))


def test_numpy_scalars_encode_as_their_values() -> None:
    rec = _control_record(*cycles(2)[-1])
    import msgspec

    odd = msgspec.structs.replace(rec, latency_s=np.float64(2e-3), plan_t=np.float32(0.5))
    d = _decoded(odd)
    assert d.latency_s == 2e-3
    assert d.plan_t == pytest.approx(0.5)


def test_a_bad_record_is_refused_at_its_field() -> None:
    rec = json.loads(encode_record(_control_record(*cycles(2)[-1])))
    rec["bar"]["p"][2] = "high"
    import msgspec

    with pytest.raises(msgspec.ValidationError, match=r"\$\.bar\.p\[2\]"):
        CONTROL.decoder().decode(json.dumps(rec).encode())
