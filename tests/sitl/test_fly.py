"""Acceptance of `flightapp fly` in SITL (issue: flight-execution application): whole missions flown
through real UDP sockets and real MAVLink against the mock autopilots, the paper's physics and the
mocap emitter. pymavlink-only runs use lockstep time (as fast as the host allows, deterministic);
runs with the MAVSDK backend need real time."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightapp.config import load_mission
from flightapp.core.control import xi_star
from flightapp.report.step_metrics import read_trace, step_metrics, transitions_of
from flightapp.runtime.launch import FLIGHT_SWITCH_INTERVAL_S
from flightapp.runtime.probe import Probe
from tests.sitl.flights import MISSIONS, TrackingFigures, fly_sitl, plan_trace, tracking_figures

pytestmark = pytest.mark.sitl

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]


class SwitchIntervalSeen(Probe):
    """The GIL's switch interval while the flight runs."""

    def __init__(self) -> None:
        self.seen: float | None = None

    def flight_started(self, runtime: Any) -> None:
        self.seen = sys.getswitchinterval()


def _assert_safe_completion(summary) -> None:  # type: ignore[no-untyped-def]
    assert summary.completed, summary.abort_reason
    assert not summary.aborted
    kinds = [e.text for e in summary.events]
    assert "both vehicles disarmed" in kinds


def _assert_tracks(f: TrackingFigures, max_err_m: float, settle_s: float) -> None:
    """Issue 13, section 5: the bar follows the take-off and landing references and hands over to
    the plan without swinging past its first pose (figures: tools/tracking.py)."""
    assert f.ascend_max_m < max_err_m, f.row()
    assert f.lower_max_m < max_err_m, f.row()
    assert f.overshoot_m < 0.03, f.row()
    assert f.settle_s is not None, f.row()
    assert f.settle_s < settle_s, f.row()


@pytest.mark.timeout(300)
def test_paper_experiment_settles_after_each_transition_and_each_push(tmp_path: Path) -> None:
    s = fly_sitl("paper_experiment.yaml", tmp_path, BOTH_PYMAVLINK)
    _assert_safe_completion(s)
    _assert_tracks(tracking_figures(s.log), 0.03, 3.0)
    tr = plan_trace(s.log)
    # settled before each change of setpoint, and after each push (pushes at plan time 100 s, 110 s)
    for t0, t1, what in (
        (40.0, 55.0, "initial hover"),
        (70.0, 80.0, "after +0.5 m in x and the turn to the x axis"),
        (92.0, 100.0, "after the move in y"),
        (106.0, 110.0, "after the push on the Tarot"),
        (118.0, 125.0, "after the push on the ASTEC"),
    ):
        w = tr.window(t0, t1)
        assert w.sum() > 100, what
        assert tr.pos_err[w].max() < 0.05, f"{what}: {tr.pos_err[w].max():.3f} m"
        assert np.abs(tr.yaw_err_deg[w]).max() < 3.0, (
            f"{what}: {np.abs(tr.yaw_err_deg[w]).max():.2f} deg"
        )
    # the pushes did move the bar (the test would not notice a missing disturbance otherwise)
    assert tr.pos_err[tr.window(100.0, 104.0)].max() > 0.01
    assert tr.pos_err[tr.window(110.0, 114.0)].max() > 0.01
    # the plan's horizontal moves and its turn do not overshoot (the plan feeds forward only its
    # vertical motion: fed forward whole, the 0.5 m move overshot by 11.5 cm, the turn by 1.2 deg)
    m = load_mission(MISSIONS / "paper_experiment.yaml", BOTH_PYMAVLINK)
    trace = read_trace(Path(s.log or ""))
    for step in transitions_of(m):
        if step.label.startswith("push"):
            continue
        got = step_metrics(trace, step)
        assert got.overshoot_m < 0.005, got
        assert got.overshoot_deg < 0.5, got


@pytest.mark.timeout(300)
def test_unknown_bar_mass_is_carried_by_the_integrators(tmp_path: Path) -> None:
    over = [*BOTH_PYMAVLINK, "m_hat=unknown"]
    s = fly_sitl("hover.yaml", tmp_path, [*over, "plan.steps[0].goto.duration=60.0"])
    _assert_safe_completion(s)
    tr = plan_trace(s.log)
    m = load_mission(MISSIONS / "hover.yaml", over)
    expected = np.array(xi_star(m.system_params(), m.gains(), 0.0))
    late = tr.window(45.0, 60.0)
    np.testing.assert_allclose(tr.xi[late].mean(axis=0), expected, rtol=0.1)
    assert tr.pos_err[late].max() < 0.05
    # the lift phase picked the bar up (its weight on the integrators) before the ascent
    assert any("lifted off at" in e.text for e in s.events)
    _assert_tracks(tracking_figures(s.log), 0.10, 5.0)


@pytest.mark.timeout(300)
def test_hover_tracks_the_take_off_and_landing_references(tmp_path: Path) -> None:
    s = fly_sitl("hover.yaml", tmp_path, BOTH_PYMAVLINK)
    _assert_safe_completion(s)
    _assert_tracks(tracking_figures(s.log), 0.03, 3.0)
    # the summary's plan-phase loop gaps (issue 14, section 4): lockstep time, 100 Hz mocap
    g = s.plan_loop_gaps
    assert g is not None
    assert g.n > 1000  # 20 s of plan
    assert g.median_ms == pytest.approx(10.0, abs=0.5)
    assert g.over_100ms == 0


@pytest.mark.realtime
@pytest.mark.timeout(200)
@pytest.mark.parametrize(
    ("backends", "busy_poll"),
    [(("mavsdk", "pymavlink"), False), (("pymavlink", "mavsdk"), True)],
)
def test_hover_with_one_vehicle_on_each_backend(
    tmp_path: Path, backends: tuple[str, str], busy_poll: bool
) -> None:
    """The paper flew two different flight controllers: one vehicle through each backend, either way
    round (real time: MAVSDK runs its own wall-clock timers). The second flies as `flightapp fly
    --busy-poll 0.5` does (runtime/polling.py; the GIL's switch interval the CLI sets): the SITL
    world's emitter and MAVSDK's callbacks share that loop, and the summary says what polling cost
    (one real-time flight for both: the wall-clock tests run one at a time)."""
    over = [
        f"vehicles[0].link.backend={backends[0]}",
        f"vehicles[1].link.backend={backends[1]}",
        "plan.steps[0].goto.duration=8.0",  # of 20 s: settled within 3 s (the lockstep hover)
    ]
    before = sys.getswitchinterval()
    probe = SwitchIntervalSeen()
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        over,
        speed=1.0,
        busy_poll_s=0.5e-3 if busy_poll else None,
        switch_interval_s=FLIGHT_SWITCH_INTERVAL_S if busy_poll else None,
        probe=probe,
    )
    assert sys.getswitchinterval() == before
    if busy_poll:
        assert probe.seen == pytest.approx(FLIGHT_SWITCH_INTERVAL_S)
        bp = s.busy_poll
        assert bp is not None
        assert bp.lead_s == 0.5e-3
        # a poll at least per mocap frame while the frames came (100 Hz over most of the flight)
        assert bp.polls > 50 * s.duration_s
        assert 0.0 < bp.share_of_flight < 0.6
    else:
        assert probe.seen == before
        assert s.busy_poll is None
    _assert_safe_completion(s)
    assert s.bar_pos_err_final_m is not None
    assert s.bar_pos_err_final_m < 0.03
    assert abs(s.bar_yaw_err_final_deg or 99.0) < 3.0
