from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp import frames
from flightapp.flight.estimator import (
    FREEZE_FRAMES_LIVE,
    AlphaBeta,
    GateReason,
    MocapEstimator,
    MocapGate,
    Pose,
)

LEVEL = frames.rot_to_quat(np.eye(3))


def _pose(p: np.ndarray, yaw: float = 0.0) -> Pose:
    return Pose(p, frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.0, 0.0, 1.0]), yaw)))


def test_alpha_beta_tracks_a_constant_velocity_exactly_in_steady_state() -> None:
    f = AlphaBeta(3, bandwidth_hz=8.0, rate_hz=100.0)
    v = np.array([0.5, -0.2, 0.1])
    for k in range(300):
        t = k * 0.01
        f.update(v * t, t)
    np.testing.assert_allclose(f.v, v, atol=1e-9)


def test_alpha_beta_predicts_across_dropouts_and_ignores_stale_frames() -> None:
    f = AlphaBeta(1, 8.0, 100.0)
    for k in range(200):
        f.update(np.array([0.3 * k * 0.01]), k * 0.01)
    x_before = f.x.copy()
    f.update(np.array([123.0]), 1.0)  # older than the last frame: ignored
    np.testing.assert_array_equal(f.x, x_before)
    f.update(np.array([0.3 * 2.5]), 2.5)  # half a second gap
    assert f.v[0] == pytest.approx(0.3, rel=1e-6)


def test_bar_axis_and_angular_velocity_from_a_yawing_bar() -> None:
    est = MocapEstimator(rate_hz=200.0, bandwidth_hz=10.0)
    rate = 0.4  # rad/s about z
    for k in range(600):
        t = k / 200.0
        est.update(
            t,
            _pose(np.zeros(3), rate * t),
            _pose(np.array([0, 0, 2.0])),
            _pose(np.array([0, 0, 2.0])),
        )
    s = est.estimate(3.0 - 1 / 200.0)
    yaw = rate * (3.0 - 1 / 200.0)
    np.testing.assert_allclose(s.n, [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-3)
    np.testing.assert_allclose(s.omega, [0.0, 0.0, rate], atol=2e-3)
    assert s.valid


def test_state_is_invalid_until_every_body_is_seen_and_when_stale() -> None:
    est = MocapEstimator(rate_hz=100.0, stale_after=0.1)
    est.update(0.0, _pose(np.zeros(3)), _pose(np.ones(3)), None)
    assert not est.estimate(0.0).valid
    est.update(0.01, None, None, _pose(np.ones(3)))
    assert est.estimate(0.01).valid
    s = est.estimate(0.2)
    assert not s.valid
    assert s.bar.age == pytest.approx(0.2)


def test_z_assembles_the_paper_state() -> None:
    est = MocapEstimator(rate_hz=100.0)
    p1 = np.array([1.0, 0.0, 1.45])
    p2 = np.array([-1.0, 0.0, 1.2])
    est.update(0.0, _pose(np.zeros(3)), _pose(p1, 0.7), _pose(p2))
    z = est.estimate(0.0).z((0.1, -0.2))
    from flightapp.core import model as M

    np.testing.assert_allclose(z[M.N], [1, 0, 0])
    np.testing.assert_allclose(z[M.P1], p1)
    np.testing.assert_allclose(z[M.R1], [0, 0, 1], atol=1e-12)
    assert (z[M.XI1], z[M.XI2]) == (0.1, -0.2)


# ---------------------------------------------------------------- outlier and jump rejection
HOVER = (np.zeros(3), np.array([1.0, 0.0, 1.45]), np.array([-1.0, 0.0, 1.2]))


def _hover_frames(
    rng: np.random.Generator, rate: float, n: int, sigma: float = 1e-3
) -> list[tuple[float, list[Pose]]]:
    out = []
    for k in range(n):
        out.append((k / rate, [_pose(p + rng.normal(0.0, sigma, 3)) for p in HOVER]))
    return out


def test_a_single_outlier_spike_is_rejected_and_leaves_the_estimate_alone(
    rng: np.random.Generator,
) -> None:
    frames_ = _hover_frames(rng, 100.0, 300)
    est, twin = MocapEstimator(100.0), MocapEstimator(100.0)
    for k, (t, poses) in enumerate(frames_):
        twin.update(t, *poses)
        if k == 200:
            spiked = [
                poses[0],
                Pose(poses[1].position + np.array([0.5, 0.0, 0.0]), poses[1].q_wxyz),
                poses[2],
            ]
            assert est.update(t, *spiked) == ("ok", GateReason.POSITION_JUMP, "ok")
        else:
            est.update(t, *poses)
        if k == 201:
            # the frame after the spike: within noise of an estimator that never saw it
            a, b = est.estimate(t).vehicles[0], twin.estimate(t).vehicles[0]
            assert np.linalg.norm(a.position - b.position) < 2e-3
            assert np.linalg.norm(a.velocity - b.velocity) < 0.2
    s = est.estimate(frames_[-1][0])
    np.testing.assert_allclose(s.vehicles[0].position, HOVER[1], atol=3e-3)
    assert np.linalg.norm(s.vehicles[0].velocity) < 0.1
    assert est.rejected[1] == {GateReason.POSITION_JUMP: 1}
    assert sum(est.rejected[0].values()) == sum(est.rejected[2].values()) == 0
    assert est.reacquired == [0, 0, 0]
    assert est.gate_counts()["vehicle_1"] == {"position_jump": 1, "reacquired": 0}


def _fast_motion(t: float) -> tuple[np.ndarray, float, float]:
    """Position, yaw and bank of a vehicle that accelerates at 5 m/s^2 to 3 m/s along x, then flies
    a circle at 3 m/s (centripetal 5 m/s^2: radius 1.8 m), banked and yawing along its path."""
    a, v = 5.0, 3.0
    t_acc = v / a
    if t < t_acc:
        return np.array([0.5 * a * t * t, 0.0, 1.5]), 0.0, 0.0
    x0 = 0.5 * a * t_acc**2
    r = v * v / a
    th = (t - t_acc) * v / r
    # circle tangent to the x axis at (x0, 0), turning left
    p = np.array([x0 + r * math.sin(th), r * (1.0 - math.cos(th)), 1.5])
    return p, th, math.atan2(a, 9.81)


def _banked_pose(p: np.ndarray, yaw: float, bank: float) -> Pose:
    # thrust direction tilted towards the centre of the turn (left of the heading)
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    r = math.sin(bank) * left + math.cos(bank) * np.array([0.0, 0.0, 1.0])
    return Pose(p, frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(r, yaw)))


@pytest.mark.parametrize("rate", [100.0, 250.0])
def test_realistic_fast_motion_is_never_rejected(rate: float, rng: np.random.Generator) -> None:
    est = MocapEstimator(rate)
    n = round(6.0 * rate)
    for k in range(n):
        if k % 97 in (1, 2, 3):
            continue  # a few dropped frames now and then
        t = k / rate + rng.uniform(-0.1, 0.1) / rate  # arrival jitter
        p, yaw, bank = _fast_motion(t)
        noisy = p + rng.normal(0.0, 1e-3, 3)
        bar = _banked_pose(noisy + np.array([0.0, 0.0, -1.2]), yaw, 0.0)
        verdicts = est.update(
            t, bar, _banked_pose(noisy, yaw, bank), _banked_pose(-noisy, -yaw, bank)
        )
        assert verdicts == ("ok", "ok", "ok"), (k, t, verdicts)
    assert all(sum(c.values()) == 0 for c in est.rejected)
    s = est.estimate(t)
    np.testing.assert_allclose(np.linalg.norm(s.vehicles[0].velocity), 3.0, rtol=0.05)


def test_a_persistent_jump_is_rejected_for_a_bounded_number_of_frames_then_reacquired(
    rng: np.random.Generator,
) -> None:
    gate = MocapGate()
    est = MocapEstimator(100.0, gate=gate)
    for t, poses in _hover_frames(rng, 100.0, 100):
        est.update(t, *poses)
    moved = HOVER[2] + np.array([0.0, 1.0, 0.0])  # vehicle 2 is now streamed 1 m away, for good
    verdicts = []
    for k in range(100, 130):
        t = k / 100.0
        p = moved + rng.normal(0.0, 1e-3, 3)
        verdicts.append(est.update(t, _pose(HOVER[0]), _pose(HOVER[1]), _pose(p))[2])
        if verdicts[-1] == GateReason.POSITION_JUMP:
            assert est.estimate(t).vehicles[1].age == pytest.approx(t - 0.99)
    n = gate.reacquire_after
    assert verdicts[: n - 1] == [GateReason.POSITION_JUMP] * (n - 1)
    assert verdicts[n - 1] == "reacquired"
    assert set(verdicts[n:]) == {"ok"}
    assert est.reacquired == [0, 0, 1]
    assert est.rejected[2] == {GateReason.POSITION_JUMP: n - 1}
    s = est.estimate(1.29)
    assert s.valid
    np.testing.assert_allclose(s.vehicles[1].position, moved, atol=3e-3)
    assert np.linalg.norm(s.vehicles[1].velocity) < 0.2  # re-initialized, not a 100 m/s "jump"


def test_scattered_outliers_never_reacquire_and_the_body_goes_stale(
    rng: np.random.Generator,
) -> None:
    est = MocapEstimator(100.0, stale_after=0.1)
    for t, poses in _hover_frames(rng, 100.0, 100):
        est.update(t, *poses)
    for k in range(100, 160):
        t = k / 100.0
        junk = HOVER[1] + rng.choice([-1.0, 1.0], 3) * rng.uniform(0.5, 3.0, 3)
        assert est.update(t, _pose(HOVER[0]), _pose(junk), _pose(HOVER[2]))[1] == "position_jump"
    s = est.estimate(1.59)
    assert not s.valid
    assert s.vehicles[0].age == pytest.approx(0.6)
    assert est.reacquired == [0, 0, 0]
    np.testing.assert_allclose(s.vehicles[0].position, HOVER[1], atol=3e-3)


def test_a_gap_then_a_plausible_new_position_is_accepted(rng: np.random.Generator) -> None:
    est = MocapEstimator(100.0)
    for t, poses in _hover_frames(rng, 100.0, 100):
        est.update(t, *poses)
    # vehicle 1 unseen for 0.3 s (the others keep coming), then back 0.8 m away
    for k in range(100, 130):
        est.update(k / 100.0, _pose(HOVER[0]), None, _pose(HOVER[2]))
    back = HOVER[1] + np.array([0.8, 0.0, 0.0])
    assert est.update(1.30, _pose(HOVER[0]), _pose(back), _pose(HOVER[2])) == ("ok",) * 3
    # lost for 2 s and re-acquired 5 m away (re-entered the volume elsewhere): accepted at once
    far = HOVER[1] + np.array([-3.0, 4.0, 0.0])
    assert est.update(3.30, _pose(HOVER[0]), _pose(far), _pose(HOVER[2]))[1] == "ok"
    assert all(sum(c.values()) == 0 for c in est.rejected)
    # the same 0.8 m without a gap is a jump
    assert (
        est.update(3.31, None, _pose(far + np.array([0.8, 0.0, 0.0])), None)[1] == "position_jump"
    )


def test_q_and_minus_q_are_the_same_orientation() -> None:
    est = MocapEstimator(100.0)
    q = frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([0.2, 0.1, 1.0]) / 1.0247, 0.7))
    for k in range(50):
        sign = 1.0 if k % 2 == 0 else -1.0
        pose = Pose(HOVER[1].copy(), sign * q)
        assert est.update(k / 100.0, _pose(HOVER[0]), pose, _pose(HOVER[2]))[1] == "ok"
    assert sum(est.rejected[1].values()) == 0
    np.testing.assert_allclose(
        est.estimate(0.49).vehicles[0].rotation, frames.quat_to_rot(q), atol=1e-12
    )


def test_a_90_degree_orientation_flip_for_one_frame_is_rejected() -> None:
    est = MocapEstimator(100.0)
    for k in range(50):
        est.update(k / 100.0, _pose(HOVER[0]), _pose(HOVER[1], 0.3), _pose(HOVER[2]))
    R_before = est.estimate(0.49).vehicles[0].rotation
    flipped = _pose(HOVER[1], 0.3 + math.pi / 2)
    assert est.update(0.50, _pose(HOVER[0]), flipped, _pose(HOVER[2]))[1] == "orientation_jump"
    np.testing.assert_array_equal(est.estimate(0.50).vehicles[0].rotation, R_before)
    assert est.update(0.51, _pose(HOVER[0]), _pose(HOVER[1], 0.3), _pose(HOVER[2]))[1] == "ok"
    # and the bar axis (from the bar's orientation) ignores a flipped bar frame too
    n_before = est.estimate(0.51).n
    bar_flip = Pose(
        HOVER[0], frames.rot_to_quat(frames.thrust_dir_yaw_to_rot(np.array([1.0, 0, 0]), 0.0))
    )
    assert est.update(0.52, bar_flip, None, None)[0] == "orientation_jump"
    np.testing.assert_array_equal(est.estimate(0.52).n, n_before)
    assert est.rejected[1] == {"orientation_jump": 1}
    assert est.rejected[0] == {"orientation_jump": 1}


def test_non_finite_and_non_unit_poses_are_rejected() -> None:
    est = MocapEstimator(100.0)
    est.update(0.0, _pose(HOVER[0]), _pose(HOVER[1]), _pose(HOVER[2]))
    nan_p = Pose(np.array([np.nan, 0.0, 1.0]), LEVEL)
    inf_q = Pose(HOVER[2], np.array([np.inf, 0.0, 0.0, 0.0]))
    zero_q = Pose(HOVER[0], np.zeros(4))
    assert est.update(0.01, zero_q, nan_p, inf_q) == ("bad_quaternion", "non_finite", "non_finite")
    # never seen before: still not let in
    fresh = MocapEstimator(100.0)
    assert fresh.update(0.0, nan_p, None, None)[0] == "non_finite"
    assert not fresh.estimate(0.0).bar.seen
    s = est.estimate(0.01)
    assert all(np.all(np.isfinite(b.position)) for b in (s.bar, *s.vehicles))


def test_the_gate_widens_with_the_time_since_the_last_accepted_frame() -> None:
    g = MocapGate()
    assert g.position_gate(0.0) == g.position_m
    assert g.position_gate(0.01) < 0.25 < 0.5  # a 0.5 m spike at 100 Hz is out
    assert g.position_gate(1.0) > 10.0  # anywhere a multirotor can get to in a second
    assert g.angle_gate(0.004) < math.radians(35.0) < math.radians(90.0)
    assert g.angle_gate(0.5) > math.pi
    off = MocapEstimator(100.0, gate=MocapGate(enabled=False))
    off.update(0.0, _pose(HOVER[0]), None, None)
    assert off.update(0.01, _pose(HOVER[0] + 5.0), None, None)[0] == "ok"


def test_a_frozen_pose_goes_stale_after_freeze_frames_and_recovers_with_noise() -> None:
    """A stuck tracker repeats the last pose bit for bit: after MocapGate.freeze_frames identical
    frames the body is not seen any more (it goes stale); a moving, noisy pose is seen again."""
    rate = 100.0
    est = MocapEstimator(
        rate_hz=rate, stale_after=0.1, gate=MocapGate(freeze_frames=FREEZE_FRAMES_LIVE)
    )
    rng = np.random.default_rng(3)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    frozen = Pose(np.array([0.3, -0.2, 1.0]), q)
    verdicts = []
    for k in range(40):
        t = k / rate
        noisy = Pose(np.array([0.3, -0.2, 1.0]) + rng.normal(0.0, 5e-4, 3), q)
        pose = noisy if k < 10 else frozen
        verdicts.append(est.update(t, pose, noisy, noisy)[0])
    # frames 10..19: the first frozen frame is new, nine repeats are still accepted; then rejected
    assert verdicts[:20] == ["ok"] * 20
    assert verdicts[20:] == [GateReason.FROZEN] * 20
    assert est.rejected[0][GateReason.FROZEN] == 20
    e = est.estimate(39 / rate)
    assert not e.valid
    assert e.bar.age == pytest.approx((39 - 19) / rate)
    # noise again: accepted at once (the filter predicts a still body)
    t = 40 / rate
    assert est.update(t, Pose(frozen.position + 1e-4, q), None, None)[0] == "ok"
    assert est.estimate(t).bar.age == 0.0


def test_freeze_detection_is_off_by_default_for_noise_free_synthetic_input() -> None:
    est = MocapEstimator(rate_hz=100.0)
    pose = Pose(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert all(est.update(k / 100.0, pose, pose, pose) == ("ok", "ok", "ok") for k in range(50))


def test_the_unrolled_filter_step_equals_the_loop() -> None:
    """AlphaBeta.update has an unrolled form for 3-vector tuples (each body, every frame); it must
    give the loop's numbers bit for bit, with a variable frame interval."""
    rng = np.random.default_rng(2)
    fast, loop = AlphaBeta(3, 8.0, 250.0), AlphaBeta(3, 8.0, 250.0)
    t = 0.0
    for _ in range(500):
        t += float(rng.uniform(0.002, 0.02))
        x = tuple(float(c) for c in rng.normal(0.0, 1.0, 3))
        fast.update(x, t)
        loop.update(list(x), t)  # a list takes the loop
        assert fast.xs == loop.xs
        assert fast.vs == loop.vs
    assert any(v != 0.0 for v in fast.vs)
