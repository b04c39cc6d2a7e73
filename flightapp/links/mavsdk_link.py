"""Vehicle link through MAVSDK (the native 4.x binding: the C++ MAVSDK core in-process).

MAVSDK owns the connection, the heartbeats and command retransmission. The setpoints do NOT go
through MAVSDK's Offboard plugin: that plugin re-sends the last setpoint at 20 Hz from its own thread,
so a stalled flightapp loop would keep a stale attitude on the wire. flightapp instead sends one
SET_ATTITUDE_TARGET per control cycle through MAVSDK's MavlinkDirect plugin (the same message PX4's
Offboard plugin would send), and switches OFFBOARD with MAV_CMD_DO_SET_MODE. A stalled loop therefore
stops the stream and PX4's COM_OF_LOSS_T failsafe acts, exactly as with the pymavlink backend.

Limits (documented in docs/links.md): MAVSDK's timers run on the wall clock, so this backend only
works at real time (speed 1); MAVSDK does not sign MAVLink 2 messages, so a config with a signing key
is refused; the .tlog is re-encoded from the decoded messages (same content, the original sequence
numbers are not preserved).
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import math
import os
import time
from collections.abc import Callable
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
    vision_covariance,
)
from flightapp.links.pymavlink_link import ATTITUDE_TARGET_IGNORE_BODY_RATES
from flightapp.links.status import StatusTracker
from flightapp.log.flightlog import TlogWriter
from flightapp.mavlink.budget import TELEMETRY_RATES_HZ
from flightapp.mavlink.modes import decode_param_value
from flightapp.mavlink.stream import SERIAL_RETRY_S
from flightapp.mavlink.url import SerialUrl, parse_url

log = logging.getLogger(__name__)

VISION_COVARIANCE = vision_covariance()
def _device_identity(path: str) -> tuple[int, int] | None:
    """Which device is at `path` now (the symlink's own inode: udev and the SITL make a new one
    when the device returns; the node's device number), None when there is none."""
    try:
        return os.lstat(path).st_ino, os.stat(path).st_rdev
    except OSError:
        return None


_MavlinkMessage: Any = None  # mavsdk.plugins.mavlink_direct.MavlinkMessage, on first use

# what _on_message reads (COMMAND_ACK is MAVSDK's: send_command waits for it itself)
_READ_MESSAGES = (
    "HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "SYS_STATUS",
    "STATUSTEXT", "PARAM_VALUE",
)  # fmt: skip
INBOX_MAX = 2000  # messages queued for the loop (~10 s of the telemetry flightapp asks for)

# SET_ATTITUDE_TARGET's fields as JSON for MavlinkDirect, formatted (not json.dumps of a dict) and
# only the non-zero ones: MAVSDK parses this string (nlohmann::json) on the caller's thread, and
# that parse is most of its send (tools/bench_mavsdk_send.py). A new libmav message is zeroed (the
# body rates, thrust_body), MAVSDK sets target_system / target_component from the MavlinkMessage's
# target ids; tests/links/test_mavsdk_wire.py checks the bytes on the wire against pymavlink's
# encoding. repr of a finite float is the shortest string that reads back as the same double, as
# json.dumps writes it; a non-finite setpoint is not sent (NaN is not JSON: MAVSDK refuses it).
_SAT_JSON = '{"time_boot_ms":%d,"type_mask":%d,"q":[%r,%r,%r,%r],"thrust":%r}'


async def _first_autopilot(sdk: Any) -> Any:
    """MAVSDK's first autopilot, waited for without a thread (first_autopilot_async); cancelling
    the wait cancels MAVSDK's."""
    loop = asyncio.get_running_loop()
    found: asyncio.Future[Any] = loop.create_future()

    def on_result(system: Any) -> None:  # MAVSDK's callback thread
        loop.call_soon_threadsafe(_set_if_pending, found, system)

    wait = sdk.first_autopilot_async(-1.0, on_result)  # negative: no timeout
    try:
        return await found
    finally:
        sdk.cancel_first_autopilot(wait)


def _destroy_after(sdk: Any, opened: asyncio.Future[Any]) -> None:
    if not opened.cancelled():
        opened.exception()  # retrieved: the link was cancelled, nobody else will read it
    sdk.destroy()


def _set_if_pending(fut: asyncio.Future[Any], value: Any) -> None:
    if not fut.done():
        fut.set_result(value)


class MavsdkLink(CommandLongActions):
    def __init__(
        self,
        settings: LinkSettings,
        clock: Clock,
        tlog: TlogWriter | None = None,
        unix_time: Callable[[], float] = time.time,
    ) -> None:
        if settings.signing_key is not None:
            raise LinkError(
                f"{settings.vehicle_id}: the mavsdk backend cannot sign MAVLink 2 messages; use the "
                "pymavlink backend for a signed link (flightapp will not fly a signed config unsigned)"
            )
        if getattr(clock, "speed", 1.0) != 1.0:
            raise LinkError(
                f"{settings.vehicle_id}: the mavsdk backend needs real time (clock speed 1)"
            )
        self.settings = settings
        self.counters = LinkCounters()
        self._clock = clock
        self._tlog = tlog
        self._unix_time = unix_time
        self._tracker = StatusTracker(
            settings.vehicle_id, settings.flavour, settings.heartbeat_timeout
        )
        self._connected = asyncio.Event()
        self._failure = LinkFailure()
        self.serial_reopens = 0  # a vanished serial device reopened (see _keep_serial)
        self.serial_reopens_lost = 0  # ... found gone (its connection removed)
        self._heartbeat_request: asyncio.Task[CommandResult] | None = None
        self._direct: Any = None  # mavsdk.plugins.mavlink_direct.MavlinkDirect (sync API)
        self._params: dict[str, asyncio.Future[float]] = {}
        self._tlog_mav: dict[tuple[int, int], Any] = {}
        self._t0 = clock.now()
        self._loop: asyncio.AbstractEventLoop | None = None
        # (name, sysid, compid, fields_json) from MAVSDK's callback thread, drained on the loop
        self._inbox: collections.deque[tuple[str, int, int, str]] = collections.deque()
        self._wake_pending = False

    # -- lifecycle -------------------------------------------------------------------------
    async def run(self) -> None:
        # MAVSDK's synchronous API (mavsdk.Mavsdk, mavsdk.plugins.mavlink_direct.MavlinkDirect): its
        # public classes. The asyncio wrappers hand every send to an executor thread and give the
        # plugin only through a private attribute; what blocks here (opening the connection, the
        # COMMAND_LONG round trip) goes to a thread, the rest returns at once.
        from mavsdk import Configuration, Mavsdk, MavsdkError
        from mavsdk.plugins.mavlink_direct import MavlinkDirect

        self._loop = asyncio.get_running_loop()
        cfg = Configuration.create_manual(
            self.settings.own_system, self.settings.own_component, True
        )
        sdk = Mavsdk(cfg)
        direct: Any = None
        subscriptions: list[Any] = []
        # opening may block (a TCP client connects): in a thread, and MAVSDK is destroyed only
        # after it returned, also when this task is cancelled meanwhile
        connecting = self._loop.run_in_executor(
            None, sdk.add_any_connection_with_handle, self.settings.url
        )
        try:
            try:
                handle = await asyncio.shield(connecting)
            except MavsdkError as exc:  # mavsdk.exceptions.ConnectionError
                # MAVSDK gives its own result code only (SOCKET_ERROR, BIND_ERROR...); the OS's
                # reason is in MAVSDK's log line ("Bind error: Address already in use")
                self._failure.fail(
                    self.settings, f"MAVSDK could not open the connection: {exc} (its log line says why)"
                )
                return
            system = await _first_autopilot(sdk)
            direct = MavlinkDirect(system)
            # Only what the link reads crosses into Python, unless the .tlog wants everything:
            # MAVSDK filters by name before its callback thread takes the GIL.
            names = ("",) if self._tlog is not None else _READ_MESSAGES
            subscriptions = [direct.subscribe_message(n, self._from_mavsdk_thread) for n in names]
            self._direct = direct
            url = parse_url(self.settings.url)
            async with asyncio.TaskGroup() as tg:
                if isinstance(url, SerialUrl):
                    tg.create_task(self._keep_serial(sdk, handle, url.device))
                while True:
                    if not self._tracker.refresh(self._clock.now()):
                        self._connected.clear()
                    await self._clock.sleep(0.2)
        finally:
            self._direct = None
            for sub in subscriptions:
                direct.unsubscribe_message(sub)
            if connecting.done():
                sdk.destroy()  # its connections, threads and the plugin with them
            else:
                connecting.add_done_callback(lambda f: _destroy_after(sdk, f))

    async def _keep_serial(self, sdk: Any, handle: Any, device: str) -> None:
        """MAVSDK does not reopen a serial device that vanished and came back (USB
        re-enumeration, a radio unplugged; MAVSDK issue 1860): its connection keeps the dead
        descriptor. So watch the device path (every SERIAL_RETRY_S of the clock, as the pymavlink
        endpoint retries): gone or replaced (another device node, a new symlink), remove the
        connection (MAVSDK's public remove_connection) and add it again once the device is
        there; then ask for a HEARTBEAT at once, as the pymavlink link does on each reconnection."""
        from mavsdk import MavsdkError

        opened = _device_identity(device)
        while True:
            await self._clock.sleep(SERIAL_RETRY_S)
            now = _device_identity(device)
            if now is not None and now == opened:
                continue
            if handle is not None:
                log.warning("%s: serial device %s gone; reopening", self.settings.vehicle_id, device)
                await asyncio.to_thread(sdk.remove_connection, handle)
                handle = None
                self.serial_reopens_lost += 1
            opened = None
            if now is None:
                continue
            try:
                handle = await asyncio.to_thread(
                    sdk.add_any_connection_with_handle, self.settings.url
                )
            except MavsdkError as exc:
                log.debug("%s: reopen failed (%s)", self.settings.vehicle_id, exc)
                continue
            opened = now
            self.serial_reopens += 1
            log.info("%s: serial device %s reopened", self.settings.vehicle_id, device)
            # kept: a task nobody holds may be collected before it ran
            self._heartbeat_request = asyncio.get_running_loop().create_task(
                self.command(
                    mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
                )
            )

    async def close(self) -> None:
        if self._tlog is not None:
            self._tlog.flush()

    def traffic(self) -> LinkTraffic:
        """MAVSDK owns the transport: only what passed through flightapp is known (on a serial
        device, the (re)connections: flightapp reopens it, _keep_serial)."""
        c = self.counters
        serial = isinstance(parse_url(self.settings.url), SerialUrl)
        connects = 1 + self.serial_reopens if serial else None
        disconnects = self.serial_reopens_lost if serial else None
        return LinkTraffic(
            self.settings.vehicle_id, self.settings.url, c.rx_packets, c.rx_bad, None,
            c.tx_setpoints, None, None, None, None, connects, disconnects,
        )  # fmt: skip

    def status(self) -> AutopilotStatus:
        if not self._tracker.refresh(self._clock.now()):
            self._connected.clear()
        return self._tracker.status

    async def wait_connected(self, within: float) -> None:
        try:
            await self._failure.wait_for(self._clock, self._connected, within)
        except ClockTimeout:
            raise LinkError(
                f"{self.settings.vehicle_id}: no HEARTBEAT from system {self.settings.target_system} "
                f"on {self.settings.url} within {within:g} s (mavsdk)"
            ) from None
        for msg_id, hz in TELEMETRY_RATES_HZ.items():
            await self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)

    # -- receive (MAVSDK calls back on its own thread) ---------------------------------------
    def _from_mavsdk_thread(self, msg: Any, _user: Any) -> None:
        """MAVSDK's callback thread, holding the GIL: queue the message and wake the loop once per
        burst (call_soon_threadsafe writes the loop's self-pipe: a syscall and a loop iteration
        each), not once per message."""
        inbox = self._inbox
        if len(inbox) >= INBOX_MAX:  # the loop has not run for seconds: keep what came first
            if not self.counters.rx_dropped:
                log.warning(
                    "%s: the event loop has not read MAVSDK's messages for %d of them; dropping",
                    self.settings.vehicle_id, INBOX_MAX,
                )  # fmt: skip
            self.counters.rx_dropped += 1
            return
        inbox.append((msg.message_name, msg.system_id, msg.component_id, msg.fields_json))
        # after the append: a drain that cleared the flag before it will see the message
        if not self._wake_pending:
            self._wake_pending = True
            loop = self._loop
            if loop is not None and not loop.is_closed():
                loop.call_soon_threadsafe(self._drain_inbox)

    def _drain_inbox(self) -> None:
        self._wake_pending = False  # before draining: a message queued from now on wakes again
        inbox = self._inbox
        while inbox:
            self._on_message(*inbox.popleft())

    def _on_message(self, name: str, sysid: int, compid: int, fields_json: str) -> None:
        if sysid != self.settings.target_system or compid != self.settings.target_component:
            self.counters.rx_foreign += 1
            return
        try:
            f = json.loads(fields_json)
        except ValueError:
            self.counters.rx_bad += 1
            return
        self.counters.rx_packets += 1
        if self._tlog is not None:
            self._tlog_write(name, sysid, compid, f)
        now = self._clock.now()
        tr = self._tracker
        try:
            if name == "HEARTBEAT":
                tr.heartbeat(
                    now, int(f["base_mode"]), int(f["custom_mode"]), int(f["system_status"])
                )
                self._connected.set()
            elif name == "ATTITUDE":
                tr.attitude(now, float(f["roll"]), float(f["pitch"]), float(f["yaw"]))
            elif name == "LOCAL_POSITION_NED":
                tr.local_position(float(f["x"]), float(f["y"]), float(f["z"]))
            elif name == "EXTENDED_SYS_STATE":
                tr.extended_state(int(f["landed_state"]))
            elif name == "SYS_STATUS":
                tr.sys_status(int(f["battery_remaining"]), int(f["voltage_battery"]))
            elif name == "STATUSTEXT":
                tr.statustext(str(f["text"]))
            elif name == "PARAM_VALUE":
                pname = str(f["param_id"]).rstrip("\x00")
                pf = self._params.get(pname)
                if pf is not None and not pf.done():
                    pf.set_result(
                        decode_param_value(
                            self.settings.flavour, float(f["param_value"]), int(f["param_type"])
                        )
                    )
        except (KeyError, TypeError, ValueError):
            self.counters.rx_bad += 1

    def _tlog_write(self, name: str, sysid: int, compid: int, fields: dict[str, Any]) -> None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        if cls is None or self._tlog is None:
            return
        mav = self._tlog_mav.get((sysid, compid))
        if mav is None:
            mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            self._tlog_mav[(sysid, compid)] = mav
        try:
            args = [
                fields[n] if not isinstance(fields[n], str) else fields[n].encode()
                for n in cls.fieldnames
            ]
            self._tlog.write(self._unix_time(), cls(*args).pack(mav))
        except (KeyError, TypeError, ValueError, AttributeError, mavlink.MAVError):
            pass

    # -- send ------------------------------------------------------------------------------
    def _message(self, name: str, fields: dict[str, Any] | str) -> Any:
        global _MavlinkMessage
        if _MavlinkMessage is None:  # imported once, not on every setpoint
            from mavsdk.plugins.mavlink_direct import MavlinkMessage

            _MavlinkMessage = MavlinkMessage
        st = self.settings
        return _MavlinkMessage(
            name,
            st.own_system,
            st.own_component,
            st.target_system,
            st.target_component,
            fields if type(fields) is str else json.dumps(fields),
        )

    def _send(self, name: str, fields: dict[str, Any] | str) -> bool:
        direct = self._direct
        if direct is None:
            return False
        try:
            direct.send_message(self._message(name, fields))
        except Exception as exc:
            log.debug("%s: send %s failed: %s", self.settings.vehicle_id, name, exc)
            return False
        return True

    async def command(self, command: int, *params: float) -> CommandResult:
        if self._direct is None:
            return CommandResult(False, None, "not connected")
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        fields = {
            "target_system": self.settings.target_system,
            "target_component": self.settings.target_component,
            "command": command,
            "confirmation": 0,
            **{f"param{k + 1}": float(v) for k, v in enumerate(p)},
        }
        self.counters.tx_commands += 1
        direct, msg = self._direct, self._message("COMMAND_LONG", fields)
        try:
            ack = await asyncio.get_running_loop().run_in_executor(
                None, lambda: direct.send_command(msg)
            )
        except Exception as exc:
            return CommandResult(False, None, f"no COMMAND_ACK ({exc})")
        try:
            result = int(json.loads(ack.fields_json)["result"])
        except (ValueError, KeyError, TypeError):
            return CommandResult(False, None, "no COMMAND_ACK")
        name = (
            mavlink.enums["MAV_RESULT"][result].name
            if result in mavlink.enums["MAV_RESULT"]
            else str(result)
        )
        return CommandResult(result == mavlink.MAV_RESULT_ACCEPTED, result, name)

    async def read_param(self, name: str) -> float | None:
        loop = asyncio.get_running_loop()
        for _attempt in range(self.settings.command_retries):
            fut: asyncio.Future[float] = loop.create_future()
            self._params[name] = fut
            self._send(
                "PARAM_REQUEST_READ",
                {
                    "target_system": self.settings.target_system,
                    "target_component": self.settings.target_component,
                    "param_id": name,
                    "param_index": -1,
                },
            )
            try:
                return await wait_for(self._clock, fut, self.settings.command_timeout)
            except ClockTimeout:
                continue
            finally:
                self._params.pop(name, None)
        return None

    def send_attitude_target(self, sp: AttitudeThrustSetpoint) -> None:
        self.counters.tx_setpoints += 1
        q = sp.q_ned_frd
        q0, q1, q2, q3 = q.tolist() if type(q) is np.ndarray else [float(x) for x in q]
        thrust = float(sp.thrust)
        if not math.isfinite(q0 + q1 + q2 + q3 + thrust):
            # NaN and inf are not JSON: MAVSDK would refuse the message anyway
            log.debug("%s: non-finite setpoint not sent", self.settings.vehicle_id)
            return
        boot_ms = int((self._clock.now() - self._t0) * 1000) & 0xFFFFFFFF
        mask = ATTITUDE_TARGET_IGNORE_BODY_RATES
        self._send("SET_ATTITUDE_TARGET", _SAT_JSON % (boot_ms, mask, q0, q1, q2, q3, thrust))

    def send_vision(self, position_ned: FloatArray, rpy_ned: tuple[float, float, float]) -> None:
        p = np.asarray(position_ned, dtype=float)
        self.counters.tx_vision += 1
        self._send(
            "VISION_POSITION_ESTIMATE",
            {
                "usec": int((self._clock.now() - self._t0) * 1e6),
                "x": float(p[0]),
                "y": float(p[1]),
                "z": float(p[2]),
                "roll": rpy_ned[0],
                "pitch": rpy_ned[1],
                "yaw": rpy_ned[2],
                "covariance": VISION_COVARIANCE,
                "reset_counter": 0,
            },
        )
