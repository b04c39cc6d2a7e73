"""`flightapp check --robust`: exit codes 0/1/2, the `robust` JSON object, clear syntax errors."""

from __future__ import annotations

import json
from typing import Any

import pytest

from flightapp.cli import main
from tests.config.helpers import PAPER_MISSION


def _json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    rc = main(["check", str(PAPER_MISSION), "--json", "--robust-samples", "400", *args])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_small_box_is_certified(capsys: pytest.CaptureFixture[str]) -> None:
    rc, obj = _json(capsys, "--robust", "mass=10%", "cable=0.05", "m_hat=0..m")
    assert rc == 0
    r = obj["robust"]
    assert r["certified"] is True
    assert r["samples"] == 400
    assert r["vertices"] == 2**5
    assert set(r["worst_point"]) == {"mass.astec", "mass.tarot", "cable.astec", "cable.tarot", "m_hat"}
    assert r["driving_parameter"] in r["worst_point"]
    assert obj["margin"] < r["worst_margin"] < 0
    assert r["nominal_margin"] == pytest.approx(obj["margin"], abs=1e-10)


def test_box_across_a_threshold_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    rc, obj = _json(capsys, "--set", "gains.base.kp_y=0.06", "--robust", "cable=20%", "mass=20%")
    assert rc == 1
    assert obj["stable"] is False
    assert obj["margin"] < 0  # the nominal system is stable: the box is what fails
    assert obj["robust"]["certified"] is False
    assert "robustness" in obj["failures"][0]


def test_required_margin_applies_to_the_box(capsys: pytest.CaptureFixture[str]) -> None:
    _, obj = _json(capsys, "--robust", "mass=10%")
    worst, nominal = obj["robust"]["worst_margin"], obj["margin"]
    rate = -0.5 * (worst + nominal)  # the nominal system meets it, the box's worst case does not
    assert -nominal > rate > -worst
    rc, strict = _json(capsys, "--required-margin", str(rate), "--robust", "mass=10%")
    assert rc == 1
    assert strict["robust"]["certified"] is False


def test_text_report(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", str(PAPER_MISSION), "--robust-samples", "200", "--robust", "bar_mass=20%", "bar_J=20%"])
    out = capsys.readouterr().out
    assert rc == 0
    for word in ("Robustness over the box", "bar_mass", "bar_J", "driven by", "ROBUST"):
        assert word in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--robust", "weight=10%"], "unknown parameter 'weight'"),
        (["--robust", "mass=lots"], "is not P%"),
        (["--robust", "mass"], "expected NAME=SPEC"),
        (["--robust", "cable=5"], "must stay > 0"),
        (["--robust-samples", "-3", "--robust", "mass=1%"], "--robust-samples"),
    ],
)
def test_bad_robust_syntax_exits_2(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    rc = main(["check", str(PAPER_MISSION), "--json", *args])
    out = capsys.readouterr()
    assert rc == 2
    assert out.out == ""
    assert needle in out.err
    assert "Traceback" not in out.err


def test_robust_without_terms_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(PAPER_MISSION), "--robust"]) == 2
    assert "--robust" in capsys.readouterr().err
