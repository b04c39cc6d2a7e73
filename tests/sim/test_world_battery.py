"""sim.battery_capacity_mah / sim.battery_pct: the mock autopilots' batteries, as the mission says."""

from __future__ import annotations

from flightapp.clock import ManualClock
from flightapp.config import load_mission
from flightapp.sim.world import DEFAULT_BATTERY_MAH, SimWorld
from tests.config.helpers import HOVER_MISSION


def _world(overrides: list[str]) -> SimWorld:
    return SimWorld(load_mission(HOVER_MISSION, overrides), ManualClock())


def test_each_vehicle_gets_its_capacity_and_reports_it_in_its_own_parameter() -> None:
    w = _world(["sim={battery_capacity_mah: {astec: 40000}, battery_pct: {tarot: 60}}"])
    astec, tarot = w.autopilots
    assert astec.config.battery.capacity_mah == 40000.0
    assert astec.config.battery.initial_remaining == 1.0
    assert tarot.config.battery.capacity_mah == DEFAULT_BATTERY_MAH == 5000.0
    assert tarot.config.battery.initial_remaining == 0.6
    # what a ground station reads back is what is simulated (PX4: BAT1_CAPACITY, ArduPilot: BATT_)
    names = {a.flavour.name.lower(): a for a in w.autopilots}
    assert set(names) == {"px4", "ardupilot"}
    assert (
        astec.params.get("BAT1_CAPACITY" if astec is names["px4"] else "BATT_CAPACITY") == 40000.0
    )
    assert tarot.params.get("BAT1_CAPACITY" if tarot is names["px4"] else "BATT_CAPACITY") == 5000.0
