"""One lockstep SITL hover per mocap system: the world streams through the emulator of the configured
`mocap.system` and the flight reads it with that system's real adapter, axes and units included.

Each flight drops one body for 100 ms during the plan (sim.faults mocap_drop): the adapter must
report it missing (QTM NaN, NatNet tracking bit clear, Vicon all-zero pose, libmotioncapture: the
Qualisys SDK's NaN), the summary must count it as a dropout, and the flight must still complete.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from flightapp.mocap import libmotioncapture
from flightapp.runtime.events import FlightSummary
from tests.sitl.flights import fly_sitl

PYM = ["vehicles[0].link.backend=pymavlink"]
SHORT = ["plan.steps[0].goto.duration=2.0"]
DROP = ["sim={faults: [{kind: mocap_drop, target: tarot, at: 1.0, duration: 0.1}]}"]
MOCAP = "mocap={system: %s, rate_hz: 100.0, bar_body: bar, vehicle_bodies: {astec: astec, tarot: tarot}%s}"

NEEDS_MC = pytest.mark.skipif(
    not libmotioncapture.available(),
    reason="the optional motioncapture package is not installed (pip install 'flightapp[motioncapture]')",
)

SYSTEMS = [
    # system, mocap section extras, adapter prefix, lockstep speed
    pytest.param(
        "qualisys", ", axes: [x, -z, y], unit: mm", "flightapp QtmClient", 8.0, id="qualisys"
    ),
    pytest.param("optitrack", "", "flightapp NatNetClient (multicast)", 8.0, id="optitrack"),
    pytest.param("vicon", ", axes: [x, -z, y]", "flightapp ViconTrackerDecoder", 8.0, id="vicon"),
    # libmotioncapture runs in a worker process on wall time: a moderate lockstep speed keeps the
    # virtual delay of its frames (one pacing step) small, and the test runs with the wall-clock
    # tests (marker realtime), alone on the machine
    pytest.param(
        "motioncapture",
        ", backend: qualisys",
        "libmotioncapture qualisys",
        2.0,
        id="motioncapture-qualisys",
        marks=[NEEDS_MC, pytest.mark.realtime],
    ),
    pytest.param(
        "motioncapture",
        ", backend: optitrack",
        "libmotioncapture optitrack",
        2.0,
        id="motioncapture-optitrack",
        marks=[NEEDS_MC, pytest.mark.realtime],
    ),
]
# The flightapp adapters run on the lockstep clock: their flight is the SITL wire format's to a
# fraction of a millimetre (measured: QTM 6e-8 m, Vicon 1.4e-4 m on a final error of 0.098 m; the
# protocols differ in float32 quantisation, source time and declared latency). libmotioncapture's
# frames arrive on wall time, so its flight differs by the arrival timing: a looser bound.
SAME_FLIGHT_M = {"qualisys": 1e-3, "optitrack": 1e-3, "vicon": 1e-3, "motioncapture": 0.05}


@pytest.fixture(scope="module")
def sitl_wire_flight(tmp_path_factory: pytest.TempPathFactory) -> FlightSummary:
    """The same hover with the SITL wire format (mocap.system sim): the reference."""
    return fly_sitl(
        "hover.yaml", tmp_path_factory.mktemp("wire"), [*PYM, *SHORT, *DROP], max_duration_s=120.0
    )


def _fly(system: str, extra: str, tmp_path: Path, speed: float) -> FlightSummary:
    return fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, *SHORT, *DROP, MOCAP % (system, extra)],
        speed=speed,
        max_duration_s=120.0,
    )


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("system", "extra", "adapter", "speed"), SYSTEMS)
def test_hover_through_each_mocap_adapter(
    system: str,
    extra: str,
    adapter: str,
    speed: float,
    tmp_path: Path,
    sitl_wire_flight: FlightSummary,
) -> None:
    ref = sitl_wire_flight
    assert ref.completed
    assert ref.mocap is not None
    assert ref.mocap.system == "sim"
    s = _fly(system, extra, tmp_path, speed)
    assert s.completed, s.abort_reason
    assert s.sim is not None
    assert s.sim.safe
    m = s.mocap
    assert m is not None
    assert m.system == system
    assert m.adapter.startswith(adapter), m.adapter
    # hover of 2 s plus take-off, preflight and landing at 100 Hz: thousands of frames
    assert m.frames_accepted > 1000, m
    assert not m.rejected, m.rejected
    # the 100 ms drop of tarot at 100 Hz; NatNet also counts the frames of its start-up, before the
    # model definitions named the bodies (all three alike)
    assert m.dropouts["bar"] == m.dropouts["astec"], m.dropouts
    assert m.dropouts["bar"] <= (30 if system == "optitrack" else 0), m.dropouts
    assert m.dropouts["tarot"] - m.dropouts["bar"] >= 5, m.dropouts
    assert s.bar_pos_err_final_m is not None
    assert ref.bar_pos_err_final_m is not None
    assert abs(s.bar_pos_err_final_m - ref.bar_pos_err_final_m) < SAME_FLIGHT_M[system]
    assert s.log is not None
    with open(s.log, "rb") as fh:  # the log's start record (MCAP metadata "flightapp")
        meta = {md.name: md.metadata for md in make_reader(fh).iter_metadata()}["flightapp"]
    assert meta["mocap_system"] == system
    assert meta["mocap_adapter"] == m.adapter


def test_sitl_refuses_a_motioncapture_backend_without_emulator(tmp_path: Path) -> None:
    from flightapp.runtime.launch import LaunchError

    with pytest.raises(LaunchError, match="no SITL emulator for libmotioncapture's vicon"):
        _fly("motioncapture", ", host: 10.0.0.1, backend: vicon", tmp_path, 8.0)
