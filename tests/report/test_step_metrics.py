"""Settling time and overshoot after a transition (flightapp.report.step_metrics) on made traces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.config import load_mission
from flightapp.report.step_metrics import Trace, Transition, step_metrics, transitions_of
from tests.config.helpers import PAPER_MISSION


def _trace(t: np.ndarray, ex: np.ndarray, yaw: np.ndarray | None = None) -> Trace:
    p = np.zeros((t.size, 3))
    p[:, 0] = ex
    return Trace(t, p, np.zeros(t.size) if yaw is None else yaw)


def test_damped_oscillation_settling_and_overshoot() -> None:
    t = np.arange(0.0, 30.0, 0.01)
    # a move of +0.5 m in x ending at t = 3 s; afterwards the error rings down: 10 cm * e^{-t/2} cos
    tau = np.clip(t - 3.0, 0.0, None)
    ex = np.where(t < 3.0, -0.5 * (1 - t / 3.0), 0.1 * np.exp(-tau / 2.0) * np.cos(2.0 * tau))
    tr = Transition("x", 0.0, 3.0, 30.0, (1.0, 0.0, 0.0), 0.0)
    m = step_metrics(_trace(t, ex), tr)
    assert m.overshoot_m == pytest.approx(0.1, abs=1e-3)
    # last time |e| > 2 cm: the envelope 0.1 e^{-tau/2} crosses 2 cm at tau = 2 ln 5 = 3.22 s
    assert m.settling_s is not None
    assert 2.5 < m.settling_s <= 2.0 * math.log(5.0) + 0.01
    assert m.final_err_m < 1e-3
    # seen from a move the other way, the overshoot is the first negative swing: near tau = pi/2
    # (cos = -1), 10 cm e^{-pi/4} = 4.6 cm (the decay moves the peak a little earlier, higher)
    back = step_metrics(_trace(t, ex), Transition("x", 0.0, 3.0, 30.0, (-1.0, 0.0, 0.0), 0.0))
    assert back.overshoot_m == pytest.approx(0.1 * math.exp(-math.pi / 4.0), abs=2e-3)


def test_not_settled_and_turns() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    tr = Transition("x", 0.0, 0.0, 10.0, (1.0, 0.0, 0.0), 0.0)
    assert step_metrics(_trace(t, np.full(t.size, 0.05)), tr).settling_s is None
    assert step_metrics(_trace(t, np.zeros(t.size)), tr).settling_s == 0.0
    yaw = np.radians(np.where(t < 2.0, 3.0, 0.0))  # 3 deg past a positive turn for 2 s
    turn = Transition("turn", 0.0, 0.0, 10.0, (0.0, 0.0, 0.0), 1.0)
    m = step_metrics(_trace(t, np.zeros(t.size), yaw), turn)
    assert m.overshoot_deg == pytest.approx(3.0)
    assert m.settling_s == pytest.approx(2.0, abs=0.011)


def test_paper_experiment_transitions() -> None:
    trs = transitions_of(load_mission(PAPER_MISSION))
    assert [(round(x.t_start), x.duration, round(x.t_next)) for x in trs] == [
        (55, 3.0, 60), (60, 6.0, 80), (80, 5.0, 100), (100, 0.0, 110), (110, 0.0, 125)]
    assert trs[0].direction == pytest.approx((1.0, 0.0, 0.0))
    assert trs[1].turn_sign == -1.0  # 90 deg -> 0 deg
    assert trs[2].direction == pytest.approx((0.0, 1.0, 0.0))
    assert trs[3].direction == pytest.approx((0.0, 1.0, 0.0))  # the push on the Tarot, +y
