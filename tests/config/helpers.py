"""Valid documents to mutate, built from the shipped files (so the tests follow them)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
PAPER_CONFIG = ROOT / "config" / "paper_experiment.yaml"
PAPER_MISSION = ROOT / "missions" / "paper_experiment.yaml"
HOVER_MISSION = ROOT / "missions" / "hover.yaml"


def paper_config_doc() -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(PAPER_CONFIG.read_text())
    return copy.deepcopy(doc)


def inline_mission_doc() -> dict[str, Any]:
    """The paper's system inline, plus a name and a two-step plan."""
    doc = paper_config_doc()
    doc["name"] = "inline"
    doc["plan"] = {"steps": [{"goto": {"position": [0.0, 0.0, 1.0], "yaw_deg": 0.0, "duration": 5.0}},
                             "land"]}
    return doc


def write(tmp: Path, doc: Any, name: str = "mission.yaml") -> Path:
    path = tmp / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
