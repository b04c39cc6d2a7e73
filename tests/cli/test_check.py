"""`flightapp check`: exit codes, the JSON interface (docs/check-json.md) checked against the core,
the text report, clean errors, lazy imports."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from flightapp.cli import main
from flightapp.core.analysis import analyze
from flightapp.core.gains import design_gains
from flightapp.core.params import BaseGains
from flightapp.core.thresholds import numeric_thresholds
from tests.config.helpers import PAPER_CONFIG, PAPER_MISSION, ROOT, inline_mission_doc, write
from tests.conftest import paper_system

GAIN_KEYS = {"k_r", "kp_x", "kd_x", "kp_y", "kd_y", "kp_psi", "kd_psi", "kp_z", "kd_z", "ki_z"}
BLOCK_KEYS = {"x", "delta", "y", "psi", "z", "theta"}


def _cmd() -> list[str]:
    script = Path(sys.executable).parent / "flightapp"
    return [str(script)] if script.exists() else [sys.executable, "-m", "flightapp.cli"]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*_cmd(), *args], capture_output=True, text=True, cwd=ROOT, timeout=60,
                          check=False)


def check_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    rc = main(["check", str(PAPER_MISSION), "--json", *args])
    out = capsys.readouterr().out
    obj: dict[str, Any] = json.loads(out)
    return rc, obj


@pytest.fixture(scope="module")
def nominal() -> subprocess.CompletedProcess[str]:
    return run("check", "missions/paper_experiment.yaml", "--json")


def _is_pair_list(x: Any, n: int | None = None) -> bool:
    return (isinstance(x, list) and (n is None or len(x) == n)
            and all(isinstance(p, list) and len(p) == 2 and all(isinstance(v, float) for v in p) for p in x))


def test_subprocess_json_shape(nominal: subprocess.CompletedProcess[str]) -> None:
    assert nominal.returncode == 0, nominal.stderr
    assert nominal.stderr == ""
    obj = json.loads(nominal.stdout)  # exactly one JSON document on stdout
    assert isinstance(obj, dict)
    assert {"stable", "eigenvalues", "blocks", "gains", "thresholds", "asymmetry", "xi_star", "params"} <= set(obj)
    assert obj["stable"] is True
    assert _is_pair_list(obj["eigenvalues"], 24)
    assert set(obj["blocks"]) == BLOCK_KEYS
    assert all(v is None or _is_pair_list(v) for v in obj["blocks"].values())
    assert list(obj["gains"]) == ["astec", "tarot"]  # vehicle 1 first
    assert all(set(g) == GAIN_KEYS for g in obj["gains"].values())
    # version 1 keys stay; keys are only added (docs/check-json.md)
    assert {"kp_x_min", "kp_y_min", "ki_z_max", "kr_min"} <= set(obj["thresholds"])
    assert {"kd_x_min", "kd_y_min", "kd_z_min"} <= set(obj["thresholds"])
    assert set(obj["thresholds_numeric"]) == {"kp_x_min", "kp_y_min", "ki_z_max", "kr_min", "kd_x_min",
                                              "kd_y_min", "kd_z_min", "kd_psi_min"}
    assert obj["asymmetry"] in ("good", "bad", "symmetric")
    assert len(obj["xi_star"]) == 2
    assert all(isinstance(v, float) for v in obj["xi_star"])
    assert set(obj["params"]) == {"g", "m", "J", "m_hat", "vehicles"}
    assert list(obj["params"]["vehicles"]) == ["astec", "tarot"]
    assert all(set(v) == {"mass", "cable_length", "d"} for v in obj["params"]["vehicles"].values())


def test_json_agrees_with_the_core(nominal: subprocess.CompletedProcess[str]) -> None:
    obj = json.loads(nominal.stdout)
    params = paper_system()  # section VII, built independently of the config files
    base = BaseGains(**yaml.safe_load(PAPER_CONFIG.read_text())["gains"]["base"])
    gains = design_gains(params, base)
    report = analyze(params, gains, params.m, base=base)

    p = obj["params"]
    assert (p["g"], p["m"], p["J"], p["m_hat"]) == pytest.approx((params.g, params.m, params.J, params.m))
    for vid, vp in zip(("astec", "tarot"), params.vehicles, strict=True):
        assert p["vehicles"][vid] == pytest.approx({"mass": vp.mass, "cable_length": vp.cable_length, "d": vp.d})
    for vid, g in zip(("astec", "tarot"), gains, strict=True):
        assert obj["gains"][vid] == pytest.approx(g.as_dict(), rel=1e-12)
    assert obj["stable"] == report.stable
    assert obj["margin"] == pytest.approx(report.margin, abs=1e-9)

    def key(e: complex) -> tuple[float, float]:
        return (round(e.real, 7), round(e.imag, 7))

    got = sorted((complex(a, b) for a, b in obj["eigenvalues"]), key=key)
    assert got == pytest.approx(sorted(report.eigenvalues, key=key), abs=1e-8)
    for name in BLOCK_KEYS:
        ref = getattr(report.blocks, name)
        if ref is None:
            assert obj["blocks"][name] is None
        else:
            assert sorted((complex(a, b) for a, b in obj["blocks"][name]), key=key) == pytest.approx(
                sorted(ref, key=key), abs=1e-8)
    for name in ("kp_x_min", "kp_y_min", "ki_z_max", "kr_min", "kd_x_min", "kd_y_min", "kd_z_min"):
        ref = getattr(report.thresholds, name)
        assert obj["thresholds"][name] == (None if ref is None else pytest.approx(ref, rel=1e-12))
    numeric = numeric_thresholds(params, base, params.m)
    for name, ref in numeric.as_pairs():
        assert obj["thresholds_numeric"][name] == (None if ref is None else pytest.approx(ref, rel=1e-9))
    # kp_y_min has no closed form here (kp_psi != k_r kd_psi) but always a numeric value
    assert obj["thresholds"]["kp_y_min"] is None
    assert obj["thresholds_numeric"]["kp_y_min"] > 0
    assert obj["asymmetry"] == report.asymmetry
    assert obj["xi_star"] == pytest.approx(list(report.xi_star), abs=1e-12)
    assert [c["name"] for c in obj["conditions"]] == [c.name for c in report.conditions]


def test_text_report(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", str(PAPER_MISSION)])
    out = capsys.readouterr()
    assert rc == 0
    assert out.err == ""
    text = out.out
    mission_json = json.loads(run("check", str(PAPER_MISSION), "--json").stdout)
    for word in ("astec", "tarot", "longitudinal", "lateral", "vertical", "asymmetry", "STABLE"):
        assert word in text
    assert "NOT STABLE" not in text
    for cond in mission_json["conditions"]:
        assert cond["name"] in text
    for name in mission_json["thresholds_numeric"]:
        assert name in text  # the closed form vs numeric table
    assert f"asymmetry: {mission_json['asymmetry']}" in text


def test_text_report_says_what_its_dashes_and_odd_values_mean(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["check", str(PAPER_MISSION)]) == 0
    text = " ".join(capsys.readouterr().out.split())  # rich wraps at the terminal's width
    verdict = re.search(r"asymmetry: (\w+) (.*?)\)", text)
    assert verdict is not None
    assert verdict.group(1) == "bad"
    assert "bad" not in verdict.group(2)  # the verdict's word once ("bad - bad asymmetry")
    # kp_y_min has no closed form with these gains: the dash is explained, with A_y's own bound
    assert "kp_y_min = -," in text
    y_limit = json.loads(run("check", str(PAPER_MISSION), "--json").stdout)["conditions"]
    y_kp = next(c for c in y_limit if c["name"] == "y.kp")
    assert "-: no closed form for these gains; kp_y_min: A_psi is a general C5" in text
    assert f"kp_y > {y_kp['limit']:.4g} (row y.kp)" in text
    # psi.routh's value is not a gain: its legend
    assert "psi.routh: the value is the smallest leading Hurwitz minor" in text


def test_unstable_integral_gain_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    rc, nominal = check_json(capsys)
    assert rc == 0
    ki_max = nominal["thresholds"]["ki_z_max"]
    rc, obj = check_json(capsys, "--set", f"gains.base.ki_z={2 * ki_max}")
    assert rc == 1
    assert obj["stable"] is False
    assert obj["margin"] >= 0
    assert not all(c["satisfied"] for c in obj["conditions"] if c["name"] in ("z.ki", "theta.ki"))


@pytest.mark.parametrize("override", ["gains.base.kp_z=-1.0", "gains.base.k_r=0.05"])
def test_negative_or_tiny_gain_exits_1(capsys: pytest.CaptureFixture[str], override: str) -> None:
    rc, obj = check_json(capsys, "--set", override)
    assert rc == 1
    assert obj["stable"] is False
    assert max(a for a, _ in obj["eigenvalues"]) == obj["margin"] >= 0


def test_text_report_not_stable(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", str(PAPER_MISSION), "--set", "gains.base.kp_z=-1.0"])
    assert rc == 1
    assert "NOT STABLE" in capsys.readouterr().out


def test_required_margin(capsys: pytest.CaptureFixture[str]) -> None:
    _, obj = check_json(capsys)
    slowest = -obj["margin"]
    assert check_json(capsys, "--required-margin", str(0.5 * slowest))[0] == 0
    rc, strict = check_json(capsys, "--required-margin", str(2.0 * slowest))
    assert rc == 1
    assert strict["stable"] is False
    assert strict["required_margin"] == 2.0 * slowest
    assert main(["check", str(PAPER_MISSION), "--required-margin", "-1"]) == 2
    assert "--required-margin" in capsys.readouterr().err


def test_bad_override_exits_2_cleanly(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", str(PAPER_MISSION), "--json", "--set", "bar.mas=2"])
    out = capsys.readouterr()
    assert rc == 2
    assert out.out == ""
    assert "bar.mas" in out.err
    assert "did you mean 'mass'" in out.err


def test_bad_mission_exits_2_without_traceback(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["mass"] = -1
    doc["vehicles"][0]["d"] = 3.0
    file = write(tmp_path, doc)
    proc = run("check", str(file))
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert f"{file}: vehicles[1].mass: must be greater than 0" in proc.stderr
    assert "2 errors" in proc.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["check", "no/such/mission.yaml"], "file not found"),
        (["check"], "MISSION.yaml"),
        ([], "COMMAND"),
        (["launch"], "invalid choice"),
    ],
)
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err


def test_unparseable_yaml_exits_2(tmp_path: Path) -> None:
    file = tmp_path / "m.yaml"
    file.write_text("format_version: 1\nname: [unclosed\n")
    proc = run("check", str(file), "--json")
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert f"{file}: line" in proc.stderr
    assert "not valid YAML" in proc.stderr


def test_check_imports_no_heavy_modules() -> None:
    heavy = ["scipy", "textual", "mavsdk", "pymavlink", "matplotlib", "sympy", "mcap"]
    code = (
        "import sys\n"
        "import flightapp.cli\n"
        "at_import = sorted(m for m in ('numpy', 'pydantic', 'rich', 'yaml') if m in sys.modules)\n"
        "from flightapp.cli import main\n"
        f"rc = main(['check', {str(PAPER_MISSION)!r}, '--json'])\n"
        f"print(rc, at_import, sorted(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert proc.stderr.strip() == "0 [] []"


def test_integral_saturation_too_small_for_the_mass_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc, unknown = check_json(capsys, "--set", "m_hat=unknown")
    assert rc == 0
    worst = max(abs(x) for x in unknown["xi_star"])  # unsaturated xi* of eq. 15
    assert worst > 0
    rc, obj = check_json(capsys, "--set", "m_hat=unknown", "--set", f"saturations.i_z={0.5 * worst}")
    assert rc == 1
    assert obj["stable"] is False
    assert "saturations.i_z" in obj["failures"][0]
    rc, obj = check_json(capsys, "--set", "m_hat=unknown", "--set", f"saturations.i_z={2.0 * worst}")
    assert rc == 0
    assert obj["failures"] == []
