"""Garbage mocap never moves a setpoint: the estimator and the pure FlightController under fuzz.

A hovering system (the paper's, at the equilibrium of a reference) has a warmed-up estimator and
controller. Each example then feeds a streak of frames in which some bodies are garbage (NaN / inf,
non-unit or NaN quaternions, jumps of >= 1 m, orientation flips of >= 70 deg, absurd magnitudes),
the others good (q or -q) or absent. Twin A gets the same frames with the garbage bodies left
out: every garbage body must be rejected (counted by reason) and the estimates, the commanded forces
and the setpoints of A and B must be identical, bit for bit (estimates every frame, commands at
the end of each streak). A second fuzzer feeds mutated wire
datagrams of the hover frame through the decoder: whatever decodes yields a finite setpoint within
the tilt and thrust limits.

Volume: >= 10,000 frames with garbage in them (7 per example; asserted)."""

from __future__ import annotations

import copy
import math
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightapp.clock import ManualClock
from flightapp.flight.cycle import CycleOutput, FlightController, MotionCommand
from flightapp.flight.estimator import GateReason, MocapEstimator, Pose, StateEstimate
from flightapp.mocap import wire
from flightapp.mocap.receiver import BodyMap, MocapReceiver
from tests.conftest import paper_system
from tests.flight.closed_loop import poses_from_state
from tests.flight.test_cycle import REF, _controller, _moved_equilibrium
from tests.fuzz.common import FED, MIN_VOLUME, apply, random_mutations, seeded
from tests.fuzz.packets import wire_layout

pytestmark = pytest.mark.timeout(90)  # the fuzz runs in seconds; a slow shared host gets slack

RATE = 100.0
DT = 1.0 / RATE
STREAK = 7  # < MocapGate.reacquire_after: never a consistent re-acquisition
EXAMPLES = 1450  # x 7 frames
CMD = MotionCommand(REF)
REJECTIONS = {
    GateReason.NON_FINITE,
    GateReason.BAD_QUATERNION,
    GateReason.OUT_OF_RANGE,
    GateReason.POSITION_JUMP,
    GateReason.ORIENTATION_JUMP,
}

PARAMS = paper_system()
_CFG, _CTRL = _controller(PARAMS, PARAMS.m)
Z = _moved_equilibrium(PARAMS, REF, np.zeros(3))
HOVER = poses_from_state(Z)
T0 = 1.0


def _warm() -> tuple[MocapEstimator, FlightController]:
    rng = np.random.default_rng(7)
    est = MocapEstimator(RATE)
    for k in range(round(T0 * RATE)):
        t = k * DT
        est.update(t, *(Pose(p.position + rng.normal(0, 5e-4, 3), p.q_wxyz) for p in HOVER))
        _CTRL.step(t, est.estimate(t), CMD)
    return est, _CTRL


EST0, CTRL0 = _warm()


def _rotate(q: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    dq = np.array([math.cos(angle / 2), *(math.sin(angle / 2) * a)])
    w1, x1, y1, z1 = dq
    w2, x2, y2, z2 = q
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


NASTY = (math.nan, math.inf, -math.inf)
KINDS = ("nan_position", "nan_quaternion", "norm", "jump", "flip", "huge", "jump_and_flip")


def garbage(rnd: random.Random, good: Pose, kind: str | None = None) -> Pose:
    p, q = good.position.copy(), good.q_wxyz.copy()
    kind = kind or rnd.choice(KINDS)
    if kind == "nan_position":
        for i in rnd.sample(range(3), rnd.randint(1, 3)):
            p[i] = rnd.choice(NASTY)
    elif kind == "nan_quaternion":
        for i in rnd.sample(range(4), rnd.randint(1, 4)):
            q[i] = rnd.choice(NASTY)
    elif kind == "norm":
        q = q * rnd.choice([0.0, rnd.uniform(0.0, 0.85), rnd.uniform(1.15, 10.0), 1e200])
    elif kind in ("jump", "jump_and_flip", "huge"):
        d = np.array([rnd.uniform(-1, 1) for _ in range(3)]) + 1e-3
        dist = 10 ** rnd.uniform(0.0, 12.0) if kind != "huge" else rnd.choice([1e300, 1.7e308])
        p = p + d / np.linalg.norm(d) * dist
    if kind in ("flip", "jump_and_flip"):
        axis = np.array([rnd.uniform(-1, 1) for _ in range(3)]) + 1e-3
        q = _rotate(q, axis, math.radians(rnd.uniform(70.0, 180.0)))
    if rnd.random() < 0.5:
        q = -q
    return Pose(p, q)


def _estimate_bytes(e: StateEstimate) -> bytes:
    parts = [e.n, e.omega, np.array([float(e.valid)])]
    for b in (e.bar, *e.vehicles):
        parts += [b.position, b.velocity, b.rotation.ravel(), np.array([b.age, float(b.seen)])]
    return np.concatenate(parts).tobytes()


def assert_same_estimate(a: StateEstimate, b: StateEstimate) -> None:
    assert _estimate_bytes(a) == _estimate_bytes(b)


def assert_same_command(a: CycleOutput, b: CycleOutput) -> None:
    assert a.u_world.tobytes() == b.u_world.tobytes()
    assert a.xi == b.xi
    for sa, sb in zip(a.setpoints, b.setpoints, strict=True):
        assert sa.q_ned_frd.tobytes() == sb.q_ned_frd.tobytes()
        assert sa.thrust == sb.thrust


def assert_sane(out: CycleOutput, ctrl: FlightController) -> None:
    assert np.all(np.isfinite(out.u_world))
    for sp, lim in zip(out.setpoints, ctrl.limits, strict=True):
        assert np.all(np.isfinite(sp.q_ned_frd))
        assert abs(float(np.linalg.norm(sp.q_ned_frd)) - 1.0) < 1e-9
        assert 0.0 <= sp.thrust <= 1.0
        assert sp.tilt <= lim.max_tilt + 1e-9


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeded(), st.integers(1, 7), st.sampled_from(KINDS))
def _fuzz_garbage(rnd: random.Random, garbage_mask: int, first_kind: str) -> None:
    est_a, est_b = copy.deepcopy(EST0), copy.deepcopy(EST0)
    ctrl = copy.deepcopy(CTRL0)
    for i in range(STREAK):
        t = T0 + i * DT
        mask = garbage_mask if i == 0 else rnd.randint(1, 7)  # which bodies are garbage (>= 1)
        frame_a: list[Pose | None] = []
        frame_b: list[Pose | None] = []
        for k, good in enumerate(HOVER):
            if mask & (1 << k):
                frame_a.append(None)
                frame_b.append(garbage(rnd, good, first_kind if i == 0 else None))
            elif rnd.random() < 0.3:
                frame_a.append(None)
                frame_b.append(None)
            else:
                sign = rnd.choice((1.0, -1.0))  # q and -q: the same rotation, both fine
                g = Pose(
                    good.position + np.array([rnd.uniform(-1e-3, 1e-3) for _ in range(3)]),
                    sign * good.q_wxyz,
                )
                frame_a.append(g)
                frame_b.append(g)
        va = est_a.update(t, *frame_a)
        vb = est_b.update(t, *frame_b)
        for k in range(3):
            if mask & (1 << k):
                assert vb[k] in REJECTIONS, (k, vb[k], frame_b[k])
            else:
                assert vb[k] == va[k]
        ea, eb = est_a.estimate(t), est_b.estimate(t)
        assert_same_estimate(ea, eb)
        # the controller has only ever seen estimates identical to A's, so it is A's controller:
        # once per streak, step a copy of it on A's estimate too and compare the commands
        ctrl_a = copy.deepcopy(ctrl) if i == STREAK - 1 else None
        out_b = ctrl.step(t, eb, CMD)
        assert_sane(out_b, ctrl)
        if ctrl_a is not None:
            assert_same_command(ctrl_a.step(t, ea, CMD), out_b)
        FED["estimator_garbage_frames"] += 1
    rejected = sum(sum(c.values()) for c in est_b.rejected)
    assert rejected >= STREAK
    assert est_b.reacquired == [0, 0, 0]


def test_garbage_mocap_never_moves_the_setpoint() -> None:
    FED["estimator_garbage_frames"] = 0
    _fuzz_garbage()
    assert FED["estimator_garbage_frames"] >= MIN_VOLUME


# ------------------------------------------------------------------ end to end, from datagrams
RX = MocapReceiver(BodyMap("bar", ("v1", "v2")), ManualClock())
BODY_NAMES = ("bar", "v1", "v2")


def _hover_datagram(fn: int) -> bytes:
    bodies = [
        wire.RigidBodyPose(
            k,
            BODY_NAMES[k],
            (float(p.position[0]), float(p.position[1]), float(p.position[2])),
            (float(p.q_wxyz[0]), float(p.q_wxyz[1]), float(p.q_wxyz[2]), float(p.q_wxyz[3])),
        )
        for k, p in enumerate(HOVER)
    ]
    return wire.encode_frame(wire.make_frame(fn, fn * 10_000, bodies))


HOVER_DGRAM = _hover_datagram(int(T0 * RATE))
LAYOUT = wire_layout(3)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeded())
def test_decodable_fuzzed_frames_give_a_finite_bounded_setpoint(rnd: random.Random) -> None:
    est, ctrl = copy.deepcopy(EST0), copy.deepcopy(CTRL0)
    for i in range(STREAK):
        t = T0 + i * DT
        data = HOVER_DGRAM
        for m in random_mutations(rnd, rnd.randint(1, 3)):
            data = apply(data, LAYOUT, m)
        try:
            f = wire.decode_frame(data)
        except wire.MocapDecodeError:
            continue
        RX.accept(f)
        obs = RX.slot.peek()
        assert obs is not None
        est.update(t, obs.bar, *obs.vehicles)
        e = est.estimate(t)
        if not e.valid:
            continue  # the runtime sends nothing on an invalid estimate
        assert_sane(ctrl.step(t, e, CMD), ctrl)
