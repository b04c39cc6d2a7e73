"""MockAutopilot: one MAVLink 2 endpoint over UDP that behaves like a PX4 or ArduPilot copter.

Concerns, one asyncio task each (started and cancelled together in a TaskGroup):
- rx: decode datagrams from the bounded receive queue and handle them;
- telemetry, one per link: HEARTBEAT and the message streams at their intervals;
- control: the mock's own loops on the injected clock (timeouts, failsafes, land/hold/take-off
  controllers, battery), writing ActuatorCommand to the VehiclePort.
All timing runs on the injected Clock. Physics stepping is not done here.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import time
from dataclasses import dataclass, field, fields
from types import TracebackType
from typing import Any, Literal

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock
from flightapp.frames import (
    FLU_TO_FRD,
    enu_to_ned,
    euler_zyx_from_rot,
    ned_to_enu,
    quat_to_rot,
    rot_enu_flu_to_ned_frd,
    rot_ned_frd_to_enu_flu,
    rot_to_quat,
    thrust_dir_yaw_to_rot,
)
from flightapp.sim.autopilot.faults import (
    DropLink,
    Fault,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
)
from flightapp.sim.autopilot.flavour import Behaviour, Flavour, Mode
from flightapp.sim.autopilot.params import ParamEncoding, ParamStore, decode_value, encode_value
from flightapp.sim.autopilot.transport import Datagram, LinkConfig, UdpLink
from flightapp.sim.free_vehicle import level_with_yaw
from flightapp.sim.interfaces import ActuatorCommand, FloatArray, VehiclePort, VehicleTruth

log = logging.getLogger(__name__)

GRAVITY = 9.81
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
M = mavlink

# SET_ATTITUDE_TARGET type_mask bits
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128


@dataclass(frozen=True, slots=True)
class BatteryConfig:
    cells: int = 4
    capacity_mah: float = 5000.0
    v_empty_cell: float = 3.5
    v_full_cell: float = 4.2
    internal_resistance_ohm: float = 0.02
    idle_current_a: float = 0.5  # avionics
    amps_per_newton: float = 1.0  # thrust -> current
    initial_remaining: float = 1.0


HOVER_LEARN_TAU_S = 2.0  # time constant of the learned hover throttle [s]
HOVER_LEARN_MAX_VZ = 0.3  # learn only while nearly level in height [m/s]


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


@dataclass(slots=True)
class VisionEstimate:
    t: float  # clock time received
    position_ned: FloatArray
    velocity_ned: FloatArray
    q_ned_frd: FloatArray | None
    has_velocity_input: bool
    t_sample: float | None = None  # the sender's timestamp [s], if it sent one


@dataclass(slots=True)
class AttitudeTarget:
    t: float
    R_enu_flu: FloatArray  # desired attitude (world side)
    thrust: float  # as sent (flavour decides its meaning)
    rates_frd: FloatArray
    type_mask: int


@dataclass(slots=True)
class PositionTarget:
    t: float
    position_enu: FloatArray | None
    velocity_enu: FloatArray | None
    yaw_enu: float | None


@dataclass(slots=True)
class LinkState:
    link: UdpLink
    tx: Any  # mavlink.MAVLink (encoder, seq, signing)
    rx: Any  # mavlink.MAVLink (parser)
    intervals: dict[int, float]
    next_due: dict[int, float]


_RESULT_COUNTER = {
    M.MAV_RESULT_ACCEPTED: "cmd_accepted",
    M.MAV_RESULT_DENIED: "cmd_denied",
    M.MAV_RESULT_FAILED: "cmd_failed",
    M.MAV_RESULT_UNSUPPORTED: "cmd_unsupported",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "cmd_temporarily_rejected",
}

STREAMABLE = (
    M.MAVLINK_MSG_ID_HEARTBEAT,
    M.MAVLINK_MSG_ID_SYS_STATUS,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAVLINK_MSG_ID_HOME_POSITION,
)


def _finite(*vals: float) -> bool:
    return all(math.isfinite(float(v)) for v in vals)


def _signing_timestamp() -> int:
    # MAVLink 2 signing timestamp: 10 us units since 2015-01-01 (protocol data, not timing)
    return int((time.time() - 1420070400) * 1e5)


class MockAutopilot:
    """`async with MockAutopilot(config, port, clock) as ap:` runs it in the background;
    or `await ap.run()` inside your own TaskGroup (cancel to stop)."""

    def __init__(self, config: AutopilotConfig, port: VehiclePort, clock: Clock) -> None:
        from flightapp.sim.autopilot.ardupilot import ArduPilotFlavour
        from flightapp.sim.autopilot.px4 import Px4Flavour
        from flightapp.sim.autopilot.transport import ardupilot_sitl_links, px4_sitl_links

        self.config = config
        self.port = port
        self.clock = clock
        self.flavour: Flavour = Px4Flavour() if config.flavour == "px4" else ArduPilotFlavour()
        if config.links is not None:
            self._link_configs = list(config.links)
        elif config.flavour == "px4":
            self._link_configs = px4_sitl_links(config.instance)
        else:
            self._link_configs = ardupilot_sitl_links(config.instance)
        self.sysid = config.sysid
        self.compid = config.component_id
        self.params = ParamStore(self.flavour.params(self.sysid), config.params)
        self.counters = Counters()
        self._rx_queue: asyncio.Queue[Datagram] = asyncio.Queue(maxsize=config.rx_queue_size)
        self._links: dict[str, LinkState] = {}
        self._runner: asyncio.Task[None] | None = None
        self._started = asyncio.Event()
        # faults
        self.drop_in_until: float = -math.inf
        self.drop_out_until: float = -math.inf
        self._drop_links: set[str] | None = None  # None: all links
        self.refuse_arming: RefuseArming | None = None
        self.reject_offboard = False
        self.rc_present = False  # a pilot (RC) link, set by a pilot takeover
        self.rebooting_until: float = -math.inf
        self.reboot_count = 0
        self._reboot_after_ack = False
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        now = self.clock.now()
        self.boot_time = now
        self.armed = False
        self.mode: Mode = self.flavour.initial_mode()
        self.mode_entered_at = now
        self.in_failsafe = False
        self.failsafe_action_at: float | None = None
        self.estimate: VisionEstimate | None = None
        self.attitude_target: AttitudeTarget | None = None
        self.position_target: PositionTarget | None = None
        self.setpoint_times: list[float] = []  # recent offboard setpoint arrival times
        self.last_setpoint_kind: Literal["attitude", "pv"] | None = None
        self.home_enu: FloatArray | None = None
        self.armed_at: float | None = None
        self.took_off = False
        self.ground_since: float | None = None
        self._hold_point_enu: FloatArray | None = None
        self._takeoff_target_z: float | None = None
        self._hold_yaw_enu = 0.0
        self._vz_integral = 0.0
        self._hover_learned: float | None = None  # the hover-thrust estimate learned in flight
        self.last_gcs_heartbeat: float | None = None
        self._last_control_t: float | None = None
        self._rate_att_enu: FloatArray | None = None
        self.battery_consumed_mah = (1.0 - self.config.battery.initial_remaining) * (
            self.config.battery.capacity_mah
        )
        self.battery_current_a = 0.0
        self.last_cmd = ActuatorCommand(False, np.eye(3), 0.0)
        for ls in self._links.values():
            ls.intervals = self._default_intervals(ls.link.config)
            ls.next_due = {}

    def _default_intervals(self, cfg: LinkConfig) -> dict[int, float]:
        if not cfg.telemetry:
            return {}
        return dict(self.flavour.default_intervals(cfg.name))

    @property
    def now(self) -> float:
        return self.clock.now()

    @property
    def landed(self) -> bool:
        return self.port.truth().on_ground

    def estimate_valid(self) -> bool:
        e = self.estimate
        return e is not None and self.now - e.t <= self.config.vision_timeout_s

    def battery_remaining(self) -> float:
        b = self.config.battery
        return max(0.0, min(1.0, 1.0 - self.battery_consumed_mah / b.capacity_mah))

    def battery_voltage(self) -> float:
        b = self.config.battery
        cell = b.v_empty_cell + (b.v_full_cell - b.v_empty_cell) * self.battery_remaining()
        return b.cells * cell - b.internal_resistance_ohm * self.battery_current_a

    def link_port(self, name: str) -> int:
        """Local UDP port a link is bound to (after start)."""
        return self._links[name].link.local_port

    def link_names(self) -> list[str]:
        return [c.name for c in self._link_configs]

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> MockAutopilot:
        self._runner = asyncio.create_task(self.run(), name=f"autopilot-{self.sysid}")
        started = asyncio.create_task(self._started.wait())
        done, _ = await asyncio.wait({self._runner, started}, return_when=asyncio.FIRST_COMPLETED)
        if self._runner in done:
            started.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await started
            self._runner.result()  # raises the start-up error
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def stop(self) -> None:
        if self._runner is not None:
            self._runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._runner
            self._runner = None

    async def run(self) -> None:
        """Open the links and run until cancelled; sockets are closed on the way out."""
        try:
            for i, cfg in enumerate(self._link_configs):
                link = UdpLink(cfg, self._rx_queue)
                await link.open()
                tx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
                rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
                rx.robust_parsing = True
                if self.config.signing_key is not None:
                    self._setup_signing(tx, rx, i)
                self._links[cfg.name] = LinkState(link, tx, rx, self._default_intervals(cfg), {})
            self._reset_state()
            self._started.set()
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._rx_loop(), name="ap-rx")
                tg.create_task(self._control_loop(), name="ap-control")
                for name in self._links:
                    tg.create_task(self._telemetry_loop(name), name=f"ap-tm-{name}")
        finally:
            self.port.command(ActuatorCommand(False, self.last_cmd.attitude, 0.0))
            for ls in self._links.values():
                ls.link.close()
            self._links.clear()
            self._started.clear()

    def attach_offline_links(self) -> None:
        """Set up the links' codecs without sockets (for feeding handle_datagram directly in
        tests and fuzzers; nothing is sent)."""
        for i, cfg in enumerate(self._link_configs):
            tx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            rx.robust_parsing = True
            if self.config.signing_key is not None:
                self._setup_signing(tx, rx, i)
            link = UdpLink(cfg, self._rx_queue)
            self._links[cfg.name] = LinkState(link, tx, rx, self._default_intervals(cfg), {})

    def _setup_signing(self, tx: Any, rx: Any, link_id: int) -> None:
        key = self.config.signing_key
        if key is None or len(key) != 32:
            raise ValueError("signing_key must be 32 bytes")
        for m in (tx, rx):
            m.signing.secret_key = key
            m.signing.link_id = link_id
            m.signing.timestamp = _signing_timestamp()
        tx.signing.sign_outgoing = True
        # as ArduPilot: only RADIO_STATUS is accepted unsigned once a key is set
        rx.signing.allow_unsigned_callback = lambda _mav, msg_id: (
            msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS
        )
        # signature before timestamp: pymavlink's order let one forged frame lock a GCS out
        from flightapp.links.pymavlink_link import check_signature_first

        rx.check_signature = functools.partial(check_signature_first, rx)
        # one replay memory for all links (as ArduPilot's signing streams, shared by its channels):
        # a signed command captured on one link must not be accepted again on another
        for ls in self._links.values():
            rx.signing.stream_timestamps = ls.rx.signing.stream_timestamps
            break

    # ------------------------------------------------------------------ faults
    def inject(self, fault: Fault) -> None:
        now = self.now
        if isinstance(fault, DropLink):
            until = math.inf if fault.duration_s is None else now + fault.duration_s
            self._drop_links = None if fault.link is None else {fault.link}
            if fault.direction in ("in", "both"):
                self.drop_in_until = until
            if fault.direction in ("out", "both"):
                self.drop_out_until = until
        elif isinstance(fault, RefuseArming):
            self.refuse_arming = fault
        elif isinstance(fault, RejectOffboard):
            self.reject_offboard = fault.enabled
        elif isinstance(fault, PilotTakeover):
            self.rc_present = True
            if self.armed:
                self.set_mode(self.flavour.pilot_mode(), "pilot takeover")
        elif isinstance(fault, Reboot):
            self.reboot(fault.duration_s)
        else:  # pragma: no cover - exhaustive
            raise TypeError(f"unknown fault {fault!r}")
        log.info("sys %d: fault injected: %s", self.sysid, fault)

    def clear_faults(self) -> None:
        self.drop_in_until = self.drop_out_until = -math.inf
        self._drop_links = None
        self.refuse_arming = None
        self.reject_offboard = False

    def reboot(self, duration_s: float | None = None) -> None:
        d = self.config.reboot_duration_s if duration_s is None else duration_s
        self.rebooting_until = self.now + d
        self.reboot_count += 1
        self._reset_state()
        self.port.command(ActuatorCommand(False, self.last_cmd.attitude, 0.0))
        log.info("sys %d: rebooting for %.1f s", self.sysid, d)

    def _link_dropped(self, name: str, until: float) -> bool:
        if self.now < self.rebooting_until:
            return True
        if self.now >= until:
            return False
        return self._drop_links is None or name in self._drop_links

    # ------------------------------------------------------------------ tx
    def send(self, link_name: str, msg: Any) -> None:
        ls = self._links.get(link_name)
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
        for name in self._links:
            self.send(name, msg)

    def statustext(self, severity: int, text: str) -> None:
        log.info("sys %d STATUSTEXT[%d]: %s", self.sysid, severity, text)
        if not self._links:
            return
        enc = next(iter(self._links.values())).tx
        self.send_all(enc.statustext_encode(severity, text.encode()[:50]))

    def time_boot_ms(self) -> int:
        return int(max(0.0, self.now - self.boot_time) * 1000) & 0xFFFFFFFF

    # ------------------------------------------------------------------ telemetry
    async def _telemetry_loop(self, name: str) -> None:
        while True:
            now = self.now
            ls = self._links[name]
            if now >= self.rebooting_until:
                for msg_id, interval in list(ls.intervals.items()):
                    due = ls.next_due.get(msg_id, now)
                    if now >= due:
                        self._send_message(name, msg_id)
                        # keep the phase, but never burst to catch up
                        ls.next_due[msg_id] = max(due + interval, now + 0.5 * interval)
            wake = min(ls.next_due.values(), default=now + self.config.telemetry_poll_s)
            await self.clock.sleep_until(min(wake, now + self.config.telemetry_poll_s))

    def _send_message(self, link: str, msg_id: int) -> bool:
        enc = self._links[link].tx
        msg = self._build(enc, msg_id)
        if msg is None:
            return False
        self.send(link, msg)
        return True

    def _build(self, enc: Any, msg_id: int) -> Any | None:
        tr = self.port.truth()
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return enc.heartbeat_encode(
                self.flavour.mav_type,
                self.flavour.mav_autopilot,
                self.flavour.base_mode(self.mode, self.armed),
                self.mode.custom_mode,
                self.flavour.system_status(self),
            )
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            r_ned_frd = rot_enu_flu_to_ned_frd(tr.attitude)
            roll, pitch, yaw = euler_zyx_from_rot(r_ned_frd)
            w = FLU_TO_FRD @ tr.angular_rate_body
            return enc.attitude_encode(self.time_boot_ms(), roll, pitch, yaw, *map(float, w))
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = rot_to_quat(rot_enu_flu_to_ned_frd(tr.attitude))
            w = FLU_TO_FRD @ tr.angular_rate_body
            return enc.attitude_quaternion_encode(
                self.time_boot_ms(), *map(float, q), *map(float, w)
            )
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if not self.estimate_valid() or self.estimate is None:
                return None  # no estimate: nothing to report (not ground truth)
            e = self.estimate
            return enc.local_position_ned_encode(
                self.time_boot_ms(), *map(float, e.position_ned), *map(float, e.velocity_ned)
            )
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (
                M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
                | M.MAV_SYS_STATUS_SENSOR_BATTERY
                | M.MAV_SYS_STATUS_PREARM_CHECK
            )
            health = sensors
            if not self.estimate_valid():
                health &= ~M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            if self.flavour.arm_refusal(self) is not None:
                health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
            return enc.sys_status_encode(
                sensors,
                sensors,
                health,
                200,
                int(self.battery_voltage() * 1000),
                int(self.battery_current_a * 100),
                int(self.battery_remaining() * 100),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            cells = self.config.battery.cells
            v_cell_mv = int(self.battery_voltage() / cells * 1000)
            voltages = [v_cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
            return enc.battery_status_encode(
                0,
                M.MAV_BATTERY_FUNCTION_ALL,
                M.MAV_BATTERY_TYPE_LIPO,
                32767,
                voltages,
                int(self.battery_current_a * 100),
                int(self.battery_consumed_mah),
                -1,
                int(self.battery_remaining() * 100),
            )
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if tr.on_ground:
                ls_ = M.MAV_LANDED_STATE_ON_GROUND
            elif self.mode.behaviour is Behaviour.LAND and self.armed:
                ls_ = M.MAV_LANDED_STATE_LANDING
            elif self.mode.behaviour is Behaviour.TAKEOFF and self.armed:
                ls_ = M.MAV_LANDED_STATE_TAKEOFF
            else:
                ls_ = M.MAV_LANDED_STATE_IN_AIR
            return enc.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, ls_)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return enc.autopilot_version_encode(
                self.flavour.capabilities,
                self.flavour.flight_sw_version,
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                self.flavour.vendor_id,
                self.flavour.product_id,
                0x4D4F434B0000 + self.sysid,  # "MOCK" + sysid
            )
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            if self.home_enu is None:
                return None
            h = enu_to_ned(self.home_enu)
            return enc.home_position_encode(0, 0, 0, *map(float, h), [1.0, 0, 0, 0], 0, 0, 0)
        return None

    # ------------------------------------------------------------------ rx
    async def _rx_loop(self) -> None:
        while True:
            dg = await self._rx_queue.get()
            self.counters.rx_datagrams += 1
            ls = self._links.get(dg.link)
            if ls is None:
                continue
            if self._link_dropped(dg.link, self.drop_in_until):
                self.counters.rx_dropped_fault += 1
                continue
            self.handle_datagram(dg.link, dg.data, dg.addr)

    def handle_datagram(self, link: str, data: bytes, addr: tuple[str, int]) -> None:
        """Decode one datagram and handle its messages. Never raises."""
        ls = self._links[link]
        parser = ls.rx
        # UDP: a datagram holds whole packets; start every datagram with a clean parser
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = M.HEADER_LEN_V1 + 2
        try:
            msgs = parser.parse_buffer(data) or []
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
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_me(msg.target_system, msg.target_component):
                return
            self._handle_command(link, msg)
        elif t == "SET_MODE":
            if self._for_me(msg.target_system):
                self._handle_set_mode_msg(link, msg)
        elif t == "SET_ATTITUDE_TARGET":
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_attitude_target(msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(msg.target_system, msg.target_component):
                self._handle_position_target(msg)
        elif t in ("VISION_POSITION_ESTIMATE", "ATT_POS_MOCAP", "ODOMETRY"):
            self._handle_vision(t, msg)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                enc = self._links[link].tx
                now_ns = int((self.now - self.boot_time) * 1e9)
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
            # partner bookkeeping is done by the link (heard()); the GCS failsafe watches the
            # heartbeats of the ground station's system id only (ArduPilot: SYSID_MYGCS)
            if msg.get_srcSystem() == self.flavour.gcs_system_id(self):
                self.last_gcs_heartbeat = self.now
        else:
            self.counters.rx_ignored += 1

    # ------------------------------------------------------------------ commands
    def _ack(self, link: str, msg: Any, command: int, result: int) -> None:
        setattr(
            self.counters,
            _RESULT_COUNTER.get(result, "cmd_failed"),
            getattr(self.counters, _RESULT_COUNTER.get(result, "cmd_failed")) + 1,
        )
        enc = self._links[link].tx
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
            self.reboot(None)

    def command(self, link: str, cmd: int, p: list[float]) -> int:
        """Execute a MAV_CMD; returns the MAV_RESULT for the ACK."""
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _finite(p[0]):
                self.counters.rx_invalid_values += 1
                return int(M.MAV_RESULT_DENIED)
            # unused params may be NaN (MAVSDK sends NaN): NaN param2 = not forced
            force = _finite(p[1]) and round(p[1]) == FORCE_MAGIC
            if round(p[0]) == 1:
                return self.arm(force)
            if round(p[0]) == 0:
                return self.disarm(force)
            self.counters.rx_invalid_values += 1
            return int(M.MAV_RESULT_DENIED)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                self.counters.rx_invalid_values += 1
                return int(M.MAV_RESULT_DENIED)
            sub = int(p[2]) if _finite(p[2]) else 0
            mode = self.flavour.mode_from_command(int(p[0]), int(p[1]), sub)
            if mode is None:
                return int(self.flavour.mode_refused_result)
            return self.request_mode(mode)
        if cmd == M.MAV_CMD_NAV_LAND:
            return self.request_mode(self.flavour.land_mode())
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.request_mode(self.flavour.rtl_mode())
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return self.request_mode(self.flavour.hold_mode())
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, p[0], p[1])
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            if not _finite(p[0]) or int(p[0]) not in STREAMABLE:
                return int(M.MAV_RESULT_UNSUPPORTED if _finite(p[0]) else M.MAV_RESULT_DENIED)
            return int(
                M.MAV_RESULT_ACCEPTED
                if self._send_message(link, int(p[0]))
                else M.MAV_RESULT_FAILED
            )
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_message(link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return int(M.MAV_RESULT_ACCEPTED)
        if cmd == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if not _finite(p[0]) or round(p[0]) != 1:
                return int(M.MAV_RESULT_UNSUPPORTED)
            if self.armed:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Reboot denied: vehicle armed")
                return int(M.MAV_RESULT_DENIED)
            self._reboot_after_ack = True  # ack first (on the wire before the link goes silent)
            return int(M.MAV_RESULT_ACCEPTED)
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if _finite(p[0]) and p[0] > 0.5:
                self._disarm_now("flight termination")
                return int(M.MAV_RESULT_ACCEPTED)
            return int(M.MAV_RESULT_ACCEPTED)
        return int(M.MAV_RESULT_UNSUPPORTED)

    def _set_interval(self, link: str, msg_id_f: float, interval_us: float) -> int:
        if not _finite(msg_id_f, interval_us):
            self.counters.rx_invalid_values += 1
            return int(M.MAV_RESULT_DENIED)
        msg_id = int(msg_id_f)
        if msg_id not in STREAMABLE:
            return int(M.MAV_RESULT_UNSUPPORTED)
        ls = self._links[link]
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
            ls.next_due[msg_id] = self.now
        return int(M.MAV_RESULT_ACCEPTED)

    def _handle_request_data_stream(self, link: str, msg: Any) -> None:
        """Legacy REQUEST_DATA_STREAM (MAVProxy, ArduPilot's SRx_ stream groups)."""
        groups = {
            M.MAV_DATA_STREAM_EXTENDED_STATUS: (
                M.MAVLINK_MSG_ID_SYS_STATUS,
                M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
            ),
            M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
            M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
            M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS,),
        }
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
            self.request_mode(mode) if mode is not None else int(self.flavour.mode_refused_result)
        )
        # ArduPilot acks SET_MODE with command = the message id (11); PX4 as DO_SET_MODE
        command = (
            M.MAVLINK_MSG_ID_SET_MODE if self.flavour.name == "ardupilot" else M.MAV_CMD_DO_SET_MODE
        )
        self._ack(link, msg, command, result)

    # ------------------------------------------------------------------ arming / modes
    def arm(self, force: bool = False) -> int:
        if self.armed:
            return int(M.MAV_RESULT_ACCEPTED)  # both autopilots: already armed is a no-op
        fault = self.refuse_arming
        if fault is not None and not (force and fault.bypass_with_force):
            self.statustext(M.MAV_SEVERITY_CRITICAL, fault.reason)
            return int(self.flavour.arm_refused_result)
        if not force:
            refusal = self.flavour.arm_refusal(self)
            if refusal is not None:
                self.statustext(M.MAV_SEVERITY_CRITICAL, refusal.text)
                return refusal.result
        tr = self.port.truth()
        self.armed = True
        self.armed_at = self.now
        self.took_off = not tr.on_ground
        self.ground_since = self.now if tr.on_ground else None
        self.home_enu = tr.position.copy()
        self._enter_behaviour()
        log.info("sys %d: armed%s in %s", self.sysid, " (forced)" if force else "", self.mode.name)
        return int(M.MAV_RESULT_ACCEPTED)

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return int(M.MAV_RESULT_ACCEPTED)
        if not force and not self.landed:
            text = (
                "Disarming denied: not landed"
                if self.flavour.name == "px4"
                else "Disarm: vehicle flying (use force)"
            )
            self.statustext(M.MAV_SEVERITY_CRITICAL, text)
            return int(self.flavour.arm_refused_result)
        self._disarm_now("command")
        return int(M.MAV_RESULT_ACCEPTED)

    def _disarm_now(self, why: str) -> None:
        if self.armed:
            log.info("sys %d: disarmed (%s)", self.sysid, why)
        self.armed = False
        self.armed_at = None
        self.in_failsafe = False
        self.failsafe_action_at = None

    def request_mode(self, mode: Mode) -> int:
        """A mode change asked over MAVLink (checks), returns MAV_RESULT."""
        mode = self.flavour.resolve_mode(self, mode)
        if mode == self.mode:
            return int(M.MAV_RESULT_ACCEPTED)
        why = self.flavour.mode_change_refusal(self, mode)
        if why is not None:
            self.statustext(M.MAV_SEVERITY_CRITICAL, why)
            return int(self.flavour.mode_refused_result)
        self.set_mode(mode, "command")
        self.in_failsafe = False
        self.failsafe_action_at = None
        return int(M.MAV_RESULT_ACCEPTED)

    def set_mode(self, mode: Mode, why: str) -> None:
        """Switch mode unconditionally (failsafes, faults, after take-off)."""
        if mode != self.mode:
            log.info("sys %d: mode %s -> %s (%s)", self.sysid, self.mode.name, mode.name, why)
        self.mode = mode
        self.mode_entered_at = self.now
        self._enter_behaviour()

    def _enter_behaviour(self) -> None:
        tr = self.port.truth()
        if self.estimate_valid() and self.estimate is not None:
            self._hold_point_enu = ned_to_enu(self.estimate.position_ned)
        else:
            self._hold_point_enu = None
        r = tr.attitude
        self._hold_yaw_enu = math.atan2(float(r[1, 0]), float(r[0, 0]))
        self._rate_att_enu = None
        self._takeoff_target_z = None
        if self.mode.behaviour is Behaviour.TAKEOFF and self._hold_point_enu is not None:
            self._takeoff_target_z = float(self._hold_point_enu[2]) + self._takeoff_alt

    _takeoff_alt = 2.5

    def _takeoff(self, param7: float) -> int:
        if not self.armed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return int(self.flavour.arm_refused_result)
        mode = self.flavour.takeoff_mode(self)
        if mode is None or not self.estimate_valid():
            self.statustext(
                M.MAV_SEVERITY_CRITICAL,
                "Takeoff denied: no position estimate"
                if not self.estimate_valid()
                else "Takeoff denied in this mode",
            )
            return int(
                M.MAV_RESULT_FAILED if self.flavour.name == "ardupilot" else M.MAV_RESULT_DENIED
            )
        self._takeoff_alt = self.flavour.takeoff_alt(self, param7)
        self.set_mode(mode, "take-off")
        return int(M.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------ setpoints
    def _note_setpoint(self, kind: Literal["attitude", "pv"]) -> None:
        now = self.now
        self.setpoint_times.append(now)
        if len(self.setpoint_times) > 8:
            del self.setpoint_times[:-8]
        self.last_setpoint_kind = kind

    def offboard_signal_rate_ok(self) -> bool:
        """PX4's entry condition: setpoints streaming at >= 2 Hz right now."""
        ts = self.setpoint_times
        if len(ts) < 2:
            return False
        return self.now - ts[-1] <= 0.5 and ts[-1] - ts[-2] <= 0.5

    def setpoint_age(self) -> float:
        return self.now - self.setpoint_times[-1] if self.setpoint_times else math.inf

    def _handle_attitude_target(self, msg: Any) -> None:
        q = [float(v) for v in msg.q]
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], float)
        mask = int(msg.type_mask)
        thrust = float(msg.thrust)
        if not _finite(*q, thrust) or not np.all(np.isfinite(rates)):
            self.counters.rx_invalid_values += 1
            return
        if mask & ATT_IGNORE_ATTITUDE:
            r_des = None
        else:
            nq = math.sqrt(sum(c * c for c in q))
            if abs(nq - 1.0) > 0.1:  # both autopilots drop non-unit quaternions
                self.counters.rx_invalid_values += 1
                return
            r_des = rot_ned_frd_to_enu_flu(quat_to_rot(np.array(q) / nq))
        prev = self.attitude_target
        if r_des is None:
            base = prev.R_enu_flu if prev is not None else self.port.truth().attitude
            r_des = base
        if mask & ATT_IGNORE_THRUST:
            thrust = prev.thrust if prev is not None else 0.0
        for bit, i in (
            (ATT_IGNORE_ROLL_RATE, 0),
            (ATT_IGNORE_PITCH_RATE, 1),
            (ATT_IGNORE_YAW_RATE, 2),
        ):
            if mask & bit:
                rates[i] = 0.0
        self.attitude_target = AttitudeTarget(self.now, r_des, thrust, rates, mask)
        if not (mask & ATT_IGNORE_ATTITUDE):
            self._rate_att_enu = None
        self._note_setpoint("attitude")
        if not self.flavour.on_attitude_target(self):
            self.counters.rx_ignored += 1

    def _handle_position_target(self, msg: Any) -> None:
        mask = int(msg.type_mask)
        if int(msg.coordinate_frame) != M.MAV_FRAME_LOCAL_NED:
            self.counters.rx_ignored += 1
            return
        pos = None if mask & 0b111 else np.array([msg.x, msg.y, msg.z], float)
        vel = None if mask & 0b111000 else np.array([msg.vx, msg.vy, msg.vz], float)
        yaw = None if mask & 1024 else float(msg.yaw)
        vals = [v for v in (pos, vel) if v is not None]
        if any(not np.all(np.isfinite(v)) for v in vals) or (yaw is not None and not _finite(yaw)):
            self.counters.rx_invalid_values += 1
            return
        self.position_target = PositionTarget(
            self.now,
            None if pos is None else ned_to_enu(pos),
            None if vel is None else ned_to_enu(vel),
            None if yaw is None else math.pi / 2 - yaw,
        )
        self._note_setpoint("pv")
        if not self.flavour.on_position_target(self):
            self.counters.rx_ignored += 1

    # ------------------------------------------------------------------ vision
    def _handle_vision(self, t: str, msg: Any) -> None:
        q: FloatArray | None = None
        vel: FloatArray | None = None
        if t == "VISION_POSITION_ESTIMATE":
            pos = np.array([msg.x, msg.y, msg.z], float)
            att = [msg.roll, msg.pitch, msg.yaw]
            if not _finite(*att):
                self.counters.rx_invalid_values += 1
                return
        elif t == "ATT_POS_MOCAP":
            pos = np.array([msg.x, msg.y, msg.z], float)
            q = np.array(msg.q, float)
        else:  # ODOMETRY
            if int(msg.frame_id) not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
                self.counters.rx_ignored += 1
                return
            pos = np.array([msg.x, msg.y, msg.z], float)
            q = np.array(msg.q, float)
            v = np.array([msg.vx, msg.vy, msg.vz], float)
            if np.all(np.isfinite(v)):
                if int(msg.child_frame_id) == M.MAV_FRAME_BODY_FRD and np.all(np.isfinite(q)):
                    v = quat_to_rot(q / max(float(np.linalg.norm(q)), 1e-9)) @ v  # FRD -> NED
                vel = v
        if not np.all(np.isfinite(pos)) or (q is not None and not np.all(np.isfinite(q))):
            self.counters.rx_invalid_values += 1
            return
        if q is not None and abs(float(np.linalg.norm(q)) - 1.0) > 0.1:
            self.counters.rx_invalid_values += 1
            return
        if not self.flavour_uses_vision_position():
            self.counters.rx_ignored += 1
            return
        now = self.now
        prev = self.estimate
        usec = getattr(msg, "usec", getattr(msg, "time_usec", 0))
        t_sample = float(usec) * 1e-6 if usec else None
        # finite differences on the sample timestamps when given (receive times jitter)
        if prev is not None and t_sample is not None and prev.t_sample is not None:
            dt = t_sample - prev.t_sample
        else:
            dt = now - prev.t if prev is not None else 0.0
        if vel is not None:
            v_ned, has_v = vel, True
        elif prev is not None and 1e-3 < dt < 0.5:
            raw = (pos - prev.position_ned) / dt
            v_ned, has_v = 0.5 * prev.velocity_ned + 0.5 * raw, False
        elif prev is not None and abs(dt) <= 1e-3:
            v_ned, has_v = prev.velocity_ned, False
        else:
            v_ned, has_v = np.zeros(3), False
        self.estimate = VisionEstimate(now, pos, v_ned, q, has_v, t_sample)

    def flavour_uses_vision_position(self) -> bool:
        if self.flavour.name == "px4":
            return bool(self.params.get_int("EKF2_EV_CTRL") & 0b11)
        return self.params.get_int("VISO_TYPE") != 0

    # ------------------------------------------------------------------ params
    def _send_param(self, link: str, index: int, broadcast: bool) -> None:
        name = self.params.name_at(index)
        if name is None:
            return
        d = self.params.definition(name)
        enc = self._links[link].tx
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
            if self.flavour.param_encoding is ParamEncoding.BYTEWISE and not _finite(value):
                raise ValueError("non-finite")
            self.params.set(name, value)
        except (ValueError, OverflowError):
            self.counters.rx_invalid_values += 1
        # the current value is sent back in any case (that is how a client sees a refusal)
        self._send_param(link, self.params.index(name), broadcast=True)

    # ------------------------------------------------------------------ control
    async def _control_loop(self) -> None:
        period = 1.0 / self.config.control_rate_hz
        next_t = self.now
        while True:
            next_t = max(next_t + period, self.now)
            self.control_step()
            await self.clock.sleep_until(next_t)

    def control_step(self) -> None:
        now = self.now
        dt = 0.0 if self._last_control_t is None else min(0.1, now - self._last_control_t)
        self._last_control_t = now
        tr = self.port.truth()
        self._battery(tr, dt)
        if now < self.rebooting_until:
            self._command(ActuatorCommand(False, level_with_yaw(tr.attitude), 0.0))
            return
        if self.armed:
            self._landed_logic(tr, now)
        if self.armed:
            self.flavour.tick(self, now)
        if not self.armed:
            self._command(ActuatorCommand(False, level_with_yaw(tr.attitude), 0.0))
            return
        att, thr = self._behaviour_output(tr, dt)
        self._command(ActuatorCommand(True, att, float(min(1.0, max(0.0, thr)))))
        self._learn_hover(tr, dt)

    def _learn_hover(self, tr: VehicleTruth, dt: float) -> None:
        """Both autopilots learn the hover throttle in flight (PX4's hover thrust estimator,
        MPC_USE_HTE; ArduCopter's MOT_HOVER_LEARN): with the bar's load the vehicle needs more
        than its parameter says, and a LAND entered with the bare-airframe value sinks hard."""
        if tr.on_ground or abs(float(tr.velocity[2])) > HOVER_LEARN_MAX_VZ or dt <= 0:
            return
        tilt_cos = float(tr.attitude[2, 2])
        thr = self.last_cmd.throttle * max(0.5, tilt_cos)
        h = (
            self._hover_learned
            if self._hover_learned is not None
            else self.flavour.hover_throttle(self)
        )
        self._hover_learned = h + (thr - h) * min(1.0, dt / HOVER_LEARN_TAU_S)

    def _command(self, cmd: ActuatorCommand) -> None:
        self.last_cmd = cmd
        self.port.command(cmd)

    def _battery(self, tr: VehicleTruth, dt: float) -> None:
        b = self.config.battery
        self.battery_current_a = b.idle_current_a + b.amps_per_newton * max(0.0, tr.thrust_n)
        self.battery_consumed_mah += self.battery_current_a * dt / 3.6

    def _landed_logic(self, tr: VehicleTruth, now: float) -> None:
        if not tr.on_ground:
            self.took_off = True
            self.ground_since = None
            return
        if self.ground_since is None:
            self.ground_since = now
        on_ground_for = now - self.ground_since
        if self.mode.behaviour is Behaviour.LAND and on_ground_for >= self._land_disarm_delay():
            self.statustext(
                M.MAV_SEVERITY_INFO,
                "Landing detected" if self.flavour.name == "px4" else "Land complete, disarming",
            )
            self._disarm_now("landed")
            return
        if self.flavour.name == "px4":
            delay = (
                self.params.get("COM_DISARM_LAND")
                if self.took_off
                else self.params.get("COM_DISARM_PRFLT")
            )
        else:
            delay = float(self.params.get("DISARM_DELAY"))
        if delay > 0 and on_ground_for >= delay and self._throttle_low():
            self.statustext(
                M.MAV_SEVERITY_INFO,
                "Disarmed by auto preflight disarming"
                if self.flavour.name == "px4"
                else "Auto disarmed",
            )
            self._disarm_now("auto-disarm on ground")

    def _throttle_low(self) -> bool:
        # the land detector: not trying to lift off (commanded thrust well below hover)
        return self.last_cmd.throttle < 0.8 * self.flavour.hover_throttle(self) or (
            self.mode.behaviour is not Behaviour.ATTITUDE
        )

    def _land_disarm_delay(self) -> float:
        return self.params.get("COM_DISARM_LAND") if self.flavour.name == "px4" else 1.0

    # --- the mock's own flight controllers (simple, world frame ENU) ---
    def _vz_enu(self, tr: VehicleTruth) -> float:
        # The EKF's vertical velocity is driven by the accelerometers at high bandwidth; vision and
        # baro only correct its drift. Modelled as the true one. (Using the last vision-derived
        # velocity instead, held for vision_timeout_s and differentiated from 30 Hz positions, made
        # the climb-rate loop oscillate and a vehicle whose vision had stopped fall at ~5 m/s.)
        return float(tr.velocity[2])

    def climb_rate_throttle(self, vz_des_enu: float, tilt_cos: float, dt: float) -> float:
        """Throttle for a climb rate [m/s, up] (the autopilots' altitude/climb-rate loop)."""
        return self._climb_rate_throttle(self.port.truth(), vz_des_enu, tilt_cos, dt)

    def _climb_rate_throttle(
        self, tr: VehicleTruth, vz_des: float, tilt_cos: float, dt: float
    ) -> float:
        hover = (
            self._hover_learned
            if self._hover_learned is not None
            else self.flavour.hover_throttle(self)
        )
        err = vz_des - self._vz_enu(tr)
        self._vz_integral = max(-0.3, min(0.3, self._vz_integral + 1.0 * err * dt))
        thr = (hover + self._vz_integral + 0.25 * err) / max(0.5, tilt_cos)
        return thr

    def _position_output(
        self,
        tr: VehicleTruth,
        p_des: FloatArray | None,
        v_ff: FloatArray | None,
        yaw: float,
        dt: float,
        vz_limits: tuple[float, float] = (-1.0, 1.5),
    ) -> tuple[FloatArray, float]:
        e = self.estimate if self.estimate_valid() else None
        if e is None:  # no position: level, descend (both autopilots' fallback)
            vz = -self.flavour.land_speed(self)
            return (
                level_with_yaw(thrust_dir_yaw_to_rot(np.array([0, 0, 1.0]), yaw)),
                self._climb_rate_throttle(tr, vz, 1.0, dt),
            )
        p = ned_to_enu(e.position_ned)
        v = ned_to_enu(e.velocity_ned)
        v_des = np.zeros(3) if v_ff is None else v_ff.copy()
        if p_des is not None:
            v_des = v_des + 1.0 * (p_des - p)
        v_des[2] = max(vz_limits[0], min(vz_limits[1], v_des[2]))
        hn = float(np.linalg.norm(v_des[:2]))
        if hn > 3.0:
            v_des[:2] *= 3.0 / hn
        a_xy = 2.0 * (v_des[:2] - v[:2])
        a_max = GRAVITY * math.tan(math.radians(30.0))
        an = float(np.linalg.norm(a_xy))
        if an > a_max:
            a_xy *= a_max / an
        r = np.array([a_xy[0], a_xy[1], GRAVITY])
        r = r / np.linalg.norm(r)
        att = thrust_dir_yaw_to_rot(r, yaw)
        thr = self._climb_rate_throttle(tr, float(v_des[2]), float(r[2]), dt)
        return att, thr

    def _behaviour_output(self, tr: VehicleTruth, dt: float) -> tuple[FloatArray, float]:
        b = self.mode.behaviour
        yaw = self._hold_yaw_enu
        if tr.on_ground and b in (Behaviour.HOLD, Behaviour.LEVEL_ALT_HOLD, Behaviour.LAND):
            # landed in a mode that does not climb by itself: motors at idle (both autopilots'
            # land detectors keep a landed vehicle on the ground until a climb is commanded)
            self._vz_integral = 0.0
            return level_with_yaw(tr.attitude), 0.0
        if b is Behaviour.ATTITUDE and self.attitude_target is not None:
            tgt = self.attitude_target
            r_des = tgt.R_enu_flu
            if tgt.type_mask & ATT_IGNORE_ATTITUDE:  # rate control: integrate the body rates
                base = self._rate_att_enu if self._rate_att_enu is not None else tr.attitude
                w_flu = FLU_TO_FRD @ tgt.rates_frd
                from flightapp.sim.free_vehicle import _expm_so3

                r_des = base @ _expm_so3(w_flu * dt)
                self._rate_att_enu = r_des
            return r_des, self.flavour.attitude_throttle(self, tgt.thrust, float(r_des[2, 2]), dt)
        if b is Behaviour.ATTITUDE:  # no target yet (e.g. ArduCopter guided timeout)
            return level_with_yaw(tr.attitude), self._climb_rate_throttle(tr, 0.0, 1.0, dt)
        if b is Behaviour.OFFBOARD_PV and self.position_target is not None:
            pt = self.position_target
            return self._position_output(
                tr, pt.position_enu, pt.velocity_enu, yaw if pt.yaw_enu is None else pt.yaw_enu, dt
            )
        if b is Behaviour.LEVEL_ALT_HOLD:
            return (
                level_with_yaw(thrust_dir_yaw_to_rot(np.array([0, 0, 1.0]), yaw)),
                self._climb_rate_throttle(tr, 0.0, 1.0, dt),
            )
        if b is Behaviour.TAKEOFF:
            hp = self._ensure_hold_point()
            if hp is None or self._takeoff_target_z is None:
                return self._position_output(tr, None, None, yaw, dt)
            target = np.array([hp[0], hp[1], self._takeoff_target_z])
            att, thr = self._position_output(tr, target, None, yaw, dt)
            e = self.estimate
            if e is not None and abs(-float(e.position_ned[2]) - self._takeoff_target_z) < 0.15:
                self.set_mode(self.flavour.after_takeoff_mode(self), "take-off complete")
            return att, thr
        if b is Behaviour.LAND:
            hp = self._ensure_hold_point()
            vz = -self.flavour.land_speed(self)
            if hp is None:
                return (
                    level_with_yaw(thrust_dir_yaw_to_rot(np.array([0, 0, 1.0]), yaw)),
                    self._climb_rate_throttle(tr, vz, 1.0, dt),
                )
            att, _ = self._position_output(tr, np.array([hp[0], hp[1], -1e3]), None, yaw, dt)
            return att, self._climb_rate_throttle(tr, vz, float(att[2, 2]), dt)
        if b is Behaviour.RTL and self.home_enu is not None and self.estimate_valid():
            e = self.estimate
            assert e is not None
            p = ned_to_enu(e.position_ned)
            target = np.array([self.home_enu[0], self.home_enu[1], max(p[2], 1.0)])
            if float(np.linalg.norm(target[:2] - p[:2])) < 0.3:
                self.set_mode(self.flavour.land_mode(), "RTL: over home")
            return self._position_output(tr, target, None, yaw, dt)
        # HOLD (and anything without its input): hold the point captured on entry
        return self._position_output(tr, self._ensure_hold_point(), None, yaw, dt)

    def _ensure_hold_point(self) -> FloatArray | None:
        if self._hold_point_enu is None and self.estimate_valid() and self.estimate is not None:
            self._hold_point_enu = ned_to_enu(self.estimate.position_ned)
        return self._hold_point_enu


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]
