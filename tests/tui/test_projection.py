"""The snapshot side of the runtime's projection (flightapp/runtime/projections.py): which fields
have a live source, the outcome, the mocap rate. Pure functions, no flight needed."""

from __future__ import annotations

import random

import pytest

from flightapp.runtime.projections import mocap_rate, no_control
from flightapp.runtime.sequencer import FlightState
from flightapp.runtime.snapshot import outcome_of


def test_the_mocap_rate_is_the_sources_frame_rate_not_the_arrivals() -> None:
    """Frames captured at 100 Hz but handed over in bursts (a busy loop): the source's capture
    times give 100 Hz; the arrival times of the same frames (what the dashboard used) more."""
    rng = random.Random(7)
    source = [0.01 * k for k in range(101)]
    arrivals, t = [], 0.0
    for k in range(101):  # bursts of 3 frames every 30 ms, the last burst late
        if k % 3 == 0:
            t = 0.01 * k + rng.uniform(0.0, 0.02)
        arrivals.append(t + 1e-5 * (k % 3))
    arrivals[-1] = arrivals[-2] + 1e-5  # the newest burst came in early: the window shrinks
    assert mocap_rate(source) == pytest.approx(100.0)
    assert (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) > 100.5  # the old figure
    assert mocap_rate(source[:2]) is None  # too few to tell
    assert mocap_rate([1.0, 1.0, 1.0]) is None  # no span (a source without a clock)


def test_fields_of_the_control_loop_are_live_only_while_it_flies_the_profile() -> None:
    assert no_control(FlightState.FLYING, aborted=False) == ""
    assert no_control(FlightState.HANDING_OVER, aborted=False) == ""
    assert no_control(FlightState.ABORTING_IN_FLIGHT, aborted=True) == "no control after abort"
    assert no_control(FlightState.ENDED, aborted=True) == "no control after abort"
    assert no_control(FlightState.LANDING, aborted=False) == "handed over: the autopilots land"
    assert no_control(FlightState.ENDED, aborted=False) == "flight over"
    for st in (FlightState.CONNECTING, FlightState.PREFLIGHT, FlightState.STARTING):
        assert no_control(st, aborted=False) == "not flying yet"


def test_outcomes() -> None:
    assert outcome_of(True, False, True, None) == (
        "COMPLETED",
        "plan flown to its end; both landed",
    )
    assert outcome_of(False, False, True, None)[0] == "LANDED EARLY"
    assert outcome_of(False, True, True, "operator abort (from ipc abort)") == (
        "ABORTED",
        "operator abort (from ipc abort)",
    )
    assert outcome_of(False, True, False, "preflight failed: x") == (
        "NOT FLOWN",
        "preflight failed: x",
    )
