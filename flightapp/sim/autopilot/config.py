"""Configuration and counters of a mock autopilot."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

from flightapp.sim.autopilot.battery import BatteryConfig
from flightapp.sim.autopilot.transport import LinkConfig


@dataclass(slots=True)
class AutopilotConfig:
    flavour: Literal["px4", "ardupilot"] = "px4"
    instance: int = 0
    system_id: int | None = None  # default: instance + 1
    component_id: int = 1
    links: list[LinkConfig] | None = None  # default: the flavour's SITL layout
    params: dict[str, float] = field(default_factory=dict)  # overrides of the defaults
    signing_key: bytes | None = field(default=None, repr=False)  # 32 bytes; never printed
    vision_timeout_s: float = 1.0  # estimate invalid this long after the last vision message
    control_rate_hz: float = 100.0
    telemetry_poll_s: float = 0.05  # max sleep of a telemetry loop (picks up interval changes)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    rx_queue_size: int = 512
    reboot_duration_s: float = 3.0  # link silence of MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN

    @property
    def sysid(self) -> int:
        return self.system_id if self.system_id is not None else self.instance + 1


@dataclass(slots=True)
class Counters:
    """Everything the endpoint rejected or dropped, and why (read by tests and the UI)."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad_data: int = 0  # malformed bytes, bad CRC, unknown message
    rx_bad_signature: int = 0  # unsigned / wrongly signed while signing is required
    rx_wrong_target: int = 0
    rx_ignored: int = 0  # valid but not handled (unknown type, wrong mode)
    rx_invalid_values: int = 0  # NaN/inf or out-of-range fields
    rx_dropped_fault: int = 0
    rx_dropped_queue_full: int = 0
    tx_messages: int = 0
    tx_dropped_fault: int = 0
    cmd_accepted: int = 0
    cmd_denied: int = 0
    cmd_failed: int = 0
    cmd_unsupported: int = 0
    cmd_temporarily_rejected: int = 0
    unknown_param: int = 0
    handler_errors: int = 0  # exceptions caught in handlers (should stay 0)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
