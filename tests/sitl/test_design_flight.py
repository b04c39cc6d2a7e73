"""Designed gains (`flightapp design`) fly the paper experiment in lockstep SITL and settle at least
as well as the shipped gains: settling time and overshoot after each transition (docs/design.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.config.schema import GAIN_NAMES
from flightapp.core.design import evaluate
from flightapp.report.design import design_problem
from flightapp.report.step_metrics import StepMetrics, read_trace, step_metrics, transitions_of
from tests.sitl.flights import MISSIONS, fly_sitl

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]
# `flightapp design missions/paper_experiment.yaml --json` (defaults, seed 0): after.base_gains
DESIGNED = {"k_r": 5.0, "kp_x": 2.864, "kd_x": 3.535, "kp_y": 2.389, "kd_y": 3.117, "kp_psi": 0.3138,
            "kd_psi": 0.00217, "kp_z": 2.839, "kd_z": 3.354, "ki_z": 0.9014}
DESIGNED_SET = [f"gains.base.{n}={DESIGNED[n]!r}" for n in GAIN_NAMES]
# The paper's transitions (x move, 90 deg turn, y move) closer together, and no pushes: the same
# moves in 60 s of plan instead of 125 s
SHORT = ["plan.steps[1].goto.at=15.0", "plan.steps[2].goto.at=25.0", "plan.steps[3].goto.at=40.0",
         "plan.steps[4].hold.duration=14.0", "sim.disturbances=[]"]


def test_the_designed_gains_are_what_design_reports() -> None:
    """The constant above is the design's output: feasible, margin -0.507 1/s (docs/design.md)."""
    m = load_mission(MISSIONS / "paper_experiment.yaml", DESIGNED_SET)
    prob = design_problem(m, 0.1, 1.0, 0, 40, 12, 0.001, 0.05)
    ev = evaluate(prob, [m.base_gains()])[0]  # type: ignore[list-item]
    assert ev.feasible
    assert ev.margin == pytest.approx(-0.507, abs=1e-3)


def _fly(tmp_path: Path, extra: list[str]) -> list[StepMetrics]:
    over = [*BOTH_PYMAVLINK, *SHORT, *extra]
    s = fly_sitl("paper_experiment.yaml", tmp_path, over)
    assert s.completed, s.abort_reason
    assert s.log is not None
    trace = read_trace(Path(s.log))
    return [step_metrics(trace, tr) for tr in transitions_of(load_mission(MISSIONS / "paper_experiment.yaml", over))]


@pytest.mark.sitl
@pytest.mark.timeout(600)
def test_designed_gains_settle_at_least_as_well_as_the_shipped(tmp_path: Path) -> None:
    shipped = _fly(tmp_path / "shipped", [])
    designed = _fly(tmp_path / "designed", DESIGNED_SET)
    assert [m.label for m in shipped] == [m.label for m in designed]
    assert len(shipped) == 3
    for a, b in zip(shipped, designed, strict=True):
        assert b.settling_s is not None, f"{b.label}: designed gains did not settle"
        assert a.settling_s is None or b.settling_s <= a.settling_s, (a, b)
        assert b.overshoot_m <= a.overshoot_m + 0.001, (a, b)  # 1 mm: the flight's noise
        assert b.overshoot_deg <= a.overshoot_deg + 0.05, (a, b)
