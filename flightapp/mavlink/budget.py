"""What flightapp puts on a vehicle's link, message by message: the streams and their frame sizes
(the input of flightapp.safety.bandwidth).

A MAVLink 2 frame is a 10-byte header, the payload and a 2-byte CRC; signing adds 13 bytes (link
id, 6-byte timestamp, 6-byte signature). MAVLink 2 trims a payload's trailing zero bytes, so the
size with the full payload is the most a frame takes: the budget uses that. The payload sizes are
pymavlink's (ardupilotmega dialect, extensions included), written out here because the budget is
checked at load and `flightapp check` must not import pymavlink; tests/links/test_budget.py proves
them against pymavlink's definitions and encoders.
"""

from __future__ import annotations

from flightapp.safety.bandwidth import Direction, Flow

V2_HEADER_BYTES = 10
CRC_BYTES = 2
SIGNATURE_BYTES = 13

# message id -> (name, full payload length [B])
MESSAGES: dict[int, tuple[str, int]] = {
    0: ("HEARTBEAT", 9),
    1: ("SYS_STATUS", 43),
    30: ("ATTITUDE", 28),
    32: ("LOCAL_POSITION_NED", 28),
    82: ("SET_ATTITUDE_TARGET", 39),
    102: ("VISION_POSITION_ESTIMATE", 117),
    147: ("BATTERY_STATUS", 54),
    245: ("EXTENDED_SYS_STATE", 2),
}
HEARTBEAT, SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED = 0, 1, 30, 32
SET_ATTITUDE_TARGET, VISION_POSITION_ESTIMATE, BATTERY_STATUS, EXTENDED_SYS_STATE = 82, 102, 147, 245

# Telemetry flightapp asks for on connect (both backends): message id -> rate [Hz]
TELEMETRY_RATES_HZ = {
    ATTITUDE: 50.0,
    LOCAL_POSITION_NED: 30.0,
    EXTENDED_SYS_STATE: 5.0,
    SYS_STATUS: 2.0,
    BATTERY_STATUS: 1.0,
}
VISION_RATE_HZ = 30.0  # each vehicle's mocap pose to its autopilot (runtime.app's vision task)
HEARTBEAT_RATE_HZ = 1.0  # both sides


def frame_bytes(msg_id: int, signed: bool) -> int:
    """The largest MAVLink 2 frame of a message (its full payload, extensions included)."""
    payload = MESSAGES[msg_id][1]
    return V2_HEADER_BYTES + payload + CRC_BYTES + (SIGNATURE_BYTES if signed else 0)


def _flow(msg_id: int, direction: Direction, rate_hz: float, signed: bool) -> Flow:
    return Flow(MESSAGES[msg_id][0], direction, rate_hz, frame_bytes(msg_id, signed))


def mission_flows(
    setpoint_rate_hz: float, signed: bool, vision_rate_hz: float = VISION_RATE_HZ
) -> tuple[Flow, ...]:
    """The streams of one vehicle's link in flight: a setpoint per control cycle (one per mocap
    frame), vision forwarding and heartbeats up; the requested telemetry and a heartbeat down
    (a signed link is signed both ways). The vision task sends only new poses, so never more
    often than the mocap frames come."""
    up, down = Direction.UP, Direction.DOWN
    return (
        _flow(SET_ATTITUDE_TARGET, up, setpoint_rate_hz, signed),
        _flow(VISION_POSITION_ESTIMATE, up, min(vision_rate_hz, setpoint_rate_hz), signed),
        _flow(HEARTBEAT, up, HEARTBEAT_RATE_HZ, signed),
        _flow(HEARTBEAT, down, HEARTBEAT_RATE_HZ, signed),
        *(_flow(i, down, r, signed) for i, r in TELEMETRY_RATES_HZ.items()),
    )
