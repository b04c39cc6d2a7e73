"""The preflight checks (flightapp/safety/preflight.py): both sides of every limit, values to machine
precision, and the frame mistakes the attitude checks exist for (y-up, ENU/NED, a yaw offset)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightapp import frames
from flightapp.config import ConfigError, load_mission
from flightapp.config.limits import limits_from_mission, preflight_limits
from flightapp.config.schema import SafetyConfig
from flightapp.core.params import SystemParams, VehicleParams
from flightapp.flight.estimator import BodyEstimate, StateEstimate
from flightapp.mocap.conventions import Y_UP, Mat3, SourceConvention
from flightapp.safety.preflight import (
    CheckResult,
    check_attitude,
    check_battery,
    check_geometry,
    check_ground_state,
    check_link,
    check_mocap_rate,
    check_thrust_headroom,
    failures,
    heading_offset,
    mocap_attitude_ned,
)

LIM = preflight_limits(SafetyConfig())  # the config's defaults (docs/config.md)
EPS = 1e-9
IDS = ("astec", "tarot")
# the paper's rig: astec 1.45 m cable at d = +1 m, tarot 1.2 m at d = -1 m
PARAMS = SystemParams(
    m=1.48, J=1.29, vehicles=(VehicleParams(2.22, 1.45, 1.0), VehicleParams(3.53, 1.2, -1.0))
)


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def enu_flu_from_ned_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The mocap rotation (FLU in ENU) of a body whose ATTITUDE (FRD in NED) is roll, pitch, yaw."""
    return frames.rot_ned_frd_to_enu_flu(rz(yaw) @ ry(pitch) @ rx(roll))


def body(p: tuple[float, float, float], R: np.ndarray | None = None) -> BodyEstimate:
    return BodyEstimate(np.array(p), np.zeros(3), np.eye(3) if R is None else R, 0.0, True)


def estimate(
    bar: tuple[float, float, float],
    n: tuple[float, float, float],
    v1: tuple[float, float, float],
    v2: tuple[float, float, float],
) -> StateEstimate:
    return StateEstimate(0.0, body(bar), (body(v1), body(v2)), np.array(n), np.zeros(3), True)


def on_ground(gap1: float = 0.6, gap2: float = 0.6) -> StateEstimate:
    """The lab before take-off: bar on the floor along x, each vehicle `gap` beyond its end."""
    return estimate(
        (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0 + gap1, 0.0, 0.0), (-1.0 - gap2, 0.0, 0.0)
    )


def by(results: list[CheckResult], check: str, subject: str) -> CheckResult:
    (r,) = [r for r in results if r.check == check and r.subject == subject]
    return r


# ------------------------------------------------------------------------------------ links


def test_link_fresh_heartbeat_passes_up_to_the_limit_and_fails_beyond() -> None:
    ok = check_link("astec", True, 1.5, LIM)
    assert ok.passed
    assert ok.value == 1.5
    assert ok.limit == 1.5
    assert ok.message == "astec: link up, last HEARTBEAT 1.50 s ago (limit 1.5 s)"
    late = check_link("astec", True, 1.5 + EPS, LIM)
    assert not late.passed
    assert late.message == "astec: link down: last HEARTBEAT 1.50 s ago (limit 1.5 s)"
    assert not check_link("astec", False, 0.1, LIM).passed  # the link itself says it is down
    never = check_link("tarot", False, math.inf, LIM)
    assert not never.passed
    assert never.value is None
    assert never.message == "tarot: no HEARTBEAT received"


def test_ground_state_disarmed_landed_standby_passes() -> None:
    rs = check_ground_state("astec", armed=False, landed_state=1, system_status=3)
    assert [r.check for r in rs] == ["armed", "landed", "armable"]
    assert not failures(rs)
    # an autopilot that does not send EXTENDED_SYS_STATE (landed state 0, undefined) is accepted
    assert not failures(check_ground_state("astec", False, 0, 3))


@pytest.mark.parametrize(
    ("armed", "landed", "status", "message"),
    [
        (True, 1, 3, "astec: already armed"),
        (False, 2, 3, "astec: not landed (landed_state 2)"),
        (False, 1, 5, "astec: not ready to arm: system status 5 (CRITICAL), expected 3 (STANDBY)"),
        (
            False,
            1,
            2,
            "astec: not ready to arm: system status 2 (CALIBRATING), expected 3 (STANDBY)",
        ),
    ],
)
def test_ground_state_failures_are_named(
    armed: bool, landed: int, status: int, message: str
) -> None:
    (f,) = failures(check_ground_state("astec", armed, landed, status))
    assert f.message == message


# ------------------------------------------------------------------------------------ mocap


def test_mocap_rate_at_the_fraction_passes_and_one_frame_less_fails() -> None:
    ok = check_mocap_rate("bar", 90, 1.0, 100.0, LIM)
    assert ok.passed
    assert ok.value == 90.0
    assert ok.limit == pytest.approx(90.0, abs=1e-12)
    bad = check_mocap_rate("astec", 89, 1.0, 100.0, LIM)
    assert not bad.passed
    assert bad.value == 89.0
    assert bad.message == (
        "mocap: astec tracked at 89.0 Hz < 90.0 Hz (90% of the configured 100 Hz, 89 frames in 1 s)"
    )
    # the fraction and the window are honoured: 0.5 x 120 Hz over 2 s needs 120 frames
    half = replace(LIM, min_mocap_rate_fraction=0.5)
    assert check_mocap_rate("bar", 120, 2.0, 120.0, half).passed
    assert not check_mocap_rate("bar", 119, 2.0, 120.0, half).passed


# ------------------------------------------------------------------------------------ geometry


def test_geometry_of_the_lab_before_take_off_passes_with_exact_values() -> None:
    rs = check_geometry(on_ground(0.6, 0.5), PARAMS, IDS, LIM)
    assert not failures(rs)
    assert by(rs, "cable_reach", "astec").value == pytest.approx(0.6, abs=1e-15)
    assert by(rs, "cable_reach", "astec").limit == pytest.approx(1.55, abs=1e-15)
    assert by(rs, "cable_reach", "tarot").value == pytest.approx(0.5, abs=1e-15)
    assert by(rs, "bar_level", "bar").value == 0.0
    assert {r.subject for r in rs if r.check == "on_ground"} == {"bar", "astec", "tarot"}


def test_cable_reach_passes_at_cable_plus_tolerance_and_fails_beyond() -> None:
    # astec 1.45 m cable + 0.1 m: at 1.55 m - eps from its attachment (x = 1) it is in reach
    inside = check_geometry(on_ground(1.55 - 1e-6), PARAMS, IDS, LIM)
    assert by(inside, "cable_reach", "astec").passed
    outside = check_geometry(on_ground(1.55 + 1e-6), PARAMS, IDS, LIM)
    (f,) = failures(outside)
    assert f.check == "cable_reach"
    assert f.subject == "astec"
    assert f.value == pytest.approx(1.55 + 1e-6, abs=1e-12)
    assert f.message.startswith("astec: 1.550 m from its attachment point (d = 1 m), beyond its ")
    assert "cable 1.45 m + 0.1 m" in f.message


def test_cable_reach_is_three_dimensional() -> None:
    # 0.6 m out and 1.5 m up: 1.6155 m from the attachment, beyond 1.45 + 0.1 (and off the floor)
    est = estimate((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.6, 0.0, 1.5), (-1.6, 0.0, 0.0))
    rs = check_geometry(est, PARAMS, IDS, LIM)
    reach = by(rs, "cable_reach", "astec")
    assert not reach.passed
    assert reach.value == pytest.approx(math.hypot(0.6, 1.5), abs=1e-15)
    assert not by(rs, "on_ground", "astec").passed


def test_a_config_that_swaps_the_vehicles_ends_fails_both_by_name() -> None:
    swapped = SystemParams(
        m=1.48,
        J=1.29,
        vehicles=(VehicleParams(2.22, 1.45, -1.0), VehicleParams(3.53, 1.2, 1.0)),
    )
    fs = failures(check_geometry(on_ground(), swapped, IDS, LIM))
    assert [(f.check, f.subject) for f in fs] == [
        ("cable_reach", "astec"),
        ("cable_reach", "tarot"),
    ]
    assert fs[0].value == pytest.approx(2.6, abs=1e-15)


def test_a_configured_cable_shorter_than_the_measured_distance_fails() -> None:
    short = SystemParams(
        m=1.48, J=1.29, vehicles=(PARAMS.vehicles[0], VehicleParams(3.53, 0.4, -1.0))
    )
    (f,) = failures(check_geometry(on_ground(), short, IDS, LIM))
    assert (f.check, f.subject) == ("cable_reach", "tarot")
    assert "beyond its cable 0.4 m + 0.1 m" in f.message


@pytest.mark.parametrize(("dz", "passed"), [(0.1 - 1e-9, True), (0.1 + 1e-9, False)])
def test_bar_level_limits_the_height_difference_of_the_attachment_points(
    dz: float, passed: bool
) -> None:
    # (d1 - d2) n_z = 2 n_z: the attachment points dz apart in height
    nz = dz / 2.0
    n = (math.sqrt(1.0 - nz * nz), 0.0, nz)
    rs = check_geometry(
        estimate((0.0, 0.0, 0.0), n, (1.6, 0.0, 0.0), (-1.6, 0.0, 0.0)), PARAMS, IDS, LIM
    )
    level = by(rs, "bar_level", "bar")
    assert level.passed is passed
    assert level.value == pytest.approx(dz, abs=1e-15)


@pytest.mark.parametrize(
    ("z", "passed"), [(0.5, True), (0.5 + 1e-9, False), (-0.1, True), (-0.1 - 1e-9, False)]
)
def test_bodies_on_the_ground_between_below_floor_tolerance_and_ground_height(
    z: float, passed: bool
) -> None:
    est = estimate((0.0, 0.0, z), (1.0, 0.0, 0.0), (1.6, 0.0, 0.0), (-1.6, 0.0, 0.0))
    bar = by(check_geometry(est, PARAMS, IDS, LIM), "on_ground", "bar")
    assert bar.passed is passed
    assert bar.value == z


# ------------------------------------------------------------------------------------ attitude


def test_attitude_and_heading_agree_for_the_same_body() -> None:
    att = (math.radians(2.0), math.radians(-1.0), math.radians(40.0))
    R = enu_flu_from_ned_euler(*att)
    back = mocap_attitude_ned(R)
    assert back == pytest.approx(att, abs=1e-14)
    rs = check_attitude("astec", att, R, LIM)
    assert [r.check for r in rs] == ["attitude", "heading"]
    assert not failures(rs)
    assert rs[0].value == pytest.approx(0.0, abs=1e-12)
    assert rs[1].value == pytest.approx(0.0, abs=1e-12)
    assert heading_offset(att, R) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(("delta_deg", "passed"), [(5.0 - 1e-6, True), (5.0 + 1e-6, False)])
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_roll_and_pitch_must_agree_within_the_limit(
    axis: str, delta_deg: float, passed: bool
) -> None:
    d = math.radians(delta_deg)
    ap = (0.0, 0.0, math.radians(30.0))
    mocap = (d, 0.0, ap[2]) if axis == "roll" else (0.0, d, ap[2])
    att, head = check_attitude("tarot", ap, enu_flu_from_ned_euler(*mocap), LIM)
    assert att.passed is passed
    assert att.value == pytest.approx(delta_deg, abs=1e-9)
    assert head.passed
    assert head.value == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(("offset_deg", "passed"), [(10.0 - 1e-6, True), (-10.0 - 1e-6, False)])
def test_heading_offset_within_the_limit_passes_beyond_fails(
    offset_deg: float, passed: bool
) -> None:
    ap_yaw_enu = math.radians(30.0)
    mocap = rz(ap_yaw_enu - math.radians(offset_deg))  # level, heading 30 deg - offset (ENU)
    ap = (0.0, 0.0, frames.yaw_enu_to_ned(ap_yaw_enu))
    assert heading_offset(ap, mocap) == pytest.approx(math.radians(offset_deg), abs=1e-14)
    att, head = check_attitude("astec", ap, mocap, LIM)
    assert att.passed
    assert head.passed is passed
    assert head.value == pytest.approx(offset_deg, abs=1e-9)


def test_heading_offset_wraps_across_pi() -> None:
    ap = (0.0, 0.0, frames.yaw_enu_to_ned(math.radians(179.0)))
    assert heading_offset(ap, rz(math.radians(-179.0))) == pytest.approx(
        math.radians(-2.0), abs=1e-14
    )


def _mat3(m: np.ndarray) -> Mat3:
    r = [(float(row[0]), float(row[1]), float(row[2])) for row in m]
    return (r[0], r[1], r[2])


def test_y_up_mocap_read_as_z_up_fails_the_attitude_check() -> None:
    # a level vehicle facing 30 deg (ENU); the mocap system is y-up, the mission says z-up
    truth = rz(math.radians(30.0))
    ap = mocap_attitude_ned(truth)  # the autopilot's IMU sees the truth
    src = np.array(SourceConvention(Y_UP).rotation_from_world(_mat3(truth)))
    att, head = check_attitude("astec", ap, src, LIM)  # the adapter applies no remap
    assert not att.passed
    assert att.value == pytest.approx(30.0, abs=1e-9)  # turned 30 deg about a horizontal axis
    assert "mocap up axis or axes wrong" in att.message
    assert not head.passed
    # the correct convention brings it back, to machine precision
    fixed = np.array(SourceConvention(Y_UP).rotation_to_world(_mat3(src)))
    assert not failures(check_attitude("astec", ap, fixed, LIM))


def test_y_up_mistake_is_invisible_at_the_pose_the_body_was_defined_in() -> None:
    # the rigid body's own frame is the source's: level and facing the source's x axis it reads the
    # identity under any convention (docs/safety.md: turn the vehicles before preflight)
    truth = np.eye(3)
    src = np.array(SourceConvention(Y_UP).rotation_from_world(_mat3(truth)))
    assert not failures(check_attitude("astec", mocap_attitude_ned(truth), src, LIM))


def test_ned_mocap_read_as_enu_reverses_headings_and_fails_the_heading_check() -> None:
    # a source in NED taken for ENU: R' = E R E^T with E = ENU_TO_NED (down taken for up)
    truth = rz(math.radians(30.0))
    E = frames.ENU_TO_NED
    wrong = E @ truth @ E.T
    assert np.allclose(wrong, rz(math.radians(-30.0)), atol=1e-15)
    att, head = check_attitude("tarot", mocap_attitude_ned(truth), wrong, LIM)
    assert att.passed  # still level
    assert not head.passed
    assert head.value == pytest.approx(60.0, abs=1e-9)


def test_ned_attitude_taken_for_enu_fails_the_heading_check() -> None:
    # the FRD-in-NED attitude handed over as FLU-in-ENU: at heading 0 it reads 90 deg
    truth = rz(0.0)
    wrong = frames.rot_enu_flu_to_ned_frd(truth)
    att, head = check_attitude("astec", mocap_attitude_ned(truth), wrong, LIM)
    assert att.passed
    assert not head.passed
    assert head.value == pytest.approx(-90.0, abs=1e-9)
    assert head.message == (
        "astec: heading offset autopilot - mocap -90.0 deg exceeds 10 deg: mocap axes "
        "(mocap.axes), an ENU/NED mix-up or the autopilot's heading source wrong"
    )


def test_a_90_degree_yaw_offset_fails_the_heading_check_only() -> None:
    # e.g. the vehicle's rigid body defined with its nose along the mocap y axis
    truth = rz(math.radians(10.0))
    ap = mocap_attitude_ned(truth)
    att, head = check_attitude("astec", ap, truth @ rz(math.radians(90.0)), LIM)
    assert att.passed
    assert att.value == pytest.approx(0.0, abs=1e-9)
    assert not head.passed
    assert head.value == pytest.approx(-90.0, abs=1e-9)


def test_no_attitude_from_the_autopilot_fails() -> None:
    (r,) = check_attitude("tarot", None, np.eye(3), LIM)
    assert not r.passed
    assert r.value is None
    assert (
        r.message == "tarot: no ATTITUDE from the autopilot: cannot compare its attitude with mocap"
    )


def test_tolerances_are_configurable() -> None:
    wide = replace(LIM, attitude_tol_deg=20.0, heading_tol_deg=95.0)
    truth = rz(0.0)
    assert not failures(
        check_attitude("astec", mocap_attitude_ned(truth), truth @ rz(math.pi / 2), wide)
    )
    assert not failures(
        check_attitude("astec", (math.radians(15.0), 0.0, math.pi / 2), truth, wide)
    )


# ------------------------------------------------------------------------------------ power


@pytest.mark.parametrize(("pct", "passed"), [(40, True), (39, False), (100, True), (0, False)])
def test_battery_at_the_threshold_passes_below_fails(pct: int, passed: bool) -> None:
    r = check_battery("astec", pct, LIM)
    assert r.passed is passed
    assert r.value == float(pct)
    assert r.limit == 40.0
    if not passed:
        assert r.message == f"astec: battery {pct}% below 40% (safety.battery_arm_pct)"


@pytest.mark.parametrize("pct", [None, -1])
def test_unknown_battery_is_refused(pct: int | None) -> None:
    r = check_battery("tarot", pct, LIM)
    assert not r.passed
    assert r.value is None
    assert r.message.startswith("tarot: battery level unknown")


@pytest.mark.parametrize(("hover", "passed"), [(0.85 * 58.0, True), (0.85 * 58.0 + 1e-9, False)])
def test_thrust_headroom_at_the_configured_fraction(hover: float, passed: bool) -> None:
    r = check_thrust_headroom("astec", hover, 58.0, LIM)
    assert r.passed is passed
    assert r.value == hover / 58.0
    assert r.message == "astec: hover needs 85% of max thrust (limit 85%)"
    tight = check_thrust_headroom(
        "astec", 0.5 * 58.0, 58.0, replace(LIM, max_hover_thrust_fraction=0.4)
    )
    assert not tight.passed
    assert tight.message == "astec: hover needs 50% of max thrust (limit 40%)"


def test_failure_messages_never_hold_the_abort_texts_separator() -> None:
    # the runtime refuses with "preflight failed: " + "; ".join(messages)
    rs = [
        *check_ground_state("astec", True, 2, 5),
        check_link("astec", False, 3.0, LIM),
        check_link("astec", False, math.inf, LIM),
        check_mocap_rate("bar", 10, 1.0, 100.0, LIM),
        *check_geometry(
            estimate((0.0, 0.0, 2.0), (0.0, 0.6, 0.8), (5.0, 0.0, -1.0), (-5.0, 0.0, 3.0)),
            PARAMS,
            IDS,
            LIM,
        ),
        *check_attitude("astec", (1.0, 0.5, 2.0), np.eye(3), LIM),
        *check_attitude("astec", None, np.eye(3), LIM),
        check_battery("astec", None, LIM),
        check_battery("astec", 3, LIM),
        check_thrust_headroom("astec", 57.0, 58.0, LIM),
    ]
    assert len(failures(rs)) == len(rs)
    for r in rs:
        assert "; " not in r.message, r.message
    # and the passing ones neither (they are logged as events)
    ok = [*check_attitude("astec", (0.0, 0.0, 0.0), frames.rot_ned_frd_to_enu_flu(np.eye(3)), LIM)]
    assert not failures(ok)
    for r in ok:
        assert "; " not in r.message, r.message


# ------------------------------------------------------------------------------------ config


HOVER = Path(__file__).resolve().parents[2] / "missions" / "hover.yaml"


def test_the_preflight_limits_default_as_documented() -> None:
    s = SafetyConfig()
    assert (s.battery_arm_pct, s.battery_land_pct) == (40, 15)
    assert s.max_hover_thrust_fraction == 0.85
    assert s.min_mocap_rate_fraction == 0.9
    assert (s.preflight_geometry_tol_m, s.preflight_ground_height_m) == (0.1, 0.5)
    assert (s.preflight_attitude_tol_deg, s.preflight_heading_tol_deg) == (5.0, 10.0)
    m = load_mission(HOVER, ["safety.preflight_heading_tol_deg=20.0", "safety.battery_arm_pct=60"])
    assert m.config.safety.preflight_heading_tol_deg == 20.0
    assert m.config.safety.battery_arm_pct == 60
    # and preflight judges against them
    lim = limits_from_mission(m).preflight
    assert (lim.heading_tol_deg, lim.battery_arm_pct) == (20.0, 60)


@pytest.mark.parametrize(
    ("overrides", "path", "reason"),
    [
        (
            ["safety.battery_arm_pct=15"],
            "safety.battery_arm_pct",
            "must exceed battery_land_pct = 15%",
        ),
        (
            ["safety.battery_land_pct=50", "safety.battery_arm_pct=45"],
            "safety.battery_arm_pct",
            "45% must exceed battery_land_pct = 50%",
        ),
        (["safety.battery_arm_pct=101"], "safety.battery_arm_pct", ""),
        (["safety.max_hover_thrust_fraction=1.2"], "safety.max_hover_thrust_fraction", ""),
        (["safety.min_mocap_rate_fraction=0.0"], "safety.min_mocap_rate_fraction", ""),
        (["safety.preflight_attitude_tol_deg=90.0"], "safety.preflight_attitude_tol_deg", ""),
        (["safety.preflight_geometry_tol_m=-0.1"], "safety.preflight_geometry_tol_m", ""),
        (["sim={battery_pct: {astec: 120}}"], "sim.battery_pct.astec", ""),
    ],
)
def test_preflight_limits_are_validated(overrides: list[str], path: str, reason: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_mission(HOVER, overrides)
    issues = {i.path: i.reason for i in exc.value.issues}
    assert path in issues, issues
    assert reason in issues[path]
