"""The interface every vehicle link implements, and the data it reports.

Delivery guarantees, stated in the names:
- ``send_attitude_target`` / ``send_vision``: *unreliable, newest-only*: one datagram per call, never
  queued, never re-sent by the link. A stalled control loop therefore stops the stream, and the
  autopilot's own offboard-loss failsafe takes over (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT).
- ``arm`` / ``disarm`` / ``set_mode`` / ``read_param``: *acknowledged*: retried until the autopilot
  answers or the timeout (on the injected clock) expires; the result says which.
"""

from __future__ import annotations

import asyncio
from dataclasses import asdict, dataclass, field, fields, replace
from enum import Enum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from flightapp.clock import Clock, wait_for
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.mavlink.modes import Flavour, ModeIntent, set_mode_params

FloatArray = NDArray[np.floating]


class Backend(Enum):
    PYMAVLINK = "pymavlink"
    MAVSDK = "mavsdk"


@dataclass(frozen=True, slots=True)
class LinkSettings:
    vehicle_id: str
    backend: Backend
    flavour: Flavour
    url: str  # udpin://HOST:PORT or udpout://HOST:PORT
    target_system: int
    target_component: int = 1  # MAV_COMP_ID_AUTOPILOT1
    own_system: int = 245  # a ground station's id (MAVSDK's default for a GCS)
    own_component: int = 190  # MAV_COMP_ID_MISSIONPLANNER
    heartbeat_timeout: float = 1.5  # [s] without HEARTBEAT: link lost
    command_timeout: float = 0.5  # [s] per attempt
    command_retries: int = 3
    signing_key: bytes | None = field(default=None, repr=False)  # never printed or logged


class LinkError(Exception):
    """The link cannot do what was asked (not connected, refused, timed out); says why."""


class LinkFailure:
    """A link that could not start (its endpoint would not open): the reason, kept for
    `wait_connected` to raise at once rather than after its timeout."""

    def __init__(self) -> None:
        self.error: LinkError | None = None
        self._event = asyncio.Event()

    def fail(self, settings: LinkSettings, reason: str) -> None:
        self.error = LinkError(f"{settings.vehicle_id}: {settings.url}: {reason}")
        self._event.set()

    async def wait_for(self, clock: Clock, connected: asyncio.Event, within: float) -> None:
        """Until `connected` is set (ClockTimeout after `within` s of `clock`), or the link's
        failure, raised as its LinkError."""
        if self.error is not None:
            raise self.error
        up = asyncio.ensure_future(connected.wait())
        failed = asyncio.ensure_future(self._event.wait())
        try:
            either = asyncio.ensure_future(
                asyncio.wait({up, failed}, return_when=asyncio.FIRST_COMPLETED)
            )
            await wait_for(clock, either, within)
        finally:
            up.cancel()
            failed.cancel()
        if self.error is not None:
            raise self.error


@dataclass(frozen=True, slots=True)
class CommandResult:
    accepted: bool
    result: int | None  # MAV_RESULT_*, None when no answer came
    text: str

    def __bool__(self) -> bool:
        return self.accepted


@dataclass(frozen=True, slots=True)
class AutopilotStatus:
    """A snapshot of what the autopilot last said (all times on the injected clock)."""

    connected: bool = False
    last_heartbeat: float | None = None
    armed: bool = False
    custom_mode: int = 0
    mode_name: str = "UNKNOWN"
    in_attitude_mode: bool = False
    system_status: int = 0
    landed_state: int = 0  # MAV_LANDED_STATE_*, 0 = undefined
    battery_remaining: int | None = None  # [%]
    battery_voltage: float | None = None  # [V]
    attitude_ned: tuple[float, float, float] | None = None  # roll, pitch, yaw [rad], FRD in NED
    attitude_time: float | None = None
    position_ned: tuple[float, float, float] | None = None  # the autopilot's own estimate [m]
    statustexts: tuple[str, ...] = ()
    # the link's own judgement, like `connected`: the share of recent setpoints dropped at its
    # outgoing queue's bound (a saturated link; supervisor rule link_saturated)
    link_tx_drop_fraction: float = 0.0

    def heartbeat_age(self, now: float) -> float:
        return float("inf") if self.last_heartbeat is None else now - self.last_heartbeat


@dataclass(slots=True)
class LinkCounters:
    rx_packets: int = 0
    rx_bad: int = 0  # CRC / framing / signature failures
    rx_foreign: int = 0  # from a system/component other than the configured autopilot
    rx_lost: int = 0  # packets the autopilot sent that never arrived (gaps in its sequence)
    rx_dropped: int = 0  # received but dropped before the loop read them (a stalled loop)
    tx_setpoints: int = 0
    tx_vision: int = 0
    tx_commands: int = 0


@dataclass(frozen=True, slots=True)
class RadioStatus:
    """The newest RADIO_STATUS a telemetry radio injected on the link (a SiK radio: system 51,
    component 68): its own view of the air link, the only report of the uplink's state that a
    real system gives (PX4 and ArduPilot leave SYS_STATUS's drop_rate_comm / errors_comm at 0)."""

    age_s: float  # how long ago it arrived, when the traffic was read [s]
    rssi: int  # local signal strength (SiK units, 0-255)
    remrssi: int  # the remote radio's
    txbuf: int  # free share of the radio's transmit buffer [%]: what waits to go up the air
    noise: int
    remnoise: int
    rxerrors: int  # the local radio's receive errors (wraps at 65536)
    fixed: int  # packets its error correction repaired


def radio_now(radio: tuple[float, RadioStatus] | None, now: float) -> RadioStatus | None:
    """A link's newest radio report (received at the clock's time, the report) with its age now."""
    if radio is None:
        return None
    t, r = radio
    return replace(r, age_s=round(now - t, 4))


@dataclass(frozen=True, slots=True)
class LinkTraffic:
    """What a link carried, for the summary: throughput, losses both ways, queueing. None: the
    backend does not know (MAVSDK owns its transport)."""

    vehicle_id: str
    url: str
    rx_packets: int
    rx_bad: int
    rx_lost: int | None  # gaps in the autopilot's sequence numbers (frames it sent, never here)
    tx_setpoints: int
    tx_bytes: int | None
    rx_bytes: int | None
    tx_dropped_queue: int | None  # frames not sent: the outgoing queue was over its bound
    queue_bytes: int | None  # waiting to be sent when asked
    connects: int | None  # (re)connections of a stream (TCP, serial)
    disconnects: int | None
    radio: RadioStatus | None = None  # None: no radio on the link reported itself

    def as_json(self) -> dict[str, object]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["radio"] = None if self.radio is None else asdict(self.radio)
        return out


class VehicleLink(Protocol):
    settings: LinkSettings
    counters: LinkCounters

    def status(self) -> AutopilotStatus: ...

    def traffic(self) -> LinkTraffic: ...

    async def run(self) -> None:
        """The link's own work (receive, heartbeats); runs until cancelled."""
        ...

    async def wait_connected(self, within: float) -> None: ...

    async def arm(self, force: bool = False) -> CommandResult: ...

    async def disarm(self, force: bool = False) -> CommandResult: ...

    async def set_mode(self, intent: ModeIntent) -> CommandResult: ...

    async def read_param(self, name: str) -> float | None: ...

    def send_attitude_target(self, sp: AttitudeThrustSetpoint) -> None: ...

    def send_vision(
        self, position_ned: FloatArray, rpy_ned: tuple[float, float, float]
    ) -> None: ...

    async def close(self) -> None: ...


def vision_covariance(position_std_m: float = 1e-3, attitude_std_rad: float = 1e-2) -> list[float]:
    """VISION_POSITION_ESTIMATE.covariance: the row-major upper triangle of the 6x6 pose covariance
    (x, y, z, roll, pitch, yaw), diagonal only. A real value rather than the NaN 'unknown' marker,
    which JSON (MAVSDK's MavlinkDirect) cannot carry; PX4's EKF2 takes max(this, EKF2_EVP_NOISE^2)."""
    cov = [0.0] * 21
    pv, av = position_std_m**2, attitude_std_rad**2
    for k, idx in enumerate((0, 6, 11, 15, 18, 20)):
        cov[idx] = pv if k < 3 else av
    return cov


MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
FORCE_ARM_MAGIC = 21196.0  # param2 of MAV_CMD_COMPONENT_ARM_DISARM that skips the pre-arm checks


class CommandLongActions:
    """arm / disarm / set_mode as COMMAND_LONGs, for a link that implements `command()`."""

    settings: LinkSettings

    async def command(self, command: int, *params: float) -> CommandResult:
        raise NotImplementedError

    async def arm(self, force: bool = False) -> CommandResult:
        return await self.command(
            MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE_ARM_MAGIC if force else 0.0
        )

    async def disarm(self, force: bool = False) -> CommandResult:
        return await self.command(
            MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_ARM_MAGIC if force else 0.0
        )

    async def set_mode(self, intent: ModeIntent) -> CommandResult:
        return await self.command(
            MAV_CMD_DO_SET_MODE, *set_mode_params(self.settings.flavour, intent)
        )
