"""What flightapp puts on a vehicle's link, message by message: the streams and their frame sizes
from pymavlink's own message definitions (the input of flightapp.safety.bandwidth).

A MAVLink 2 frame is a 10-byte header, the payload and a 2-byte CRC; signing adds 13 bytes (link
id, 6-byte timestamp, 6-byte signature). MAVLink 2 trims a payload's trailing zero bytes, so the
size with the full payload is the most a frame takes: the budget uses that.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.safety.bandwidth import Direction, Flow

V2_HEADER_BYTES = 10
CRC_BYTES = 2
SIGNATURE_BYTES = 13

# Telemetry flightapp asks for on connect (both backends): message id -> rate [Hz]
TELEMETRY_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
VISION_RATE_HZ = 30.0  # each vehicle's mocap pose to its autopilot (runtime.app's vision task)
HEARTBEAT_RATE_HZ = 1.0  # both sides


def frame_bytes(msg_id: int, signed: bool) -> int:
    """The largest MAVLink 2 frame of a message (its full payload, extensions included)."""
    payload = int(mavlink.mavlink_map[msg_id].unpacker.size)
    return V2_HEADER_BYTES + payload + CRC_BYTES + (SIGNATURE_BYTES if signed else 0)


def _name(msg_id: int) -> str:
    return str(mavlink.mavlink_map[msg_id].msgname)


def mission_flows(
    setpoint_rate_hz: float, signed: bool, vision_rate_hz: float = VISION_RATE_HZ
) -> tuple[Flow, ...]:
    """The streams of one vehicle's link in flight: a setpoint per control cycle (one per mocap
    frame), vision forwarding and heartbeats up; the requested telemetry and a heartbeat down
    (a signed link is signed both ways). The vision task sends only new poses, so never more
    often than the mocap frames come."""
    vision_rate_hz = min(vision_rate_hz, setpoint_rate_hz)
    up = Direction.UP
    down = Direction.DOWN
    flows = [
        Flow(_name(i), up, r, frame_bytes(i, signed))
        for i, r in (
            (mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, setpoint_rate_hz),
            (mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, vision_rate_hz),
            (mavlink.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_RATE_HZ),
        )
    ]
    flows.append(
        Flow("HEARTBEAT", down, HEARTBEAT_RATE_HZ, frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT, signed))
    )
    flows += [Flow(_name(i), down, r, frame_bytes(i, signed)) for i, r in TELEMETRY_RATES_HZ.items()]
    return tuple(flows)
