"""Vehicle link over raw MAVLink 2 with pymavlink's codec on an asyncio endpoint: UDP, TCP or a
serial device (flightapp.mavlink.endpoint; reconnection is the endpoint's `maintain` task).

Works with PX4 (OFFBOARD) and ArduCopter (GUIDED_NOGPS): setpoints are SET_ATTITUDE_TARGET with the
body rates ignored (type_mask bits 0-2) and the normalized thrust. On ArduCopter the thrust is only
a thrust when GUID_OPTIONS bit 3 is set (otherwise a climb rate): the preflight check reads it back.

Every packet in and out can be recorded to a .tlog. With a signing key, outgoing packets are signed
and unsigned incoming packets are rejected (counted as bad).
"""

from __future__ import annotations

import asyncio
import functools
import hashlib
import logging
import struct
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock, ClockTimeout, wait_for
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.links.base import (
    AutopilotStatus,
    CommandLongActions,
    CommandResult,
    FloatArray,
    LinkCounters,
    LinkError,
    LinkFailure,
    LinkSettings,
    LinkTraffic,
    RadioStatus,
    radio_now,
    vision_covariance,
)
from flightapp.links.status import StatusTracker
from flightapp.log.flightlog import TlogWriter
from flightapp.mavlink.budget import TELEMETRY_RATES_HZ
from flightapp.mavlink.datagram import parse_datagram, parse_stream
from flightapp.mavlink.endpoint import make_endpoint
from flightapp.mavlink.modes import (
    decode_param_value,
)
from flightapp.mavlink.signing import check_signature_first, signing_timestamp
from flightapp.mavlink.udp import EndpointStats
from flightapp.mavlink.url import parse_url

log = logging.getLogger(__name__)

ATTITUDE_TARGET_IGNORE_BODY_RATES = 0b0000_0111
SETPOINT_DROP_EMA = 0.05  # weight of each setpoint in the dropped share (about 20 frames)

# SET_ATTITUDE_TARGET packed directly (send_attitude_target), with pymavlink's own definitions
_SAT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_PAYLOAD: struct.Struct = mavlink.MAVLink_set_attitude_target_message.unpacker
_SAT_CRC_EXTRA = bytes([mavlink.MAVLink_set_attitude_target_message.crc_extra])
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_HEAD = struct.Struct("<BQ")
_MCRF4XX = getattr(mavlink, "mcrf4xx", None)  # fastcrc's, when pymavlink found it


def _x25(buf: bytes) -> int:
    """The MAVLink CRC of a packet without its STX, with SET_ATTITUDE_TARGET's crc_extra."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(_SAT_CRC_EXTRA, _MCRF4XX(buf[1:], 0xFFFF)))
    crc = mavlink.x25crc(buf[1:])
    crc.accumulate(_SAT_CRC_EXTRA)
    return int(crc.crc)


VISION_COVARIANCE = vision_covariance()

class PymavlinkLink(CommandLongActions):
    def __init__(
        self,
        settings: LinkSettings,
        clock: Clock,
        tlog: TlogWriter | None = None,
        unix_time: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self.counters = LinkCounters()
        self._clock = clock
        self._tlog = tlog
        self._unix_time = unix_time
        self._mav = mavlink.MAVLink(
            None, srcSystem=settings.own_system, srcComponent=settings.own_component
        )
        self._mav.robust_parsing = True
        if settings.signing_key is not None:
            if len(settings.signing_key) != 32:
                raise LinkError(f"{settings.vehicle_id}: MAVLink signing key must be 32 bytes")
            sg = self._mav.signing
            sg.secret_key = settings.signing_key
            sg.sign_outgoing = True
            sg.link_id = 0
            sg.timestamp = signing_timestamp(unix_time())
            # a radio cannot sign what it injects (RADIO_STATUS); everything else must be signed
            sg.allow_unsigned_callback = lambda _mav, msg_id: (
                msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS
            )
            self._mav.check_signature = functools.partial(check_signature_first, self._mav)
        self._ep = make_endpoint(parse_url(settings.url), self._on_datagram)
        self._parse = parse_stream if self._ep.stream else parse_datagram
        self._ep.on_up = self._reconnected
        self._rx_seq: int | None = None  # the autopilot's last sequence number (gaps: losses)
        # the newest RADIO_STATUS a radio injected, and when (the clock) [s]
        self._radio: tuple[float, RadioStatus] | None = None
        self._drop_ema = 0.0  # share of recent setpoints dropped at the queue bound (~20 frames)
        self._tracker = StatusTracker(
            settings.vehicle_id, settings.flavour, settings.heartbeat_timeout
        )
        self._connected = asyncio.Event()
        self._failure = LinkFailure()
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._params: dict[str, asyncio.Future[float]] = {}
        self._t0 = clock.now()

    # -- lifecycle -------------------------------------------------------------------------
    async def open(self) -> None:
        """Bind the endpoint now (idempotent), e.g. to learn an OS-chosen port before run()."""
        if self._ep.is_open:
            return
        await self._ep.open()

    async def run(self) -> None:
        try:
            await self.open()
        except OSError as exc:
            # a port held by another process, a host not of this machine: the link cannot be;
            # wait_connected says so (the flight aborts before anything armed), the TaskGroup
            # goes on to that safe end instead of tearing down with a traceback
            self._failure.fail(self.settings, f"cannot open: {exc.strerror or exc}")
            return
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._ep.maintain(self._clock), name=f"{self.settings.vehicle_id}-ep")
                tg.create_task(self._heartbeats(), name=f"{self.settings.vehicle_id}-hb")
        finally:
            self._ep.close()

    def _reconnected(self) -> None:
        """A stream came (back) up: ask for a HEARTBEAT now rather than wait up to a second for
        the autopilot's next one (a short USB drop-out then costs no link-lost verdict), and our
        own, so its GCS-loss timer restarts at once."""
        self._send_heartbeat()
        self._send_command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT))

    def _send_heartbeat(self) -> None:
        self._send(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    async def _heartbeats(self) -> None:
        while True:
            self._send_heartbeat()
            self._refresh_connected()
            await self._clock.sleep(1.0)

    async def close(self) -> None:
        self._ep.close()
        if self._tlog is not None:
            self._tlog.flush()

    @property
    def local_port(self) -> int:
        return self._ep.local_port

    def traffic(self) -> LinkTraffic:
        c, e = self.counters, self._ep.stats
        return LinkTraffic(
            self.settings.vehicle_id, self.settings.url, c.rx_packets, c.rx_bad, c.rx_lost,
            c.tx_setpoints, e.tx_bytes, e.rx_bytes, e.tx_dropped_queue, self._ep.queue_bytes,
            e.connects, e.disconnects, radio_now(self._radio, self._clock.now()),
        )  # fmt: skip

    def endpoint_stats(self) -> EndpointStats:
        """Bytes each way, frames dropped at a full queue, (re)connections."""
        return self._ep.stats

    @property
    def queue_bytes(self) -> int:
        """What waits to be sent on the link now [B] (0 on UDP)."""
        return self._ep.queue_bytes

    def status(self) -> AutopilotStatus:
        self._refresh_connected()
        st = self._tracker.status
        if self._drop_ema > 1e-3:
            return replace(st, link_tx_drop_fraction=self._drop_ema)
        return st

    def _refresh_connected(self) -> None:
        if not self._tracker.refresh(self._clock.now()):
            self._connected.clear()

    async def wait_connected(self, within: float) -> None:
        try:
            await self._failure.wait_for(self._clock, self._connected, within)
        except ClockTimeout:
            raise LinkError(
                f"{self.settings.vehicle_id}: no HEARTBEAT from system {self.settings.target_system} "
                f"on {self.settings.url} within {within:g} s"
            ) from None
        for msg_id, hz in TELEMETRY_RATES_HZ.items():
            self._send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)

    # -- receive ---------------------------------------------------------------------------
    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            msgs = self._parse(self._mav, data)
        except Exception:
            self.counters.rx_bad += 1
            return
        for msg in msgs:
            self._on_message(msg, addr)

    def _on_message(self, msg: Any, addr: tuple[str, int]) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.counters.rx_bad += 1
            return
        if mtype == "RADIO_STATUS":
            # a radio's own report (SiK: system 51, component 68), not the autopilot's: not in its
            # sequence; taken unsigned with signing on, as ArduPilot takes it (the figures steer
            # nothing, they are recorded)
            self._radio = self._clock.now(), RadioStatus(
                0.0, int(msg.rssi), int(msg.remrssi), int(msg.txbuf),
                int(msg.noise), int(msg.remnoise), int(msg.rxerrors), int(msg.fixed),
            )  # fmt: skip
            return
        if self.settings.signing_key is not None and not getattr(msg, "_signed", False):
            self.counters.rx_bad += 1
            return
        if (
            msg.get_srcSystem() != self.settings.target_system
            or msg.get_srcComponent() != self.settings.target_component
        ):
            self.counters.rx_foreign += 1
            return
        self.counters.rx_packets += 1
        seq = int(msg.get_seq())
        if self._rx_seq is not None:
            self.counters.rx_lost += (seq - self._rx_seq - 1) % 256  # the sequence's gaps
        self._rx_seq = seq
        self._ep.follow(addr)
        if self._tlog is not None:
            self._tlog.write(self._unix_time(), bytes(msg.get_msgbuf()))
        now = self._clock.now()
        tr = self._tracker
        if mtype == "HEARTBEAT":
            tr.heartbeat(now, int(msg.base_mode), int(msg.custom_mode), int(msg.system_status))
            self._connected.set()
        elif mtype == "ATTITUDE":
            tr.attitude(now, msg.roll, msg.pitch, msg.yaw)
        elif mtype == "LOCAL_POSITION_NED":
            tr.local_position(msg.x, msg.y, msg.z)
        elif mtype == "EXTENDED_SYS_STATE":
            tr.extended_state(int(msg.landed_state))
        elif mtype == "SYS_STATUS":
            tr.sys_status(int(msg.battery_remaining), int(msg.voltage_battery))
        elif mtype == "STATUSTEXT":
            tr.statustext(str(msg.text))
        elif mtype == "COMMAND_ACK":
            fut = self._acks.get(int(msg.command))
            if fut is not None and not fut.done() and msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                fut.set_result(int(msg.result))
        elif mtype == "PARAM_VALUE":
            name = str(msg.param_id).rstrip("\x00")
            pf = self._params.get(name)
            if pf is not None and not pf.done():
                pf.set_result(
                    decode_param_value(
                        self.settings.flavour, float(msg.param_value), int(msg.param_type)
                    )
                )

    # -- send ------------------------------------------------------------------------------
    def _send(self, msg: Any) -> bool:
        mav = self._mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256  # as MAVLink.send() does: receivers count losses by seq
        if self._tlog is not None:
            self._tlog.write(self._unix_time(), buf)
        return self._ep.send(buf)

    def _time_boot_ms(self) -> int:
        return int((self._clock.now() - self._t0) * 1000) & 0xFFFFFFFF

    def _send_command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.counters.tx_commands += 1
        self._send(
            self._mav.command_long_encode(
                self.settings.target_system, self.settings.target_component, command, 0, *p
            )
        )

    async def command(self, command: int, *params: float) -> CommandResult:
        """COMMAND_LONG with retries until COMMAND_ACK (timeouts on the injected clock)."""
        if command in self._acks and not self._acks[command].done():
            return CommandResult(False, None, f"command {command} already in flight")
        loop = asyncio.get_running_loop()
        try:
            for _attempt in range(self.settings.command_retries):
                fut: asyncio.Future[int] = loop.create_future()
                self._acks[command] = fut
                self._send_command(command, *params)
                try:
                    result = await wait_for(self._clock, fut, self.settings.command_timeout)
                except ClockTimeout:
                    continue
                name = (
                    mavlink.enums["MAV_RESULT"][result].name
                    if result in mavlink.enums["MAV_RESULT"]
                    else str(result)
                )
                return CommandResult(result == mavlink.MAV_RESULT_ACCEPTED, result, name)
        finally:
            self._acks.pop(command, None)
        return CommandResult(
            False,
            None,
            f"no COMMAND_ACK after {self.settings.command_retries} attempts of {self.settings.command_timeout:g} s",
        )

    async def read_param(self, name: str) -> float | None:
        loop = asyncio.get_running_loop()
        for _attempt in range(self.settings.command_retries):
            fut: asyncio.Future[float] = loop.create_future()
            self._params[name] = fut
            self._send(
                self._mav.param_request_read_encode(
                    self.settings.target_system, self.settings.target_component, name.encode(), -1
                )
            )
            try:
                return await wait_for(self._clock, fut, self.settings.command_timeout)
            except ClockTimeout:
                continue
            finally:
                self._params.pop(name, None)
        return None

    def send_attitude_target(self, sp: AttitudeThrustSetpoint) -> None:
        """One SET_ATTITUDE_TARGET, on the wire first, then in the .tlog (the control cycle's hot
        path: packed here, the same bytes as pymavlink's encoder, without its message object)."""
        q = sp.q_ned_frd
        q0, q1, q2, q3 = q.tolist() if type(q) is np.ndarray else [float(x) for x in q]
        self.counters.tx_setpoints += 1
        buf = self._pack_attitude_target(self._time_boot_ms(), q0, q1, q2, q3, float(sp.thrust))
        self._mav.seq = (self._mav.seq + 1) % 256
        stats = self._ep.stats
        dropped_before = stats.tx_dropped_queue
        self._ep.send(buf)
        dropped = 1.0 if stats.tx_dropped_queue != dropped_before else 0.0
        self._drop_ema += SETPOINT_DROP_EMA * (dropped - self._drop_ema)
        if self._tlog is not None:
            self._tlog.write(self._unix_time(), buf)

    def _pack_attitude_target(
        self, time_boot_ms: int, q0: float, q1: float, q2: float, q3: float, thrust: float
    ) -> bytes:
        """SET_ATTITUDE_TARGET (body rates ignored) as pymavlink's MAVLink_message._pack makes it
        for this link's MAVLink object: MAVLink 2 header with its seq and ids, payload with the
        trailing zeros trimmed, CRC with the message's crc_extra, and the signature (link id,
        timestamp, SHA-256 of key + packet, the timestamp advanced) when signing is on."""
        mav = self._mav
        st = self.settings
        payload = _SAT_PAYLOAD.pack(
            time_boot_ms,
            q0,
            q1,
            q2,
            q3,
            0.0,
            0.0,
            0.0,
            thrust,
            st.target_system,
            st.target_component,
            ATTITUDE_TARGET_IGNORE_BODY_RATES,
        )
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        if plen != len(payload):
            payload = payload[:plen]
        signing = mav.signing
        sign = bool(signing.sign_outgoing)
        buf = (
            _V2_HEADER.pack(
                253,
                plen,
                mavlink.MAVLINK_IFLAG_SIGNED if sign else 0,
                0,
                mav.seq,
                mav.srcSystem,
                mav.srcComponent,
                _SAT_ID & 0xFFFF,
                _SAT_ID >> 16,
            )
            + payload
        )
        buf += _CRC.pack(_x25(buf))
        if sign:
            buf += _SIGN_HEAD.pack(signing.link_id, signing.timestamp)[:7]
            h = hashlib.new("sha256")
            h.update(signing.secret_key)
            h.update(buf)
            buf += h.digest()[:6]
            signing.timestamp += 1
        return buf

    def send_vision(self, position_ned: FloatArray, rpy_ned: tuple[float, float, float]) -> None:
        p = np.asarray(position_ned, dtype=float)
        usec = int((self._clock.now() - self._t0) * 1e6)
        self.counters.tx_vision += 1
        self._send(
            self._mav.vision_position_estimate_encode(
                usec,
                float(p[0]),
                float(p[1]),
                float(p[2]),
                rpy_ned[0],
                rpy_ned[1],
                rpy_ned[2],
                VISION_COVARIANCE,
                0,
            )
        )
