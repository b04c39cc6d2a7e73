"""What an autopilot said, folded into an AutopilotStatus snapshot (shared by both link backends)."""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import replace

from flightapp.links.base import AutopilotStatus
from flightapp.mavlink.modes import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    Flavour,
    ModeIntent,
    is_intent,
    mode_name,
)

log = logging.getLogger(__name__)


class StatusTracker:
    def __init__(self, vehicle_id: str, flavour: Flavour, heartbeat_timeout: float) -> None:
        self.vehicle_id = vehicle_id
        self.flavour = flavour
        self.heartbeat_timeout = heartbeat_timeout
        self.status = AutopilotStatus()
        self._texts: deque[str] = deque(maxlen=20)

    def refresh(self, now: float) -> bool:
        """Update `connected` from the heartbeat age; returns it."""
        ok = self.status.heartbeat_age(now) <= self.heartbeat_timeout
        if ok != self.status.connected:
            self.status = replace(self.status, connected=ok)
        return ok

    def heartbeat(self, now: float, base_mode: int, custom_mode: int, system_status: int) -> None:
        self.status = replace(
            self.status,
            connected=True,
            last_heartbeat=now,
            armed=bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            custom_mode=custom_mode,
            mode_name=mode_name(self.flavour, custom_mode),
            in_attitude_mode=is_intent(self.flavour, custom_mode, ModeIntent.ATTITUDE),
            system_status=system_status,
        )

    def attitude(self, now: float, roll: float, pitch: float, yaw: float) -> None:
        self.status = replace(self.status, attitude_ned=(roll, pitch, yaw), attitude_time=now)

    def local_position(self, x: float, y: float, z: float) -> None:
        self.status = replace(self.status, position_ned=(x, y, z))

    def extended_state(self, landed_state: int) -> None:
        self.status = replace(self.status, landed_state=landed_state)

    def sys_status(self, battery_remaining: int, voltage_mv: int) -> None:
        self.status = replace(
            self.status,
            battery_remaining=None if battery_remaining < 0 else battery_remaining,
            battery_voltage=None if voltage_mv == 65535 else voltage_mv / 1000.0,
        )

    def statustext(self, text: str) -> None:
        text = text.rstrip("\x00")
        self._texts.append(text)
        self.status = replace(self.status, statustexts=tuple(self._texts))
        log.info("%s: autopilot says: %s", self.vehicle_id, text)
