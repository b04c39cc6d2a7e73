"""Thrust calibration from a SITL hover whose airframes are not what the config says."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.field.calibrate import calibrate, write_back
from tests.sitl.flights import MISSIONS, ROOT, fly_sitl

pytestmark = pytest.mark.sitl
SCALE = (0.9, 1.1)  # the simulated airframes: 10% weaker / stronger than configured


@pytest.fixture(scope="module")
def hover_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("cal")
    s = fly_sitl(
        "hover.yaml",
        tmp,
        ["vehicles[0].link.backend=pymavlink", f"sim={{thrust_scale: [{SCALE[0]}, {SCALE[1]}]}}"],
    )
    assert s.completed, s.abort_reason
    assert s.log is not None
    return Path(s.log)


def test_calibration_recovers_the_true_max_thrust(hover_log: Path) -> None:
    m = load_mission(MISSIONS / "hover.yaml")
    tms = m.thrust_models()
    cals = calibrate(m.system_params(), m.vehicle_ids, hover_log, (tms[0].curve, tms[1].curve))
    for cal, tm, k in zip(cals, tms, SCALE, strict=True):
        assert cal.max_thrust_n == pytest.approx(k * tm.max_thrust, rel=0.03), cal
        assert cal.points
        assert cal.hover_throttle_loaded is not None


def test_write_back_rewrites_only_the_thrust_lines(hover_log: Path, tmp_path: Path) -> None:
    cfg_dir = tmp_path / "config"
    cfg_dir.mkdir()
    cfg = cfg_dir / "paper_experiment.yaml"
    shutil.copy(ROOT / "config" / "paper_experiment.yaml", cfg)
    mis = tmp_path / "missions"
    mis.mkdir()
    shutil.copy(MISSIONS / "hover.yaml", mis / "hover.yaml")
    before = cfg.read_text().splitlines()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "calibrate",
            str(hover_log),
            str(mis / "hover.yaml"),
            "--write",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    after = cfg.read_text().splitlines()
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(changed) == 2  # the two thrust lines and nothing else (comments kept)
    assert all("thrust:" in b and "calibrated by flightapp calibrate" in b for _, b in changed)
    m = load_mission(mis / "hover.yaml")
    tms = m.thrust_models()
    assert tms[0].max_thrust == pytest.approx(0.9 * 58.0, rel=0.03)


def test_write_back_refuses_a_config_it_cannot_edit_safely(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("vehicles:\n  - id: astec\n    thrust:\n      max_thrust_n: 58.0\n")
    from flightapp.field.calibrate import ThrustCalibration

    cal = ThrustCalibration("astec", 50.0, 0.0, None, 0.0, (), False)
    with pytest.raises(ValueError, match="no one-line"):
        write_back(cfg, (cal,))
    assert "58.0" in cfg.read_text()
