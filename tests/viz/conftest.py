"""One short SITL hover (lockstep time) for the Foxglove tests, optionally with a live server."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.config.loader import Mission
from flightapp.flight.profile import ProfileTiming
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.launch import LaunchOptions, run_flight
from tests.sitl.flights import MISSIONS

SHORT = [
    "vehicles[0].link.backend=pymavlink",
    "plan.steps[0].goto.duration=2.0",
    # the vehicles stand 0.6 m beyond the bar's ends: the drawn fence, not the supervisor's
    "safety.geofence.min=[-10.0, -10.0, -1.0]",
    "safety.geofence.max=[10.0, 10.0, 10.0]",
]
TIMING = ProfileTiming(
    climb_s=3.0, lift_s=2.0, ascend_speed=0.5, min_transition_s=2.0, release_s=2.0, descend_s=3.0
)


def short_hover() -> Mission:
    return load_mission(MISSIONS / "hover.yaml", SHORT)


def fly(
    mission: Mission, tmp: Path, runtime: RuntimeOptions | None = None, speed: float = math.inf
) -> FlightSummary:
    rt = runtime or RuntimeOptions()
    opts = LaunchOptions(
        sim=True,
        speed=speed,
        auto_ports=True,
        log_dir=tmp,
        runtime=replace(rt, assume_yes=True, max_duration_s=90.0),
        timing=TIMING,
        install_signal_handlers=False,
        control_socket=False,
    )
    return run_flight(mission, opts)


@pytest.fixture(scope="module")
def hover_flight(tmp_path_factory: pytest.TempPathFactory) -> FlightSummary:
    s = fly(short_hover(), tmp_path_factory.mktemp("fox"))
    assert s.completed, s.abort_reason
    assert s.log is not None
    return s
