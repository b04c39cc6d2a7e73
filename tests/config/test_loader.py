"""Loading the shipped files, conversion to the core dataclasses, and every bad-input case."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from flightapp.config import ConfigError, ConfigIssue, load_mission
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains, ControllerConfig
from tests.config.helpers import (
    HOVER_MISSION,
    PAPER_CONFIG,
    PAPER_MISSION,
    inline_mission_doc,
    paper_config_doc,
    write,
)
from tests.conftest import paper_system

Doc = dict[str, Any]


def _issues(path: Path, overrides: list[str] | None = None) -> tuple[ConfigIssue, ...]:
    with pytest.raises(ConfigError) as exc:
        load_mission(path, overrides or [])
    return exc.value.issues


def _only(issues: tuple[ConfigIssue, ...], path: str) -> ConfigIssue:
    hits = [i for i in issues if i.path == path]
    assert hits, f"no issue at {path!r}; got {[str(i) for i in issues]}"
    return hits[0]


# ------------------------------------------------------------------------------ shipped files


def test_paper_mission_converts_to_the_paper_system() -> None:
    got, want = load_mission(PAPER_MISSION).system_params(), paper_system()
    assert (got.m, got.J, got.g) == pytest.approx((want.m, want.J, want.g), rel=1e-12)
    for x, y in zip(got.vehicles, want.vehicles, strict=True):
        assert (x.mass, x.cable_length, x.d) == (y.mass, y.cable_length, y.d)


def test_round_trip_to_core_dataclasses() -> None:
    mission = load_mission(PAPER_MISSION)
    doc = paper_config_doc()
    base = BaseGains(**doc["gains"]["base"])
    assert mission.base_gains() == base
    params = mission.system_params()
    assert mission.gains() == design_gains(params, base)
    assert mission.m_hat() == params.m  # m_hat: known
    assert mission.vehicle_ids == ("astec", "tarot")
    cc = mission.controller_config()
    assert isinstance(cc, ControllerConfig)
    assert cc.params == params
    assert cc.gains == mission.gains()
    assert cc.m_hat == params.m
    assert mission.saturations() == cc.saturations
    tm = mission.thrust_models()
    for v, model in zip(doc["vehicles"], tm, strict=True):
        assert model.max_thrust == v["thrust"]["max_thrust_n"]
        assert model.curve == v["thrust"]["curve"]
    assert mission.config_path is not None
    assert mission.config_path.resolve() == PAPER_CONFIG.resolve()


def test_shipped_thrust_models_carry_the_loaded_hover_thrust_with_margin() -> None:
    mission = load_mission(PAPER_MISSION)
    p = mission.system_params()
    for i, tm in enumerate(mission.thrust_models()):
        dj, di = p.vehicles[1 - i].d, p.vehicles[i].d
        hover = (p.vehicles[i].mass + p.m * dj / (dj - di)) * p.g
        assert 1.5 * hover < tm.max_thrust < 3.0 * hover


def test_hover_mission_and_bare_config_load() -> None:
    hover = load_mission(HOVER_MISSION)
    assert hover.name == "hover"
    assert hover.plan is not None
    assert hover.plan.steps[-1].kind == "land"
    bare = load_mission(PAPER_CONFIG)
    assert bare.name == PAPER_CONFIG.stem
    assert bare.plan is None
    assert bare.system_params() == hover.system_params()


def test_inline_mission_equals_referenced(tmp_path: Path) -> None:
    inline = load_mission(write(tmp_path, inline_mission_doc()))
    assert inline.config_path is None
    ref = load_mission(PAPER_MISSION)
    assert inline.system_params() == ref.system_params()
    assert inline.gains() == ref.gains()


def test_m_hat_words_and_numbers(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    for value, expected in (("known", doc["bar"]["mass"]), ("unknown", 0.0), (1.2, 1.2), (0, 0.0)):
        doc["m_hat"] = value
        assert load_mission(write(tmp_path, doc)).m_hat() == expected


def test_per_vehicle_gains_are_used_as_given(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    base = doc["gains"]["base"]
    g1 = dict(base, kp_x=1.7)
    g2 = dict(base, kp_x=2.3)
    doc["gains"] = {"per_vehicle": {"tarot": g2, "astec": g1}}  # order of the mapping does not matter
    mission = load_mission(write(tmp_path, doc))
    assert mission.base_gains() is None
    a, b = mission.gains()
    assert (a.kp_x, b.kp_x) == (1.7, 2.3)
    assert a.as_dict() == {k: float(v) for k, v in g1.items()}


def test_saturations_convert(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["saturations"] = {"p_x": 0.5, "i_z": 2.0}
    s = load_mission(write(tmp_path, doc)).saturations()
    assert (s.p_x, s.i_z, s.p_y) == (0.5, 2.0, None)


# ------------------------------------------------------------------------------ geometry inertia


def test_inertia_from_geometry_is_rod_plus_point_masses(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    L, m = 1.6, 2.0
    pms = [(0.3, 0.8), (0.3, -0.8), (0.2, 0.25), (0.2, -0.25)]
    doc["bar"] = {"mass": m, "length": L,
                  "geometry": {"point_masses": [{"mass": a, "position": x} for a, x in pms]}}
    for v, d in zip(doc["vehicles"], (0.8, -0.8), strict=True):
        v["d"] = d
    rod = m - sum(a for a, _ in pms)
    expected = rod * L**2 / 12 + sum(a * x**2 for a, x in pms)
    assert pytest.approx(expected, rel=1e-14) == load_mission(write(tmp_path, doc)).system_params().J
    doc["bar"]["geometry"]["rod_mass"] = rod
    assert pytest.approx(expected, rel=1e-14) == load_mission(write(tmp_path, doc)).system_params().J


def test_shipped_bar_inertia_matches_the_paper_geometry() -> None:
    # 1.48 kg bar of 2 m, two 0.6 kg plates at the tips: rod 0.28 kg.
    J = load_mission(PAPER_CONFIG).system_params().J
    assert pytest.approx(0.28 * 2.0**2 / 12 + 2 * 0.6 * 1.0**2, rel=1e-12) == J


def test_inertia_given_directly(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["bar"] = {"mass": 1.48, "length": 2.0, "inertia": 0.77}
    assert load_mission(write(tmp_path, doc)).system_params().J == 0.77


# ------------------------------------------------------------------------------ bad inputs


def _set(path: list[str | int], value: Any) -> Callable[[Doc], None]:
    def mutate(doc: Doc) -> None:
        node: Any = doc
        for seg in path[:-1]:
            node = node[seg]
        node[path[-1]] = value

    return mutate


def _delete(path: list[str | int]) -> Callable[[Doc], None]:
    def mutate(doc: Doc) -> None:
        node: Any = doc
        for seg in path[:-1]:
            node = node[seg]
        del node[path[-1]]

    return mutate


BAD_CASES: list[tuple[str, Callable[[Doc], None], str, str]] = [
    ("missing field", _delete(["vehicles", 1, "mass"]), "vehicles[1].mass", "required"),
    ("missing section", _delete(["gains"]), "gains", "required"),
    ("ill-typed", _set(["vehicles", 0, "mass"], "heavy"), "vehicles[0].mass", "number"),
    ("quoted number", _set(["bar", "length"], "2.0"), "bar.length", "number"),
    ("bool as number", _set(["vehicles", 0, "cable_length"], True), "vehicles[0].cable_length", "number"),
    ("unknown key", _set(["bar", "colour"], "red"), "bar.colour", "unknown key"),
    ("misspelt key", _set(["vehicles", 0, "cable_lenght"], 1.0), "vehicles[0].cable_lenght", "cable_length"),
    ("zero mass", _set(["vehicles", 0, "mass"], 0.0), "vehicles[0].mass", "greater than 0"),
    ("negative bar mass", _set(["bar", "mass"], -1.0), "bar.mass", "greater than 0"),
    ("zero length", _set(["bar", "length"], 0), "bar.length", "greater than 0"),
    ("negative inertia", lambda d: d.update(bar={"mass": 1.0, "length": 2.0, "inertia": -0.1}),
     "bar.inertia", "greater than 0"),
    ("zero cable", _set(["vehicles", 1, "cable_length"], 0.0), "vehicles[1].cable_length", "greater than 0"),
    ("negative cable", _set(["vehicles", 0, "cable_length"], -1.2), "vehicles[0].cable_length", "greater than 0"),
    ("d1 = d2", _set(["vehicles", 1, "d"], 1.0), "vehicles[1].d", "must differ"),
    ("same side", _set(["vehicles", 1, "d"], 0.5), "vehicles[1].d", "between the attachment points"),
    ("off the bar", _set(["vehicles", 0, "d"], 1.2), "vehicles[0].d", "off the bar"),
    ("nan", _set(["vehicles", 0, "d"], float("nan")), "vehicles[0].d", "finite"),
    ("three vehicles", lambda d: d["vehicles"].append(dict(d["vehicles"][0], id="third")),
     "vehicles", "exactly two"),
    ("duplicate id", _set(["vehicles", 1, "id"], "astec"), "vehicles[1].id", "duplicate"),
    ("bad id", _set(["vehicles", 1, "id"], "2nd"), "vehicles[1].id", "short name"),
    ("format version", _set(["format_version"], 2), "format_version", "unsupported"),
    ("m_hat word", _set(["m_hat"], "maybe"), "m_hat", "'known'"),
    ("negative m_hat", _set(["m_hat"], -1.0), "m_hat", ">= 0"),
    ("both gain kinds", lambda d: d["gains"].update(per_vehicle={}), "gains", "exactly one"),
    ("neither gain kind", _set(["gains"], {}), "gains", "exactly one"),
    ("zero k_r", _set(["gains", "base", "k_r"], 0.0), "gains.base.k_r", "greater than 0"),
    ("inertia and geometry", _set(["bar", "inertia"], 1.0), "bar", "exactly one"),
    ("backend", _set(["vehicles", 0, "link", "backend"], "ros"), "vehicles[0].link.backend", "'mavsdk'"),
    ("url for the wrong backend", _set(["vehicles", 0, "link", "url"], "udpin:0.0.0.0:14540"),
     "vehicles[0].link.url", "MAVSDK"),
    ("same system on one link", lambda d: d["vehicles"][1].update(link=dict(d["vehicles"][0]["link"])),
     "vehicles[1].link.system_id", "own system id"),
    ("weak thrust", _set(["vehicles", 1, "thrust", "max_thrust_n"], 30.0),
     "vehicles[1].thrust.max_thrust_n", "hover thrust"),
    ("thrust curve", _set(["vehicles", 1, "thrust", "curve"], 1.5), "vehicles[1].thrust.curve", "less than or equal"),
    ("tip mass off the bar", _set(["bar", "geometry", "point_masses", 0, "position"], 1.5),
     "bar.geometry.point_masses[0].position", "off the bar"),
    ("unbalanced geometry", _set(["bar", "geometry", "point_masses", 0, "mass"], 0.7),
     "bar.geometry.point_masses", "centre of mass"),
    ("rod mass mismatch", _set(["bar", "geometry", "rod_mass"], 0.5), "bar.geometry.rod_mass", "differs"),
    ("vehicles not a list", _set(["vehicles"], {"astec": 1}), "vehicles", "list"),
    ("section not a mapping", _set(["bar"], 3), "bar", "mapping"),
]


@pytest.mark.parametrize(("mutate", "path", "reason"), [c[1:] for c in BAD_CASES],
                         ids=[c[0] for c in BAD_CASES])
def test_bad_input_names_path_and_reason(
    tmp_path: Path, mutate: Callable[[Doc], None], path: str, reason: str
) -> None:
    doc = inline_mission_doc()
    mutate(doc)
    file = write(tmp_path, doc)
    issue = _only(_issues(file), path)
    assert reason.lower() in issue.reason.lower(), str(issue)
    assert issue.file == str(file)


def test_all_errors_are_collected(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][0]["mass"] = -2.0
    doc["vehicles"][1]["cable_length"] = "long"
    doc["bar"]["colour"] = "red"
    doc["gains"]["base"]["kp_x"] = "x"
    doc["plan"]["steps"][0]["goto"]["yaw_deg"] = None
    paths = {i.path for i in _issues(write(tmp_path, doc))}
    assert {"vehicles[0].mass", "vehicles[1].cable_length", "bar.colour", "gains.base.kp_x",
            "plan.steps[0].goto.yaw_deg"} <= paths


def test_relational_check_runs_despite_errors_elsewhere(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["d"] = doc["vehicles"][0]["d"]
    doc["gains"]["base"]["kd_x"] = "fast"
    paths = {i.path for i in _issues(write(tmp_path, doc))}
    assert {"vehicles[1].d", "gains.base.kd_x"} <= paths


def test_yaml_that_does_not_parse(tmp_path: Path) -> None:
    file = tmp_path / "broken.yaml"
    file.write_text("format_version: 1\nbar: {mass: 1.0, length: [2.0}\n")
    (issue,) = _issues(file)
    assert issue.file == str(file)
    assert issue.path.startswith("line 2")
    assert "not valid YAML" in issue.reason


def test_duplicate_keys_are_rejected(tmp_path: Path) -> None:
    file = tmp_path / "dup.yaml"
    file.write_text("format_version: 1\nname: a\nname: b\n")
    issue = _issues(file)[0]
    assert "duplicate key 'name'" in issue.reason
    assert issue.path == "line 3, column 1"


@pytest.mark.parametrize(("text", "reason"), [("", "empty"), ("- 1\n- 2\n", "mapping")])
def test_empty_or_non_mapping_file(tmp_path: Path, text: str, reason: str) -> None:
    file = tmp_path / "m.yaml"
    file.write_text(text)
    assert reason in _issues(file)[0].reason


def test_missing_mission_file(tmp_path: Path) -> None:
    (issue,) = _issues(tmp_path / "nope.yaml")
    assert issue.reason == "file not found"
    assert issue.file.endswith("nope.yaml")


def test_missing_referenced_config(tmp_path: Path) -> None:
    file = write(tmp_path / "missions", {"format_version": 1, "name": "x", "config": "../config/none.yaml"})
    issue = _only(_issues(file), "config")
    assert issue.file == str(file)
    assert "not found" in issue.reason
    assert str(Path("config") / "none.yaml") in issue.reason


def test_errors_in_the_referenced_config_name_that_file(tmp_path: Path) -> None:
    cfg = paper_config_doc()
    cfg["vehicles"][1]["mass"] = -3.53
    cfile = write(tmp_path / "config", cfg, "sys.yaml")
    mfile = write(tmp_path / "missions", {"format_version": 1, "name": "x", "config": "../config/sys.yaml",
                                          "plan": {"steps": [{"goto": {"position": [0, 0, 1], "yaw_deg": "north"}}]}})
    issues = _issues(mfile)
    assert _only(issues, "vehicles[1].mass").file == str(cfile)
    assert _only(issues, "plan.steps[0].goto.yaw_deg").file == str(mfile)


def test_section_both_inline_and_referenced(tmp_path: Path) -> None:
    write(tmp_path / "config", paper_config_doc(), "sys.yaml")
    mfile = write(tmp_path / "missions", {"format_version": 1, "name": "x", "config": "../config/sys.yaml",
                                          "bar": {"mass": 1.0, "length": 2.0, "inertia": 1.0}})
    issue = _only(_issues(mfile), "bar")
    assert issue.file == str(mfile)
    assert "both" in issue.reason


def test_mission_sections_are_not_allowed_in_a_config_file(tmp_path: Path) -> None:
    cfg = paper_config_doc()
    cfg["plan"] = {"steps": []}
    cfg["extra"] = 1
    cfg["format_version"] = 3
    cfile = write(tmp_path / "config", cfg, "sys.yaml")
    mfile = write(tmp_path / "missions", {"format_version": 1, "name": "x", "config": "../config/sys.yaml"})
    issues = _issues(mfile)
    assert "mission file" in _only(issues, "plan").reason
    assert "unknown key" in _only(issues, "extra").reason
    assert "unsupported" in _only(issues, "format_version").reason
    assert {i.file for i in issues} == {str(cfile)}


def test_per_vehicle_gain_ids_must_match(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    base = doc["gains"]["base"]
    doc["gains"] = {"per_vehicle": {"astec": base, "tarrot": base}}
    issues = _issues(write(tmp_path, doc))
    assert "no vehicle with id 'tarrot'" in _only(issues, "gains.per_vehicle.tarrot").reason
    assert "'tarot'" in _only(issues, "gains.per_vehicle").reason


def test_error_message_format(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["mass"] = 0
    doc["bar"]["length"] = -2
    file = write(tmp_path, doc)
    with pytest.raises(ConfigError) as exc:
        load_mission(file)
    text = str(exc.value)
    assert text.splitlines()[0] == f"invalid configuration: {len(exc.value.issues)} errors"
    assert f"{file}: vehicles[1].mass: " in text
    assert f"{file}: bar.length: " in text


def test_schema_checks_hold_without_the_loader() -> None:
    from pydantic import ValidationError

    from flightapp.config.schema import MissionConfig

    doc = inline_mission_doc()
    doc["vehicles"][0]["d"] = 1.5
    with pytest.raises(ValidationError, match="off the bar"):
        MissionConfig.model_validate(doc)
    doc = inline_mission_doc()
    assert MissionConfig.model_validate(doc).system_params() == load_mission(PAPER_CONFIG).system_params()
