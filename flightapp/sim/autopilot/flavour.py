"""What differs between the PX4 and ArduPilot mocks: modes, heartbeat encoding, arming checks,
failsafes, parameters. The shared machinery (links, telemetry, estimate, controllers) is in base.py.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum, auto
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.sim.autopilot.params import ParamDef, ParamEncoding

if TYPE_CHECKING:
    from flightapp.sim.autopilot.base import MockAutopilot


class Behaviour(Enum):
    """What the mock's own controllers do in a mode (flavour-neutral)."""

    IDLE = auto()  # no control (disarmed)
    ATTITUDE = auto()  # track the external attitude target (offboard / guided angle control)
    OFFBOARD_PV = auto()  # track an external position/velocity target
    HOLD = auto()  # hold position (needs a position estimate)
    LEVEL_ALT_HOLD = auto()  # level attitude, zero climb rate (manual modes, centred sticks)
    TAKEOFF = auto()  # climb to the take-off altitude over the take-off point
    LAND = auto()  # descend at the landing speed, disarm on touchdown
    RTL = auto()  # fly back over home, then land


@dataclass(frozen=True, slots=True)
class Mode:
    name: str  # flavour's name, e.g. "OFFBOARD", "GUIDED_NOGPS"
    custom_mode: int  # HEARTBEAT.custom_mode
    behaviour: Behaviour
    needs_position: bool
    armable: bool = True
    needs_rc: bool = False  # manual modes: need a pilot (RC) link


@dataclass(frozen=True, slots=True)
class ArmRefusal:
    result: int  # MAV_RESULT_*
    text: str  # STATUSTEXT


class Flavour(ABC):
    name: str
    mav_autopilot: int
    mav_type: int = mavlink.MAV_TYPE_QUADROTOR
    param_encoding: ParamEncoding
    capabilities: int
    flight_sw_version: int
    vendor_id: int = 0
    product_id: int = 0
    #: Ack result of a refused mode change and of a refused command in the wrong state.
    mode_refused_result: int = mavlink.MAV_RESULT_DENIED
    arm_refused_result: int = mavlink.MAV_RESULT_DENIED
    land_disarm_delay_param: str | None = None

    @abstractmethod
    def params(self, system_id: int) -> list[ParamDef]: ...

    @abstractmethod
    def initial_mode(self) -> Mode: ...

    @abstractmethod
    def modes(self) -> list[Mode]: ...

    @abstractmethod
    def mode_from_command(self, base_mode: int, main: int, sub: int) -> Mode | None:
        """DO_SET_MODE(param1=base_mode, param2, param3) -> mode, None if unknown."""

    @abstractmethod
    def base_mode(self, mode: Mode, armed: bool) -> int: ...

    @abstractmethod
    def default_intervals(self, link: str) -> dict[int, float]:
        """Message id -> default interval [s] on a link (0 < interval)."""

    @abstractmethod
    def arm_refusal(self, ap: MockAutopilot) -> ArmRefusal | None:
        """Pre-arm checks (not called for force-arm)."""

    @abstractmethod
    def tick(self, ap: MockAutopilot, now: float) -> None:
        """Flavour timers: offboard / guided timeouts, failsafes."""

    @abstractmethod
    def attitude_throttle(
        self, ap: MockAutopilot, thrust: float, tilt_cos: float, dt: float
    ) -> float:
        """SET_ATTITUDE_TARGET.thrust -> normalized throttle."""

    @abstractmethod
    def on_attitude_target(self, ap: MockAutopilot) -> bool:
        """An attitude target arrived; return False if the current mode ignores it."""

    @abstractmethod
    def on_position_target(self, ap: MockAutopilot) -> bool: ...

    @abstractmethod
    def mode_change_refusal(self, ap: MockAutopilot, mode: Mode) -> str | None:
        """Why `mode` cannot be entered now (None: it can)."""

    @abstractmethod
    def hold_mode(self) -> Mode: ...

    @abstractmethod
    def land_mode(self) -> Mode: ...

    @abstractmethod
    def rtl_mode(self) -> Mode: ...

    @abstractmethod
    def takeoff_mode(self, ap: MockAutopilot) -> Mode | None:
        """Mode to fly a NAV_TAKEOFF in (None: take-off not possible now)."""

    @abstractmethod
    def after_takeoff_mode(self, ap: MockAutopilot) -> Mode: ...

    @abstractmethod
    def pilot_mode(self) -> Mode:
        """Where a pilot takeover puts the vehicle (PX4 POSCTL, ArduCopter LOITER)."""

    def resolve_mode(self, ap: MockAutopilot, mode: Mode) -> Mode:
        """The variant of a requested mode to enter (e.g. PX4 OFFBOARD by setpoint kind)."""
        return mode

    def hover_throttle(self, ap: MockAutopilot) -> float:
        return 0.5

    def gcs_system_id(self, ap: MockAutopilot) -> int | None:
        """Whose HEARTBEATs the GCS failsafe watches (None: no GCS failsafe modelled)."""
        return None

    def land_speed(self, ap: MockAutopilot) -> float:
        return 0.7

    def takeoff_alt(self, ap: MockAutopilot, requested: float) -> float:
        return 2.5

    def system_status(self, ap: MockAutopilot) -> int:
        if ap.in_failsafe:
            return int(mavlink.MAV_STATE_CRITICAL)
        return int(mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY)
