"""The campaign file is validated like a mission: every problem names the file, field and reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.campaign.spec import load_campaign
from flightapp.cli import main
from flightapp.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
GOOD = """\
format_version: 1
name: c
mission: MISSION
samples: 3
seed: 1
vary:
  bar.mass: {uniform: [1.4, 1.6]}
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(text.replace("MISSION", str(ROOT / "missions" / "hover.yaml")))
    return p


def issues(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as e:
        load_campaign(path)
    return [str(i) for i in e.value.issues]


def test_the_shipped_study_and_the_tests_campaign_are_valid() -> None:
    c = load_campaign(ROOT / "campaigns" / "paper_robustness.yaml")
    assert c.spec.samples == 200
    assert c.mission_path == ROOT / "missions" / "paper_experiment.yaml"
    load_campaign(ROOT / "tests" / "campaign" / "hover_small.yaml")


@pytest.mark.parametrize(
    ("edit", "field", "reason"),
    [
        (("uniform: [1.4, 1.6]", "uniform: [1.6, 1.4]"), "vary.bar.mass", "low 1.6 > high 1.4"),
        (("uniform: [1.4, 1.6]", "uniform: [1.4, 1.6], extra: 1"), "vary.bar.mass", ""),
        (("bar.mass", "bar.mas"), "vary.bar.mas", "did you mean 'mass'"),
        (("bar.mass", "bar..mass"), "vary.bar..mass", "malformed path"),
        (("uniform: [1.4, 1.6]", "uniform: [-1.0, -0.5]"), "vary.bar.mass", "sample 0"),
        (("samples: 3", "samples: 0"), "samples", "greater than or equal to 1"),
        (("seed: 1", "seed: -1"), "seed", "greater than or equal to 0"),
        (("format_version: 1", "format_version: 2"), "format_version", ""),
        (
            (
                "samples: 3\n",
                "samples: 3\nfaults: [{kind: [cable_break], target: [bar], at: {uniform: [1, 2]}}]\n",
            ),
            "faults[0]",
            "kind cable_break with target 'bar'",
        ),
        (
            (
                "samples: 3\n",
                "samples: 3\nfaults: [{kind: [explode], target: [bar], at: {uniform: [1, 2]}}]\n",
            ),
            "faults[0].kind[0]",
            "",
        ),
    ],
)
def test_errors_name_file_field_reason(
    tmp_path: Path, edit: tuple[str, str], field: str, reason: str
) -> None:
    text = GOOD.replace(*edit)
    assert text != GOOD
    found = issues(write(tmp_path, text))
    hit = [i for i in found if i.startswith(f"{tmp_path / 'c.yaml'}: {field}")]
    assert hit, found
    assert any(reason in i for i in hit), found


def test_missing_mission_and_fields(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("format_version: 1\nname: c\nmission: nowhere.yaml\nsamples: 2\nseed: 0\n")
    assert any("mission: no such file" in i for i in issues(p))
    p.write_text("format_version: 1\nname: c\n")
    found = issues(p)
    assert any(i.endswith("samples: required field is missing") for i in found), found
    assert any(i.endswith("seed: required field is missing") for i in found), found


def test_cli_exits_2_with_the_reason_and_no_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = write(tmp_path, GOOD.replace("bar.mass", "bar.mas"))
    assert main(["campaign", str(p), "-o", str(tmp_path / "r.csv")]) == 2
    err = capsys.readouterr().err
    assert "vary.bar.mas" in err
    assert "Traceback" not in err
    assert not (tmp_path / "r.csv").exists()
    assert main(["campaign", str(write(tmp_path, GOOD)), "-o", str(tmp_path / "r.txt")]) == 2
    assert "must end in .parquet or .csv" in capsys.readouterr().err


def test_cli_refuses_bad_numbers_and_another_campaigns_results(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from flightapp.campaign.results import write_rows

    p = str(write(tmp_path, GOOD))
    assert main(["campaign", p, "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err
    assert main(["campaign", p, "--samples", "-1"]) == 2
    assert main(["campaign", p, "extra"]) == 2
    other = tmp_path / "other.csv"
    write_rows(other, [{"sample_id": 0, "campaign_digest": "0123456789abcdef"}])
    assert main(["campaign", p, "-o", str(other)]) == 2
    err = capsys.readouterr().err
    assert f"{other}: campaign_digest: made by another campaign" in err
    assert len(other.read_text().splitlines()) == 2  # untouched
