"""`--set PATH=VALUE`: parsing, applying before validation, and errors naming the path."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.config import ConfigError, ConfigIssue, load_mission, parse_override
from flightapp.config.overrides import OverrideError, format_loc, parse_path
from tests.config.helpers import PAPER_MISSION, inline_mission_doc, write


def _issues(path: Path, overrides: list[str]) -> tuple[ConfigIssue, ...]:
    with pytest.raises(ConfigError) as exc:
        load_mission(path, overrides)
    return exc.value.issues


def test_parse_path_and_format_loc() -> None:
    assert parse_path("vehicles[0].mass") == ("vehicles", 0, "mass")
    assert parse_path("vehicles.astec.mass") == ("vehicles", "astec", "mass")
    assert parse_path("vehicles.1.link.url") == ("vehicles", 1, "link", "url")
    assert parse_path("plan.steps[2].goto.position[1]") == ("plan", "steps", 2, "goto", "position", 1)
    for loc in (("vehicles", 1, "mass"), ("plan", "steps", 0, "goto", "at"), ("g",)):
        assert parse_path(format_loc(loc)) == loc
    with pytest.raises(ValueError, match="malformed"):
        parse_path("bar..mass")


def test_values_are_yaml() -> None:
    assert parse_override("bar.mass=2.0").value == 2.0
    assert parse_override("m_hat=known").value == "known"
    assert parse_override("saturations.p_x=null").value is None
    assert parse_override("x=[0, 0, 1]").value == [0, 0, 1]
    assert parse_override("vehicles[0].link.url=udpin://0.0.0.0:14541").value == "udpin://0.0.0.0:14541"
    with pytest.raises(OverrideError) as exc:
        parse_override("bar.mass")
    assert exc.value.issue.file == "--set"
    assert "PATH=VALUE" in exc.value.issue.reason


def test_bar_mass_override_changes_mass_and_derived_inertia() -> None:
    base = load_mission(PAPER_MISSION).system_params()
    p = load_mission(PAPER_MISSION, ["bar.mass=2.0"]).system_params()
    assert p.m == 2.0
    # geometry without rod_mass: the rod takes the extra 0.52 kg, J grows by 0.52 L^2 / 12
    assert pytest.approx((2.0 - base.m) * 2.0**2 / 12, rel=1e-12) == p.J - base.J


def test_vehicle_by_index_and_by_id_agree() -> None:
    by_index = load_mission(PAPER_MISSION, ["vehicles[0].mass=2.5"]).system_params()
    by_id = load_mission(PAPER_MISSION, ["vehicles.astec.mass=2.5"]).system_params()
    by_dot_index = load_mission(PAPER_MISSION, ["vehicles.0.mass=2.5"]).system_params()
    assert by_index == by_id == by_dot_index
    assert by_index.m1 == 2.5
    assert by_index.m2 == load_mission(PAPER_MISSION).system_params().m2


def test_overrides_apply_in_order_and_to_the_referenced_config() -> None:
    m = load_mission(PAPER_MISSION, ["vehicles.tarot.cable_length=1.3", "vehicles[1].cable_length=1.4",
                                     "m_hat=unknown", "gains.base.k_r=6"])
    assert m.system_params().l2 == 1.4
    assert m.m_hat() == 0.0
    base = m.base_gains()
    assert base is not None
    assert base.k_r == 6.0
    assert all(g.k_r == 6.0 for g in m.gains())


def test_override_can_create_an_optional_section() -> None:
    m = load_mission(PAPER_MISSION, ["saturations.p_x=0.5", "saturations.i_z=2"])
    s = m.saturations()
    assert (s.p_x, s.i_z, s.d_x) == (0.5, 2.0, None)


def test_override_plan_fields(tmp_path: Path) -> None:
    m = load_mission(write(tmp_path, inline_mission_doc()), ["plan.steps[0].goto.position=[0.5, 0.0, 1.2]",
                                                             "plan.steps[0].goto.yaw_deg=45"])
    assert m.plan is not None
    step = m.plan.timeline()[0]
    assert step.target == (0.5, 0.0, 1.2)
    assert step.yaw_deg == 45.0


@pytest.mark.parametrize(
    ("override", "path", "reason"),
    [
        ("bar.mas=2.0", "bar.mas", "did you mean 'mass'"),
        ("colour=red", "colour", "no field 'colour'"),
        ("vehicles.foo.mass=2", "vehicles.foo.mass", "no element with id 'foo'"),
        ("vehicles[2].mass=2", "vehicles[2].mass", "out of range"),
        ("bar.mass.value=2", "bar.mass.value", "no field 'value'"),
        ("bar[0]=1", "bar[0]", "not a list"),
        ("gains.base.kpx=1", "gains.base.kpx", "did you mean 'kp_x'"),
        ("bar.mass", "bar.mass", "PATH=VALUE"),
        ("bar.=1", "bar.", "malformed"),
        ("bar.mass=[1", "bar.mass", "not YAML"),
    ],
)
def test_bad_override_is_an_error_naming_the_path(override: str, path: str, reason: str) -> None:
    issues = _issues(PAPER_MISSION, [override])
    assert len(issues) == 1, [str(i) for i in issues]
    (issue,) = issues
    assert issue.file == "--set"
    assert issue.path == path
    assert reason in issue.reason


def test_invalid_override_value_names_field_and_override() -> None:
    (issue,) = _issues(PAPER_MISSION, ["vehicles.tarot.mass=-1"])
    assert issue.path == "vehicles[1].mass"
    assert "greater than 0" in issue.reason
    assert "--set vehicles.tarot.mass=-1" in issue.reason
    assert issue.file.endswith("paper_experiment.yaml")  # where the overridden field lives


def test_override_triggers_relational_checks(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["bar"] = {"mass": 1.48, "length": 2.0, "inertia": 1.29}
    # a 1 m bar puts both attachment points (d = +-1 m) off it
    paths = {i.path for i in _issues(write(tmp_path, doc), ["bar.length=1.0"])}
    assert paths == {"vehicles[0].d", "vehicles[1].d"}
    # with the tip plates of the shipped geometry, the plates are off the bar too
    paths = {i.path for i in _issues(PAPER_MISSION, ["bar.length=1.0"])}
    assert paths == {"vehicles[0].d", "vehicles[1].d", "bar.geometry.point_masses[0].position",
                     "bar.geometry.point_masses[1].position"}


def test_all_bad_overrides_are_reported_together() -> None:
    issues = _issues(PAPER_MISSION, ["bar.mas=1", "nonsense", "vehicles.x.mass=1", "bar.mass=0"])
    assert [i.path for i in issues if i.file == "--set"] == ["nonsense", "bar.mas", "vehicles.x.mass"]
    assert any(i.path == "bar.mass" for i in issues)
