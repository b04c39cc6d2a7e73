"""`flightapp check --plot`: every figure written, each with a title, units on both axes, a legend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from flightapp.config import load_mission
from flightapp.core.analysis import analyze
from flightapp.report import stability_plots as SP
from tests.config.helpers import PAPER_MISSION


@pytest.mark.timeout(120)
def test_every_figure_has_title_units_and_legend(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.pyplot as plt

    monkeypatch.setattr(SP, "GRID", 15)  # the same figures on a coarser grid
    figures: list[Any] = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", figures.append)
    mission = load_mission(PAPER_MISSION, [])
    gains = mission.gains()
    report = analyze(mission.system_params(), gains, mission.m_hat(), base=mission.base_gains())
    paths = SP.write_check_figures(tmp_path, mission, gains, report)
    assert [p.name for p in paths] == ["eigenvalues.png", "region_kpx_kr.png", "region_kpy_kr.png",
                                       "asymmetry.png", "root_locus_kp_y.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 10_000
    assert len(figures) == len(paths)
    for fig in figures:
        ax = fig.axes[0]
        assert "paper_experiment" in ax.get_title()
        assert "[" in ax.get_xlabel()
        assert "[" in ax.get_ylabel()
        assert ax.get_legend() is not None
        assert len(ax.get_legend().get_texts()) >= 2
        if len(fig.axes) > 1:  # a colour bar says what its colour means, with units
            assert "[" in fig.axes[1].get_ylabel()
    for fig in figures:
        real_close(fig)
