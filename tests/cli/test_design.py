"""`flightapp design`: exit codes 0/1/2, the JSON before/after, --write keeping the comments, and the
written gains certified by `flightapp check`."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from flightapp.cli import main
from tests.config.helpers import ROOT

# a short search, the overshoot limits lifted (tests/core/test_design.py checks them): 3 generations
QUICK = ["--maxiter", "3", "--popsize", "5", "--local-maxfev", "60", "--max-overshoot", "1.0",
         "--max-overshoot-deg", "90"]


def _copy(tmp_path: Path) -> Path:
    for d in ("config", "missions"):
        shutil.copytree(ROOT / d, tmp_path / d)
    return tmp_path / "missions" / "paper_experiment.yaml"


def _json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    rc = main(["design", *args, "--json", *QUICK])
    return rc, json.loads(capsys.readouterr().out)


@pytest.mark.timeout(300)
def test_design_write_then_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = _copy(tmp_path)
    cfg = tmp_path / "config" / "paper_experiment.yaml"
    before = cfg.read_text().splitlines()
    rc, obj = _json(capsys, str(mission), "--min-damping", "0.1", "--write")
    assert rc == 0
    assert obj["ok"] is True
    assert obj["written"] == str(cfg)
    assert obj["after"]["margin"] < obj["before"]["margin"] < 0
    assert obj["after"]["feasible"] is True
    assert obj["plan_moves"] == 3  # the paper's x move, turn and y move
    assert set(obj["after"]["gains"]) == {"astec", "tarot"}
    assert obj["after"]["thresholds_numeric"]["kp_y_min"] > 0
    after = cfg.read_text().splitlines()
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(after) == len(before)
    assert len(changed) == 10  # the ten base gains and nothing else: every comment kept
    assert all("# flightapp design" in b for _, b in changed)
    # what was written is what was evaluated: check certifies the same margin
    rc = main(["check", str(mission), "--json"])
    chk = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert chk["margin"] == pytest.approx(obj["after"]["margin"], abs=1e-9)
    assert chk["base_gains"] == pytest.approx(obj["after"]["base_gains"])


@pytest.mark.timeout(300)
def test_bounds_from_the_config_are_kept(capsys: pytest.CaptureFixture[str]) -> None:
    rc, obj = _json(capsys, str(ROOT / "missions" / "paper_experiment.yaml"), "--min-damping", "0.1",
                    "--set", "gains.bounds={kp_x: [1.0, 1.5], kp_z: [3.0, 3.0], k_r: [4.0, 6.0]}")
    assert rc == 0
    b = obj["after"]["base_gains"]
    assert 1.0 <= b["kp_x"] <= 1.5
    assert b["kp_z"] == 3.0
    assert 4.0 <= b["k_r"] <= 6.0
    assert obj["bounds"]["kp_x"] == [1.0, 1.5]


@pytest.mark.timeout(300)
def test_infeasible_floor_exits_1_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = _copy(tmp_path)
    cfg = tmp_path / "config" / "paper_experiment.yaml"
    text = cfg.read_text()
    rc = main(["design", str(mission), "--min-damping", "0.9", "--write", *QUICK])
    out = capsys.readouterr().out
    assert rc == 1
    assert "NO FEASIBLE DESIGN" in out
    assert "not written" in out
    assert cfg.read_text() == text


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--min-damping", "1.5"], "--min-damping"),
        (["--max-thrust-fraction", "0"], "--max-thrust-fraction"),
        (["--popsize", "2"], "--popsize"),
        (["--set", "gains.bounds={kq: [0, 1]}"], "gains.bounds.kq"),
        (["--set", "gains.bounds={kp_x: [2, 1]}"], "lo must not exceed hi"),
    ],
)
def test_bad_input_exits_2(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    rc = main(["design", str(ROOT / "missions" / "paper_experiment.yaml"), *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    assert "Traceback" not in err


def test_write_refuses_per_vehicle_gains(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = _copy(tmp_path)
    g = {"k_r": 5.0, "kp_x": 2.0, "kd_x": 3.0, "kp_y": 2.0, "kd_y": 3.0, "kp_psi": 0.5, "kd_psi": 0.0,
         "kp_z": 3.0, "kd_z": 3.0, "ki_z": 1.0}
    per = json.dumps({"astec": g, "tarot": g})
    rc = main(["design", str(mission), "--write", "--set", "gains.base=null", "--set", f"gains.per_vehicle={per}"])
    assert rc == 2
    assert "gains.per_vehicle" in capsys.readouterr().err
