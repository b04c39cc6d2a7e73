"""`flightapp check --plot DIR`: the figures are written, the verdict's exit code kept; a directory
that cannot be made exits 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flightapp.cli import main
from flightapp.report import stability_plots as SP
from tests.config.helpers import PAPER_MISSION


@pytest.mark.timeout(120)
def test_plot_writes_the_figures_and_keeps_the_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(SP, "GRID", 12)
    out = tmp_path / "figs"
    rc = main(["check", str(PAPER_MISSION), "--json", "--plot", str(out)])
    cap = capsys.readouterr()
    assert rc == 0
    assert json.loads(cap.out)["stable"] is True  # stdout is still exactly the JSON object
    names = sorted(p.name for p in out.iterdir())
    assert names == ["asymmetry.png", "eigenvalues.png", "region_kpx_kr.png", "region_kpy_kr.png",
                     "root_locus_kp_y.png"]
    assert "wrote" in cap.err


@pytest.mark.timeout(120)
def test_plot_of_an_unstable_mission_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(SP, "GRID", 8)
    rc = main(["check", str(PAPER_MISSION), "--set", "gains.base.kp_z=-1.0", "--plot", str(tmp_path)])
    assert rc == 1
    assert "NOT STABLE" in capsys.readouterr().out
    assert (tmp_path / "eigenvalues.png").is_file()


def test_plot_into_a_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = main(["check", str(PAPER_MISSION), "--plot", str(blocker / "sub")])
    assert rc == 2
    out = capsys.readouterr()
    assert "--plot" in out.err
    assert out.out == ""  # refused before the report
