"""The flight plan: step kinds, timing rules, and their errors; the shipped missions' plans."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import pytest

from flightapp.config import ConfigError, load_mission
from flightapp.config.schema import Plan
from tests.config.helpers import HOVER_MISSION, PAPER_MISSION, inline_mission_doc, write


def goto(x: float, y: float, z: float, yaw: float, **kw: Any) -> dict[str, Any]:
    return {"goto": {"position": [x, y, z], "yaw_deg": yaw, **kw}}


def _plan_issues(tmp_path: Path, steps: list[Any], safety: dict[str, Any] | None = None) -> dict[str, str]:
    doc = inline_mission_doc()
    doc["plan"] = {"steps": steps}
    if safety is not None:
        doc["safety"] = safety
    with pytest.raises(ConfigError) as exc:
        load_mission(write(tmp_path, doc))
    return {i.path: i.reason for i in exc.value.issues}


def test_timeline_rules() -> None:
    plan = Plan.model_validate({"steps": [
        goto(0, 0, 1, 0),                                                        # 0 .. next at
        goto(1, 0, 1, 0, at=10.0, transition="minjerk", transition_time=2.0),   # 10 .. 10 + 2
        {"hold": {"duration": 5.0}},                                            # 12 .. 17
        goto(1, 1, 1, 90, duration=3.0),                                        # 17 .. 20
        goto(1, 1, 2, 90, at=25.0, duration=4.0),                               # 25 .. 29 (gap held)
        "land",                                                                 # 29 .. open
    ]})
    tl = plan.timeline()
    assert [s.kind for s in tl] == ["goto", "goto", "hold", "goto", "goto", "land"]
    assert [(s.start, s.end) for s in tl] == [(0.0, 10.0), (10.0, 12.0), (12.0, 17.0), (17.0, 20.0),
                                             (25.0, 29.0), (29.0, None)]
    assert tl[2].target == tl[1].target
    assert tl[5].target == (1.0, 1.0, 2.0)
    assert tl[1].transition == "minjerk"
    assert tl[1].transition_time == 2.0
    ref = tl[3].reference()
    assert ref.position == (1.0, 1.0, 1.0)
    assert ref.yaw == pytest.approx(math.pi / 2)


def test_paper_plan_follows_section_vii() -> None:
    m = load_mission(PAPER_MISSION)
    assert m.plan is not None
    tl = m.plan.timeline()
    first = tl[0]
    assert first.start == 0.0
    assert first.target == (0.4, -0.5, 0.4)
    assert first.yaw_deg == 90.0
    moves = [s for s in tl if s.kind == "goto"]
    # each later goto changes exactly one thing, in the paper's order: +0.5 m in x, yaw to 0, y move
    deltas = [(tuple(b - a for a, b in zip(p.target, q.target, strict=True)), q.yaw_deg - p.yaw_deg)
              for p, q in itertools.pairwise(moves)]
    assert deltas[0][0] == pytest.approx((0.5, 0.0, 0.0))
    assert deltas[0][1] == 0.0
    assert deltas[1] == ((0.0, 0.0, 0.0), -90.0)
    assert deltas[2][0][0] == 0.0
    assert deltas[2][0][1] != 0.0
    assert deltas[2][0][2] == 0.0
    assert deltas[2][1] == 0.0
    assert [round(s.start) for s in moves[1:]] == [55, 60, 80]
    assert tl[-1].kind == "land"


def test_hover_plan_holds_about_twenty_seconds_at_one_metre() -> None:
    m = load_mission(HOVER_MISSION)
    assert m.plan is not None
    first, last = m.plan.timeline()[0], m.plan.timeline()[-1]
    assert first.target[2] == pytest.approx(1.0, abs=0.2)
    assert first.end is not None
    assert 15.0 <= first.end - first.start <= 30.0
    assert last.kind == "land"


@pytest.mark.parametrize(
    ("steps", "path", "reason"),
    [
        ([{"hold": {"duration": 1.0}}, "land"], "plan.steps[0]", "first step must be a goto"),
        ([goto(0, 0, 1, 0, duration=1.0), "land", goto(0, 0, 1, 0)], "plan.steps[1].land", "last step"),
        ([goto(0, 0, 1, 0, at=5.0), goto(0, 0, 1, 0, at=5.0)], "plan.steps[1].goto.at", "not after"),
        ([goto(0, 0, 1, 0, duration=10.0), goto(0, 0, 1, 0, at=5.0)], "plan.steps[1].goto.at", "before step 0 ends"),
        ([goto(0, 0, 1, 0), {"hold": {}}, {"hold": {"duration": 1.0}}], "plan.steps[2].hold", "start time undefined"),
        ([goto(0, 0, 1, 0, transition="minjerk")], "plan.steps[0].goto.transition_time", "required"),
        ([goto(0, 0, 1, 0, transition_time=1.0)], "plan.steps[0].goto.transition_time", "minjerk"),
        ([goto(0, 0, 1, 0, duration=2.0, transition="minjerk", transition_time=3.0)],
         "plan.steps[0].goto.transition_time", "longer than the step"),
        ([goto(0, 0, 1, 0, transition="cubic", transition_time=1.0)], "plan.steps[0].goto.transition", "'minjerk'"),
        ([goto(0, 0, 1, 0, at=-1.0)], "plan.steps[0].goto.at", "greater than or equal to 0"),
        ([{"goto": {"position": [0, 0], "yaw_deg": 0}}], "plan.steps[0].goto.position[2]", "[x, y, z]"),
        ([{"goto": {"position": [0, 0, 1], "yaw_deg": 0}, "hold": {}}], "plan.steps[0]", "exactly one"),
        ([{"jump": {}}], "plan.steps[0].jump", "unknown key"),
        ([], "plan.steps", "at least 1"),
    ],
)
def test_plan_errors(tmp_path: Path, steps: list[Any], path: str, reason: str) -> None:
    issues = _plan_issues(tmp_path, steps)
    assert path in issues, issues
    assert reason in issues[path]


def test_plan_outside_geofence(tmp_path: Path) -> None:
    fence = {"geofence": {"min": [-2, -2, 0], "max": [2, 2, 3]}}
    issues = _plan_issues(tmp_path, [goto(0, 0, 1, 0, duration=1.0), goto(0, 3, 1, 0, duration=1.0)], fence)
    assert issues == {"plan.steps[1].goto.position": "outside safety.geofence"}


def test_the_vehicles_above_the_plan_must_fit_in_the_geofence(tmp_path: Path) -> None:
    """The bar at (0, 0, 1) fits a 2 m ceiling, the vehicle on the 1.45 m cable above it does not."""
    fence = {"geofence": {"min": [-2, -2, 0], "max": [2, 2, 2.0]}}
    issues = _plan_issues(tmp_path, [goto(0, 0, 1, 0, duration=1.0)], fence)
    assert "vehicle" in issues["plan.steps[0].goto.position"]
    assert "outside safety.geofence" in issues["plan.steps[0].goto.position"]


def test_geofence_must_be_ordered(tmp_path: Path) -> None:
    issues = _plan_issues(tmp_path, [goto(0, 0, 1, 0)], {"geofence": {"min": [0, 0, 0], "max": [1, 0, 2]}})
    assert "not on y" in issues["safety.geofence.max"]


def test_optional_sections_are_strict(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["mocap"] = {"system": "qualisys", "vehicle_bodies": {"astec": "a", "ghost": "g"}, "fps": 100}
    doc["sim"] = {"speed": 0}
    with pytest.raises(ConfigError) as exc:
        load_mission(write(tmp_path, doc))
    by_path = {i.path: i.reason for i in exc.value.issues}
    assert "unknown key" in by_path["mocap.fps"]
    assert "greater than 0" in by_path["sim.speed"]
    doc["mocap"] = {"system": "qualisys", "vehicle_bodies": {"astec": "a", "ghost": "g"}}
    del doc["sim"]
    with pytest.raises(ConfigError) as exc:
        load_mission(write(tmp_path, doc))
    assert "no vehicle with id 'ghost'" in {i.path: i.reason for i in exc.value.issues}["mocap.vehicle_bodies.ghost"]


def test_sim_tables_keyed_by_vehicle_id_name_a_misspelt_id(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    ids = [v["id"] for v in doc["vehicles"]]
    doc["sim"] = {
        "battery_pct": {ids[0]: 35, "tarrot": 20},
        "autopilot_params": {"astek": {"GUID_OPTIONS": 8}, ids[1]: {"GUID_OPTIONS": 8}},
        "battery_capacity_mah": {ids[1]: 8000, "ghost": 9000},
    }
    with pytest.raises(ConfigError) as exc:
        load_mission(write(tmp_path, doc))
    by_path = {i.path: i.reason for i in exc.value.issues}
    known = ", ".join(ids)
    assert by_path["sim.battery_pct.tarrot"] == f"no vehicle with id 'tarrot' (ids: {known})"
    assert by_path["sim.autopilot_params.astek"] == f"no vehicle with id 'astek' (ids: {known})"
    assert by_path["sim.battery_capacity_mah.ghost"] == f"no vehicle with id 'ghost' (ids: {known})"
    assert len(by_path) == 3  # the correct ids pass
    del doc["sim"]["battery_pct"]["tarrot"], doc["sim"]["autopilot_params"]["astek"]
    del doc["sim"]["battery_capacity_mah"]["ghost"]
    sim = load_mission(write(tmp_path, doc)).config.sim
    assert sim is not None
    assert sim.battery_pct == {ids[0]: 35}


def test_the_mission_trajectory_is_its_plan(tmp_path: Path) -> None:
    m = load_mission(PAPER_MISSION)
    traj, end = m.trajectory()
    assert end == 125.0  # the land step's start
    assert traj.at(0.0).position == (0.4, -0.5, 0.4)
    assert traj.at(58.0).position == pytest.approx((0.9, -0.5, 0.4))  # after the 3 s min-jerk
    doc = inline_mission_doc()
    del doc["plan"], doc["name"]  # a bare config file: a mission without a plan
    bare = load_mission(write(tmp_path, doc, "system.yaml"))
    with pytest.raises(ValueError, match="the mission has no plan to fly"):
        bare.trajectory()
