"""Fixtures of the dashboard tests: one short SITL flight's log, shared by the replay and report
tests (flown once per session, on lockstep time)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.flight.profile import ProfileTiming
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.launch import LaunchOptions, run_flight
from tests.sitl.flights import MISSIONS

# a quick take-off and landing: the dashboard tests' flights (tests/tui/test_end_to_end.py too)
FAST_TIMING = ProfileTiming(
    climb_s=3.0, lift_s=2.0, ascend_speed=0.5, min_transition_s=2.0, release_s=2.0, descend_s=3.0
)


@pytest.fixture(scope="session")
def sitl_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hover mission in SITL on lockstep time, plan and profile shortened (a short flight)."""
    tmp = tmp_path_factory.mktemp("sitl")
    mission = load_mission(
        MISSIONS / "hover.yaml",
        [
            "vehicles[0].link.backend=pymavlink",
            "plan.steps[0].goto.duration=2.0",
            # the vehicles stand 0.6 m beyond the bar's ends: keep the fence out of this test
            "safety.geofence.min=[-10.0, -10.0, -1.0]",
            "safety.geofence.max=[10.0, 10.0, 10.0]",
        ],
    )
    opts = LaunchOptions(
        sim=True,
        speed=math.inf,
        auto_ports=True,
        log_dir=tmp,
        runtime=RuntimeOptions(assume_yes=True, max_duration_s=90.0),
        timing=FAST_TIMING,
        install_signal_handlers=False,
    )
    s = run_flight(mission, opts)
    assert s.completed, s.abort_reason
    assert s.log is not None
    return Path(s.log)
