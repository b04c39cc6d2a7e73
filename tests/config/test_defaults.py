"""An omitted section is its documented defaults: docs/config.md's tables, the models' defaults, and
what a mission without the section loads as, are one and the same."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import BaseModel

from flightapp.config import ConfigError, load_mission
from flightapp.config.schema import MocapConfig, SafetyConfig, SimConfig, default_mocap
from tests.config.helpers import HOVER_MISSION, PAPER_MISSION, ROOT, write

DOC = ROOT / "docs" / "config.md"
MODELS: dict[str, type[BaseModel]] = {"safety": SafetyConfig, "sim": SimConfig, "mocap": MocapConfig}

# Fields whose documented default is worked out elsewhere (from the system, or per mocap system by
# the adapters), with the model's own default.
DERIVED: dict[tuple[str, str], Any] = {
    ("safety", "tension_min_n"): None,  # from the static tensions: tests/config/test_limits.py
    ("safety", "tension_max_n"): None,
    ("sim", "bar_mass_kg"): None,  # bar.mass
    ("mocap", "port"): 5005,  # per system (the adapters), 5005 for sim
    ("mocap", "transport"): None,
    ("mocap", "server_port"): None,
    ("mocap", "multicast_group"): None,
    ("mocap", "natnet_version"): None,
    ("mocap", "axes"): None,
    ("mocap", "unit"): None,
}


def doc_defaults(section: str) -> dict[str, str | None]:
    """field -> the default cell of the `### `section`` table in docs/config.md, as the YAML text
    of the default (None where it says none, "required" where required, else the cell)."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index(f"### `{section}`")
    end = min(i for i in (text.find("\n### ", start + 1), text.find("\n## ", start + 1)) if i > 0)
    out: dict[str, str | None] = {}
    for line in text[start:end].splitlines():
        if not line.startswith("| `"):
            continue
        names_cell, default_cell = (c.strip() for c in line.strip("|").split("|")[:2])
        names = re.findall(r"`([a-z_]+)`", names_cell)
        literals = re.findall(r"`([^`]*)`", default_cell)
        for k, name in enumerate(names):
            if default_cell.startswith("none"):
                out[name] = None
            elif default_cell.startswith("required"):
                out[name] = "required"
            elif default_cell.startswith("`") and len(literals) in (1, len(names)):
                out[name] = literals[k] if len(literals) == len(names) else literals[0]
            else:
                out[name] = default_cell
    return out


@pytest.mark.parametrize("section", sorted(MODELS))
def test_every_field_of_the_section_is_documented(section: str) -> None:
    assert set(doc_defaults(section)) == set(MODELS[section].model_fields)


@pytest.mark.parametrize("section", sorted(MODELS))
def test_the_documented_defaults_are_the_models(section: str) -> None:
    fields = MODELS[section].model_fields
    for name, cell in doc_defaults(section).items():
        info = fields[name]
        if (section, name) in DERIVED:
            assert info.get_default(call_default_factory=True) == DERIVED[section, name], name
            continue
        if cell == "required":
            assert info.is_required(), name
            continue
        default = info.get_default(call_default_factory=True)
        if isinstance(default, tuple):
            default = list(default)  # YAML writes a tuple as a list
        assert cell is None or yaml.safe_load(cell) == default, (name, cell, default)
        assert cell is not None or default is None, name


def _without(path: Path, tmp: Path, *sections: str, null: bool = False) -> Path:
    doc = yaml.safe_load(path.read_text())
    for s in sections:
        if null:
            doc[s] = None
        else:
            doc.pop(s, None)
    doc["config"] = str(path.parent / doc["config"])  # relative to the original mission file
    return write(tmp, doc)


@pytest.mark.parametrize("null", [False, True], ids=["omitted", "null"])
def test_an_omitted_section_is_its_defaults(tmp_path: Path, null: bool) -> None:
    m = load_mission(_without(PAPER_MISSION, tmp_path, "safety", "mocap", "sim", null=null))
    assert m.config.safety == SafetyConfig()
    assert m.config.sim == SimConfig()
    assert m.config.mocap == default_mocap() == MocapConfig(system="sim")
    # the adapters pick the port per system unless it was given: the default mocap did not give it
    assert "port" not in m.config.mocap.model_fields_set
    assert (m.config.mocap.port, m.config.mocap.rate_hz, m.config.mocap.bar_body) == (5005, 100.0, "bar")
    # and a given section keeps what it says
    given = load_mission(PAPER_MISSION).config
    assert given.safety.max_tilt_deg == 30.0
    assert given.mocap.system == "qualisys"
    assert len(given.sim.disturbances) == 2


def test_set_into_an_omitted_section_works_as_before(tmp_path: Path) -> None:
    path = _without(HOVER_MISSION, tmp_path, "safety")
    m = load_mission(path, ["safety.max_tilt_deg=40.0", "sim.seed=3"])
    assert m.config.safety == SafetyConfig(max_tilt_deg=40.0)
    assert m.config.sim == SimConfig(seed=3)
    assert load_mission(PAPER_MISSION, ["safety=null"]).config.safety == SafetyConfig()
    # a mocap section started by --set still needs its system, as when the section was optional
    with pytest.raises(ConfigError) as exc:
        load_mission(path, ["mocap.rate_hz=50.0"])
    assert [(i.file, i.path, i.reason) for i in exc.value.issues] == [
        (str(path), "mocap.system", "required field is missing")
    ]


@pytest.mark.parametrize(("section", "key"), [("safety", "max_speed"), ("sim", "duration")])
def test_the_removed_dead_fields_are_unknown_keys(tmp_path: Path, section: str, key: str) -> None:
    """Nothing read safety.max_speed or sim.duration: a mission that sets one is told, not ignored."""
    with pytest.raises(ConfigError) as exc:
        load_mission(HOVER_MISSION, [f"{section}.{key}=2.0"])
    (issue,) = exc.value.issues
    assert (issue.file, issue.path) == ("--set", f"{section}.{key}")
    assert f"no field {key!r}" in issue.reason
