"""Mock autopilots for the SITL world: MAVLink 2 over UDP, PX4 or ArduCopter flavour."""

from flightapp.sim.autopilot.battery import BatteryConfig
from flightapp.sim.autopilot.config import AutopilotConfig, Counters
from flightapp.sim.autopilot.faults import (
    DropLink,
    Fault,
    LoseFrames,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
    VanishLink,
    fault_from_dict,
)
from flightapp.sim.autopilot.mock import MockAutopilot
from flightapp.sim.autopilot.transport import LinkConfig, ardupilot_sitl_links, px4_sitl_links

__all__ = [
    "AutopilotConfig",
    "BatteryConfig",
    "Counters",
    "DropLink",
    "Fault",
    "LinkConfig",
    "LoseFrames",
    "MockAutopilot",
    "PilotTakeover",
    "Reboot",
    "RefuseArming",
    "RejectOffboard",
    "VanishLink",
    "ardupilot_sitl_links",
    "fault_from_dict",
    "px4_sitl_links",
]
