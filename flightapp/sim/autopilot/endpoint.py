"""The MAVLink endpoint of a mock autopilot: its links (codec, signing, message intervals), sending,
receiving and dispatch, the command protocol and the parameter protocol. What a message asks is
done by the Vehicle (vehicle.py); what is streamed is built in telemetry.py; inbound setpoints are
decoded in setpoints.py. Link faults (dropped traffic, reboot silence) are applied here.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock
from flightapp.mavlink.datagram import parse_datagram, parse_stream
from flightapp.mavlink.signing import check_signature_first, signing_timestamp
from flightapp.sim.autopilot import telemetry
from flightapp.sim.autopilot.config import AutopilotConfig, Counters
from flightapp.sim.autopilot.faults import DropLink, LoseFrames, VanishLink
from flightapp.sim.autopilot.params import ParamEncoding, decode_value, encode_value
from flightapp.sim.autopilot.setpoints import (
    AttitudeTarget,
    Ignored,
    Invalid,
    PositionTarget,
    VisionSample,
    decode_attitude_target,
    decode_position_target,
    decode_vision,
    finite,
)
from flightapp.sim.autopilot.stream_transport import AnyLink, PtySerialLink, make_transport
from flightapp.sim.autopilot.transport import Datagram, LineLoss, LinkConfig
from flightapp.sim.autopilot.vehicle import Vehicle
from flightapp.sim.truth import SenderGaps

log = logging.getLogger(__name__)

M = mavlink
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force

_RESULT_COUNTER = {
    M.MAV_RESULT_ACCEPTED: "cmd_accepted",
    M.MAV_RESULT_DENIED: "cmd_denied",
    M.MAV_RESULT_FAILED: "cmd_failed",
    M.MAV_RESULT_UNSUPPORTED: "cmd_unsupported",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "cmd_temporarily_rejected",
}


@dataclass(slots=True)
class SeqTrack:
    """One sender's sequence on one link: received frames, gaps, the last number."""

    last: int
    received: int = 1
    lost: int = 0


@dataclass(slots=True)
class LinkState:
    link: AnyLink
    tx: Any  # mavlink.MAVLink (encoder, seq, signing)
    rx: Any  # mavlink.MAVLink (parser)
    intervals: dict[int, float]
    next_due: dict[int, float]


class Endpoint:
    """The MAVLink face of one Vehicle. `reboot` is called for an accepted reboot command (after
    its ACK is on the wire)."""

    def __init__(
        self,
        config: AutopilotConfig,
        link_configs: list[LinkConfig],
        vehicle: Vehicle,
        clock: Clock,
        reboot: Callable[[float | None], None],
    ) -> None:
        self.config = config
        self.vehicle = vehicle
        self.flavour = vehicle.flavour
        self.params = vehicle.params
        self.clock = clock
        self.sysid = config.sysid
        self.compid = config.component_id
        self.counters = Counters()
        self.link_configs = link_configs
        self.rx_queue: asyncio.Queue[Datagram] = asyncio.Queue(maxsize=config.rx_queue_size)
        self.links: dict[str, LinkState] = {}
        self._reboot = reboot
        self._reboot_after_ack = False
        # link faults
        self.drop_in_until: float = -math.inf
        self.drop_out_until: float = -math.inf
        self._drop_links: set[str] | None = None  # None: all links
        # (link, sysid, compid) -> that sender's sequence as received (uplink losses)
        self.rx_seq: dict[tuple[str, int, int], SeqTrack] = {}

    # ------------------------------------------------------------------ links
    def make_link(self, cfg: LinkConfig) -> AnyLink:
        """A link feeding this endpoint's receive queue (a full queue drops, counted)."""
        return make_transport(cfg, self.rx_queue, self._queue_full)

    def _queue_full(self) -> None:
        self.counters.rx_dropped_queue_full += 1

    def add_link(self, index: int, link: AnyLink) -> None:
        tx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        rx.robust_parsing = True
        if self.config.signing_key is not None:
            self._setup_signing(tx, rx, index)
        cfg = link.config
        self.links[cfg.name] = LinkState(link, tx, rx, self._default_intervals(cfg), {})

    def reset_streams(self) -> None:
        """Message intervals back to the flavour's defaults (boot)."""
        for ls in self.links.values():
            ls.intervals = self._default_intervals(ls.link.config)
            ls.next_due = {}

    def _default_intervals(self, cfg: LinkConfig) -> dict[int, float]:
        if not cfg.telemetry:
            return {}
        return dict(self.flavour.default_intervals(cfg.name))

    def _setup_signing(self, tx: Any, rx: Any, link_id: int) -> None:
        key = self.config.signing_key
        if key is None or len(key) != 32:
            raise ValueError("signing_key must be 32 bytes")
        for m in (tx, rx):
            m.signing.secret_key = key
            m.signing.link_id = link_id
            m.signing.timestamp = signing_timestamp(time.time())
        tx.signing.sign_outgoing = True
        # as ArduPilot: only RADIO_STATUS is accepted unsigned once a key is set
        rx.signing.allow_unsigned_callback = lambda _mav, msg_id: (
            msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS
        )
        # signature before timestamp: pymavlink's order let one forged frame lock a GCS out
        rx.check_signature = functools.partial(check_signature_first, rx)
        # one replay memory for all links (as ArduPilot's signing streams, shared by its channels):
        # a signed command captured on one link must not be accepted again on another
        for ls in self.links.values():
            rx.signing.stream_timestamps = ls.rx.signing.stream_timestamps
            break

    # ------------------------------------------------------------------ link faults
    def drop(self, fault: DropLink) -> None:
        until = math.inf if fault.duration_s is None else self.clock.now() + fault.duration_s
        self._drop_links = None if fault.link is None else {fault.link}
        if fault.direction in ("in", "both"):
            self.drop_in_until = until
        if fault.direction in ("out", "both"):
            self.drop_out_until = until

    def vanish(self, fault: VanishLink) -> None:
        ls = self.links.get(fault.link)
        if ls is None:
            raise ValueError(f"sys {self.sysid}: no link {fault.link!r} to vanish")
        seconds = math.inf if fault.duration_s is None else fault.duration_s
        if isinstance(ls.link, PtySerialLink):
            ls.link.vanish(seconds)
        else:  # a network link cannot unplug: its traffic stops both ways
            self.drop(DropLink("both", fault.link, fault.duration_s))

    def lose(self, fault: LoseFrames) -> None:
        ls = self.links.get(fault.link)
        if ls is None:
            raise ValueError(f"sys {self.sysid}: no link {fault.link!r} to lose frames on")
        p = fault.probability
        up = p if fault.direction in ("in", "both") else 0.0
        down = p if fault.direction in ("out", "both") else 0.0
        until = math.inf if fault.duration_s is None else self.clock.now() + fault.duration_s
        ls.link.set_loss(LineLoss(up, down, until, random.Random(fault.seed), self.clock.now))

    def uplink_gaps(self) -> tuple[SenderGaps, ...]:
        return tuple(
            SenderGaps(link, sysid, compid, t.received, t.lost)
            for (link, sysid, compid), t in sorted(self.rx_seq.items())
        )

    def _count_seq(self, link: str, msg: Any) -> None:
        """A sender's sequence gaps on this link, as PX4's receiver counts them per component
        (MavlinkReceiver::update_rx_stats; modulo 256, where PX4's wrap case counts one short)."""
        key = (link, int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        seq = int(msg.get_seq())
        t = self.rx_seq.get(key)
        if t is None:
            self.rx_seq[key] = SeqTrack(seq)
            return
        t.lost += (seq - t.last - 1) % 256
        t.received += 1
        t.last = seq

    def clear_drops(self) -> None:
        self.drop_in_until = self.drop_out_until = -math.inf
        self._drop_links = None

    def _link_dropped(self, name: str, until: float) -> bool:
        now = self.clock.now()
        if now < self.vehicle.rebooting_until:
            return True
        if now >= until:
            return False
        return self._drop_links is None or name in self._drop_links

    # ------------------------------------------------------------------ tx
    def send(self, link_name: str, msg: Any) -> None:
        ls = self.links.get(link_name)
        if ls is None:
            return
        if self._link_dropped(link_name, self.drop_out_until):
            self.counters.tx_dropped_fault += 1
            return
        buf = msg.pack(ls.tx)
        ls.tx.seq = (ls.tx.seq + 1) % 256
        ls.link.send(bytes(buf))
        self.counters.tx_messages += 1

    def send_all(self, msg: Any) -> None:
        for name in self.links:
            self.send(name, msg)

    def statustext(self, severity: int, text: str) -> None:
        log.info("sys %d STATUSTEXT[%d]: %s", self.sysid, severity, text)
        if not self.links:
            return
        enc = next(iter(self.links.values())).tx
        self.send_all(enc.statustext_encode(severity, text.encode()[:50]))

    def send_message(self, link: str, msg_id: int) -> bool:
        msg = telemetry.build(self.links[link].tx, msg_id, self.vehicle)
        if msg is None:
            return False
        self.send(link, msg)
        return True

    async def telemetry_loop(self, name: str) -> None:
        while True:
            now = self.clock.now()
            ls = self.links[name]
            if now >= self.vehicle.rebooting_until:
                for msg_id, interval in list(ls.intervals.items()):
                    due = ls.next_due.get(msg_id, now)
                    if now >= due:
                        self.send_message(name, msg_id)
                        # keep the phase, but never burst to catch up
                        ls.next_due[msg_id] = max(due + interval, now + 0.5 * interval)
            wake = min(ls.next_due.values(), default=now + self.config.telemetry_poll_s)
            await self.clock.sleep_until(min(wake, now + self.config.telemetry_poll_s))

    # ------------------------------------------------------------------ rx
    async def rx_loop(self) -> None:
        while True:
            dg = await self.rx_queue.get()
            self.counters.rx_datagrams += 1
            if dg.link not in self.links:
                continue
            if self._link_dropped(dg.link, self.drop_in_until):
                self.counters.rx_dropped_fault += 1
                continue
            self.handle_datagram(dg.link, dg.data, dg.addr)

    def handle_datagram(self, link: str, data: bytes, addr: tuple[str, int]) -> None:
        """Decode one datagram (or a chunk of a stream link) and handle its messages. Never raises."""
        ls = self.links[link]
        try:
            msgs = (parse_stream if ls.link.stream else parse_datagram)(ls.rx, data)
        except Exception as exc:  # robust parsing should not raise; count if it does
            self.counters.rx_bad_data += 1
            log.debug("sys %d: undecodable datagram (%s)", self.sysid, exc)
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason.lower():
                    self.counters.rx_bad_signature += 1
                    log.debug("sys %d: rejected unsigned/badly signed packet", self.sysid)
                else:
                    self.counters.rx_bad_data += 1
                    log.debug("sys %d: bad data: %s", self.sysid, reason)
                continue
            self.counters.rx_messages += 1
            self._count_seq(link, msg)
            ls.link.heard(addr)
            try:
                self._dispatch(link, msg)
            except Exception:
                self.counters.handler_errors += 1
                log.exception("sys %d: error handling %s", self.sysid, msg.get_type())

    def _for_me(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.sysid) and (
            target_component is None or target_component in (0, self.compid)
        )
        if not ok:
            self.counters.rx_wrong_target += 1
        return ok

    def _dispatch(self, link: str, msg: Any) -> None:
        t = msg.get_type()
        v = self.vehicle
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_command(link, msg)
        elif t == "SET_MODE":
            if self._for_me(msg.target_system):
                self._handle_set_mode_msg(link, msg)
        elif t == "SET_ATTITUDE_TARGET":
            if self._for_me(msg.target_system, msg.target_component):
                att = decode_attitude_target(
                    msg, v.attitude_target, lambda: v.port.truth().attitude, v.now
                )
                if not isinstance(att, AttitudeTarget):
                    self._refused(att)
                elif not v.attitude_setpoint(att):
                    self.counters.rx_ignored += 1
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(msg.target_system, msg.target_component):
                pos = decode_position_target(msg, v.now)
                if not isinstance(pos, PositionTarget):
                    self._refused(pos)
                elif not v.position_setpoint(pos):
                    self.counters.rx_ignored += 1
        elif t in ("VISION_POSITION_ESTIMATE", "ATT_POS_MOCAP", "ODOMETRY"):
            sample = decode_vision(msg)
            if not isinstance(sample, VisionSample):
                self._refused(sample)
            elif not v.uses_vision():
                self.counters.rx_ignored += 1
            else:
                v.vision(sample)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                enc = self.links[link].tx
                now_ns = int((v.now - v.boot_time) * 1e9)
                self.send(link, enc.timesync_encode(now_ns, msg.ts1))
        elif t == "PARAM_REQUEST_LIST":
            if self._for_me(msg.target_system, msg.target_component):
                for i in range(len(self.params)):
                    self._send_param(link, i, broadcast=False)
        elif t == "PARAM_REQUEST_READ":
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_param_read(link, msg)
        elif t == "PARAM_SET":
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_param_set(link, msg)
        elif t == "REQUEST_DATA_STREAM":
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_request_data_stream(link, msg)
        elif t == "HEARTBEAT":
            # partner bookkeeping is done by the link (heard()); the vehicle's GCS failsafe
            # watches the heartbeats of the ground station's system id only
            v.gcs_heartbeat(msg.get_srcSystem())
        else:
            self.counters.rx_ignored += 1

    def _refused(self, refusal: Invalid | Ignored) -> None:
        """Count a decoder's refusal."""
        if isinstance(refusal, Invalid):
            self.counters.rx_invalid_values += 1
        else:
            self.counters.rx_ignored += 1

    # ------------------------------------------------------------------ commands
    def _ack(self, link: str, msg: Any, command: int, result: int) -> None:
        name = _RESULT_COUNTER.get(result, "cmd_failed")
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        enc = self.links[link].tx
        self.send(
            link,
            enc.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )

    def _handle_command(self, link: str, msg: Any) -> None:
        if msg.get_type() == "COMMAND_INT":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._reboot_after_ack = False
        result = self.command(link, int(msg.command), [float(v) for v in p])
        self._ack(link, msg, int(msg.command), result)
        if self._reboot_after_ack:
            self._reboot_after_ack = False
            self._reboot(None)

    def command(self, link: str, cmd: int, p: list[float]) -> int:
        """Execute a MAV_CMD; returns the MAV_RESULT for the ACK."""
        v = self.vehicle
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not finite(p[0]):
                self.counters.rx_invalid_values += 1
                return int(M.MAV_RESULT_DENIED)
            # unused params may be NaN (MAVSDK sends NaN): NaN param2 = not forced
            force = finite(p[1]) and round(p[1]) == FORCE_MAGIC
            if round(p[0]) == 1:
                return v.arm(force)
            if round(p[0]) == 0:
                return v.disarm(force)
            self.counters.rx_invalid_values += 1
            return int(M.MAV_RESULT_DENIED)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not finite(p[0], p[1]):
                self.counters.rx_invalid_values += 1
                return int(M.MAV_RESULT_DENIED)
            sub = int(p[2]) if finite(p[2]) else 0
            mode = self.flavour.mode_from_command(int(p[0]), int(p[1]), sub)
            if mode is None:
                return int(self.flavour.mode_refused_result)
            return v.request_mode(mode)
        if cmd == M.MAV_CMD_NAV_LAND:
            return v.request_mode(self.flavour.land_mode())
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return v.request_mode(self.flavour.rtl_mode())
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return v.request_mode(self.flavour.hold_mode())
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return v.takeoff(p[6])
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, p[0], p[1])
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            if not finite(p[0]) or int(p[0]) not in telemetry.STREAMABLE:
                return int(M.MAV_RESULT_UNSUPPORTED if finite(p[0]) else M.MAV_RESULT_DENIED)
            return int(
                M.MAV_RESULT_ACCEPTED if self.send_message(link, int(p[0])) else M.MAV_RESULT_FAILED
            )
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_message(link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return int(M.MAV_RESULT_ACCEPTED)
        if cmd == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if not finite(p[0]) or round(p[0]) != 1:
                return int(M.MAV_RESULT_UNSUPPORTED)
            if v.armed:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Reboot denied: vehicle armed")
                return int(M.MAV_RESULT_DENIED)
            self._reboot_after_ack = True  # ack first (on the wire before the link goes silent)
            return int(M.MAV_RESULT_ACCEPTED)
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if finite(p[0]) and p[0] > 0.5:
                v.disarm_now("flight termination")
            return int(M.MAV_RESULT_ACCEPTED)
        return int(M.MAV_RESULT_UNSUPPORTED)

    def _set_interval(self, link: str, msg_id_f: float, interval_us: float) -> int:
        if not finite(msg_id_f, interval_us):
            self.counters.rx_invalid_values += 1
            return int(M.MAV_RESULT_DENIED)
        msg_id = int(msg_id_f)
        if msg_id not in telemetry.STREAMABLE:
            return int(M.MAV_RESULT_UNSUPPORTED)
        ls = self.links[link]
        if interval_us < -0.5:  # -1: disable
            ls.intervals.pop(msg_id, None)
            ls.next_due.pop(msg_id, None)
        elif interval_us < 0.5:  # 0: default
            default = self._default_intervals(ls.link.config).get(msg_id)
            if default is None:
                ls.intervals.pop(msg_id, None)
            else:
                ls.intervals[msg_id] = default
        else:
            ls.intervals[msg_id] = max(interval_us * 1e-6, 0.002)  # cap at 500 Hz
            ls.next_due[msg_id] = self.clock.now()
        return int(M.MAV_RESULT_ACCEPTED)

    def _handle_request_data_stream(self, link: str, msg: Any) -> None:
        """Legacy REQUEST_DATA_STREAM (MAVProxy, ArduPilot's SRx_ stream groups)."""
        groups = telemetry.DATA_STREAM_GROUPS
        ids: tuple[int, ...]
        if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
            ids = tuple(i for g in groups.values() for i in g)
        else:
            ids = groups.get(msg.req_stream_id, ())
        if not ids:
            self.counters.rx_ignored += 1
            return
        for i in ids:
            us = (
                -1.0
                if not msg.start_stop or msg.req_message_rate == 0
                else (1e6 / msg.req_message_rate)
            )
            self._set_interval(link, float(i), us)

    def _handle_set_mode_msg(self, link: str, msg: Any) -> None:
        mode = self.flavour.mode_from_command(int(msg.base_mode), int(msg.custom_mode), -1)
        result = (
            self.vehicle.request_mode(mode)
            if mode is not None
            else int(self.flavour.mode_refused_result)
        )
        self._ack(link, msg, self.flavour.set_mode_ack_command, result)

    # ------------------------------------------------------------------ params
    def _send_param(self, link: str, index: int, broadcast: bool) -> None:
        name = self.params.name_at(index)
        if name is None:
            return
        d = self.params.definition(name)
        enc = self.links[link].tx
        value = encode_value(self.params.get(name), d.type, self.flavour.param_encoding)
        msg = enc.param_value_encode(name.encode(), value, d.type, len(self.params), index)
        if broadcast:
            self.send_all(msg)
        else:
            self.send(link, msg)

    def _handle_param_read(self, link: str, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            if self.params.name_at(int(msg.param_index)) is None:
                self.counters.unknown_param += 1
                return
            self._send_param(link, int(msg.param_index), broadcast=False)
        elif name in self.params:
            self._send_param(link, self.params.index(name), broadcast=False)
        else:
            self.counters.unknown_param += 1
            log.debug("sys %d: PARAM_REQUEST_READ of unknown %r", self.sysid, name)

    def _handle_param_set(self, link: str, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if name not in self.params:
            self.counters.unknown_param += 1  # both autopilots stay silent
            log.debug("sys %d: PARAM_SET of unknown %r", self.sysid, name)
            return
        d = self.params.definition(name)
        try:
            value = decode_value(float(msg.param_value), d.type, self.flavour.param_encoding)
            if self.flavour.param_encoding is ParamEncoding.BYTEWISE and not finite(value):
                raise ValueError("non-finite")
            self.params.set(name, value)
        except (ValueError, OverflowError):
            self.counters.rx_invalid_values += 1
        # the current value is sent back in any case (that is how a client sees a refusal)
        self._send_param(link, self.params.index(name), broadcast=True)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]
