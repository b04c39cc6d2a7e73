"""What differs between the PX4 and ArduPilot mocks, as one hook per difference: modes, heartbeat
encoding, arming checks, failsafes, the meaning of a thrust setpoint, parameters, words and ACK
codes. The shared machinery is elsewhere (vehicle.py: the state machine; controllers.py: the inner
loops; endpoint.py: MAVLink).

A flavour sees the vehicle only through the two Protocols below: `VehicleView` (what it may read)
and `VehicleControl` (what it may ask for: a mode, a disarm, a failsafe, a STATUSTEXT). It never
writes the vehicle's fields, and nothing outside a flavour asks which flavour it is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum, auto
from typing import Literal, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.sim.autopilot.params import ParamDef, ParamEncoding, ParamStore
from flightapp.sim.autopilot.setpoints import AttitudeTarget
from flightapp.sim.autopilot.transport import LinkConfig


class Behaviour(Enum):
    """What the mock's own controllers do in a mode (flavour-neutral)."""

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


@dataclass(frozen=True, slots=True)
class ClimbRate:
    """A thrust setpoint that the flavour reads as a climb rate [m/s, up] (ArduCopter's default)."""

    vz: float


class VehicleView(Protocol):
    """What a flavour may read of the vehicle."""

    @property
    def mode(self) -> Mode: ...
    @property
    def armed(self) -> bool: ...
    @property
    def landed(self) -> bool: ...
    @property
    def in_failsafe(self) -> bool: ...
    @property
    def failsafe_action_at(self) -> float | None: ...
    @property
    def params(self) -> ParamStore: ...
    @property
    def rc_present(self) -> bool: ...
    @property
    def reject_offboard(self) -> bool: ...
    @property
    def last_setpoint_kind(self) -> Literal["attitude", "pv"] | None: ...
    @property
    def attitude_target(self) -> AttitudeTarget | None: ...
    @property
    def last_gcs_heartbeat(self) -> float | None: ...

    def estimate_valid(self) -> bool: ...
    def battery_remaining(self) -> float: ...
    def battery_voltage(self) -> float: ...
    def offboard_signal_rate_ok(self) -> bool: ...
    def setpoint_age(self) -> float: ...


class VehicleControl(VehicleView, Protocol):
    """What a flavour may ask of the vehicle (its timers and setpoint hooks)."""

    def set_mode(self, mode: Mode, why: str) -> None: ...
    def disarm_now(self, why: str) -> None: ...
    def statustext(self, severity: int, text: str) -> None: ...
    def enter_failsafe(self) -> None:
        """In a failsafe (system_status CRITICAL) until disarmed or an operator's mode change."""
        ...

    def schedule_failsafe_action(self, at: float | None) -> None:
        """When the flavour's delayed failsafe action is due (None: none pending)."""
        ...

    def drop_attitude_target(self) -> None: ...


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
    #: Ack result of a NAV_TAKEOFF refused for want of a position or in the wrong mode.
    takeoff_refused_result: int = mavlink.MAV_RESULT_DENIED
    #: COMMAND_ACK.command of the answer to a SET_MODE message.
    set_mode_ack_command: int = mavlink.MAV_CMD_DO_SET_MODE
    #: STATUSTEXTs of a landing's disarm, of the auto-disarm on the ground, of a refused disarm.
    land_complete_text: str
    auto_disarm_text: str
    disarm_denied_text: str

    @abstractmethod
    def params(self, system_id: int) -> list[ParamDef]: ...

    @abstractmethod
    def sitl_links(self, instance: int) -> list[LinkConfig]:
        """The flavour's SITL port layout of vehicle `instance`."""

    @abstractmethod
    def initial_mode(self) -> Mode: ...

    @abstractmethod
    def mode_from_command(self, base_mode: int, main: int, sub: int) -> Mode | None:
        """DO_SET_MODE(param1=base_mode, param2, param3) -> mode, None if unknown."""

    @abstractmethod
    def base_mode(self, mode: Mode, armed: bool) -> int: ...

    @abstractmethod
    def default_intervals(self, link: str) -> dict[int, float]:
        """Message id -> default interval [s] on a link (0 < interval)."""

    @abstractmethod
    def arm_refusal(self, ap: VehicleView) -> ArmRefusal | None:
        """Pre-arm checks (not called for force-arm)."""

    @abstractmethod
    def tick(self, ap: VehicleControl, now: float) -> None:
        """Flavour timers: offboard / guided timeouts, failsafes."""

    @abstractmethod
    def attitude_throttle(self, params: ParamStore, thrust: float) -> float | ClimbRate:
        """SET_ATTITUDE_TARGET.thrust -> normalized throttle, or the climb rate it stands for."""

    @abstractmethod
    def on_attitude_target(self, ap: VehicleControl) -> bool:
        """An attitude target arrived; return False if the current mode ignores it (the vehicle
        then drops it)."""

    @abstractmethod
    def on_position_target(self, ap: VehicleControl) -> bool:
        """A position/velocity target arrived; False: ignored and dropped."""

    @abstractmethod
    def mode_change_refusal(self, ap: VehicleView, mode: Mode) -> str | None:
        """Why `mode` cannot be entered now (None: it can)."""

    @abstractmethod
    def hold_mode(self) -> Mode: ...

    @abstractmethod
    def land_mode(self) -> Mode: ...

    @abstractmethod
    def rtl_mode(self) -> Mode: ...

    @abstractmethod
    def takeoff_mode(self, ap: VehicleView) -> Mode | None:
        """Mode to fly a NAV_TAKEOFF in (None: take-off not possible now)."""

    @abstractmethod
    def after_takeoff_mode(self, ap: VehicleView) -> Mode: ...

    @abstractmethod
    def pilot_mode(self) -> Mode:
        """Where a pilot takeover puts the vehicle (PX4 POSCTL, ArduCopter LOITER)."""

    @abstractmethod
    def uses_vision_position(self, params: ParamStore) -> bool:
        """Whether external vision feeds the estimate (PX4 EKF2_EV_CTRL, ArduPilot VISO_TYPE)."""

    @abstractmethod
    def land_disarm_delay(self, params: ParamStore) -> float:
        """Time on the ground in a landing mode before the disarm [s]."""

    @abstractmethod
    def auto_disarm_delay(self, params: ParamStore, took_off: bool) -> float:
        """Time on the ground, throttle low, before the auto-disarm [s] (<= 0: never)."""

    def resolve_mode(self, ap: VehicleView, mode: Mode) -> Mode:
        """The variant of a requested mode to enter (e.g. PX4 OFFBOARD by setpoint kind)."""
        return mode

    def hover_throttle(self, params: ParamStore) -> float:
        return 0.5

    def gcs_system_id(self, params: ParamStore) -> int | None:
        """Whose HEARTBEATs the GCS failsafe watches (None: no GCS failsafe modelled)."""
        return None

    def land_speed(self, params: ParamStore) -> float:
        return 0.7

    def takeoff_alt(self, params: ParamStore, requested: float) -> float:
        return 2.5

    def system_status(self, ap: VehicleView) -> int:
        if ap.in_failsafe:
            return int(mavlink.MAV_STATE_CRITICAL)
        return int(mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY)
