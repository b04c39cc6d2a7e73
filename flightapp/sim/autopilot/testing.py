"""Helpers for driving a mock autopilot in tests and small scripts (no physics engine needed):
- step_on_clock: step a FreeVehicle (or any `step(dt)` object) following a Clock;
- VisionFeeder: a stand-in mocap emitter sending VISION_POSITION_ESTIMATE from the truth;
- MavClient: a minimal asyncio pymavlink client (a "GCS" / companion) on a UDP socket;
- free_udp_port (flightapp.mavlink.udp's, here for the tests that import it from here).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import Clock
from flightapp.frames import enu_to_ned, euler_zyx_from_rot, rot_enu_flu_to_ned_frd
from flightapp.mavlink.udp import free_udp_port as free_udp_port
from flightapp.sim.autopilot.config import AutopilotConfig
from flightapp.sim.autopilot.mock import MockAutopilot
from flightapp.sim.autopilot.transport import LinkConfig
from flightapp.sim.free_vehicle import FreeVehicle, FreeVehicleParams
from flightapp.sim.interfaces import VehiclePort

M = mavlink


class Steppable(Protocol):
    def step(self, dt: float) -> None: ...


async def step_on_clock(
    vehicle: Steppable, clock: Clock, dt: float = 0.005, wall_poll_s: float = 0.002
) -> None:
    """Step `vehicle` so that its time follows `clock` (fixed sub-steps of dt); runs until
    cancelled. Sleeps a short wall interval between batches so the loop stays responsive."""
    t_sim = clock.now()
    while True:
        now = clock.now()
        n = 0
        while t_sim + dt <= now and n < 2000:
            vehicle.step(dt)
            t_sim += dt
            n += 1
        if n == 2000:  # falling behind: drop the backlog rather than spiral
            t_sim = now
        await asyncio.sleep(wall_poll_s)  # wall pacing of this helper only


class _ClientProtocol(asyncio.DatagramProtocol):
    def __init__(self, client: MavClient) -> None:
        self._c = client

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self._c._on_datagram(data)


class MavClient:
    """An asyncio MAVLink 2 client on its own UDP socket, talking to one remote port."""

    def __init__(
        self,
        remote_port: int,
        system_id: int = 255,
        component_id: int = 190,
        local_port: int = 0,
        signing_key: bytes | None = None,
        queue_size: int = 4096,
    ) -> None:
        self.remote = ("127.0.0.1", remote_port)
        self.local_port = local_port
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._rx = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx.robust_parsing = True
        if signing_key is not None:
            for m in (self.mav, self._rx):
                m.signing.secret_key = signing_key
                m.signing.link_id = 7
                m.signing.timestamp = int((time.time() - 1420070400) * 1e5)  # protocol data
            self.mav.signing.sign_outgoing = True
            self._rx.signing.allow_unsigned_callback = lambda _m, _i: True
        self._transport: asyncio.DatagramTransport | None = None
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=queue_size)
        self.received = 0
        self.statustexts: list[str] = []  # every STATUSTEXT received (last 100)
        self.last: dict[str, Any] = {}  # latest message of each type

    async def __aenter__(self) -> MavClient:
        loop = asyncio.get_running_loop()
        t, _ = await loop.create_datagram_endpoint(
            lambda: _ClientProtocol(self), local_addr=("127.0.0.1", self.local_port)
        )
        self._transport = t
        self.local_port = int(t.get_extra_info("sockname")[1])
        # announce ourselves (a GCS heartbeat): the autopilot then replies to this socket
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def _on_datagram(self, data: bytes) -> None:
        for m in self._rx.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self.received += 1
            self.last[m.get_type()] = m
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append(str(m.text))
                del self.statustexts[:-100]
            if self._queue.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    self._queue.get_nowait()
            self._queue.put_nowait(m)

    def send(self, msg: Any) -> None:
        self.send_raw(bytes(msg.pack(self.mav)))
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        if self._transport is not None:
            self._transport.sendto(data, self.remote)

    def drain(self) -> None:
        while not self._queue.empty():
            self._queue.get_nowait()

    async def recv(
        self,
        mtype: str | tuple[str, ...],
        within_s: float = 5.0,
        cond: Callable[[Any], bool] | None = None,
    ) -> Any:
        """Next message of a type (and condition), within `within_s` seconds of the loop's time."""
        types = (mtype,) if isinstance(mtype, str) else mtype
        async with asyncio.timeout(within_s):
            while True:
                m = await self._queue.get()
                if m.get_type() in types and (cond is None or cond(m)):
                    return m

    async def recv_latest(self, mtype: str, within_s: float = 5.0) -> Any:
        """The next message of a type after dropping everything queued so far."""
        self.drain()
        return await self.recv(mtype, within_s)

    async def command(self, target: int, cmd: int, *params: float, within_s: float = 3.0) -> int:
        """COMMAND_LONG -> the COMMAND_ACK's result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.drain()
        self.send(self.mav.command_long_encode(target, 1, cmd, 0, *p))
        ack = await self.recv("COMMAND_ACK", within_s, lambda m: m.command == cmd)
        return int(ack.result)


class VisionFeeder:
    """Stand-in mocap emitter: VISION_POSITION_ESTIMATE of the vehicle truth (ENU -> NED) at
    rate_hz of `clock` time, to a mock autopilot's UDP port. Runs until cancelled."""

    def __init__(
        self,
        port: VehiclePort,
        clock: Clock,
        remote_port: int,
        rate_hz: float = 50.0,
        system_id: int = 254,
    ) -> None:
        self.port = port
        self.clock = clock
        self.rate_hz = rate_hz
        self.client = MavClient(remote_port, system_id=system_id, component_id=197)
        self.paused = False
        self.sent = 0

    async def run(self) -> None:
        async with self.client:
            period = 1.0 / self.rate_hz
            t_next = self.clock.now()
            while True:
                if not self.paused:
                    tr = self.port.truth()
                    p = enu_to_ned(tr.position)
                    roll, pitch, yaw = euler_zyx_from_rot(rot_enu_flu_to_ned_frd(tr.attitude))
                    usec = int(max(0.0, tr.t) * 1e6)  # stamped with the state's sim time
                    self.client.send(
                        self.client.mav.vision_position_estimate_encode(
                            usec, float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw
                        )
                    )
                    self.sent += 1
                t_next = max(t_next + period, self.clock.now())
                await self.clock.sleep_until(t_next)


def deg(x: float) -> float:
    return math.degrees(x)


def links_for_tests(api_remote_port: int = 14540, gcs_remote_port: int = 14550) -> list[LinkConfig]:
    """api + gcs + vision links on OS-chosen local ports (parallel tests never collide)."""
    return [
        LinkConfig("api", 0, remote_port=api_remote_port),
        LinkConfig("gcs", 0, remote_port=gcs_remote_port),
        LinkConfig("vision", 0, remote_port=9, telemetry=False),
    ]


@dataclass
class Rig:
    ap: MockAutopilot
    vehicle: FreeVehicle
    vision: VisionFeeder
    clock: Clock


@asynccontextmanager
async def free_rig(
    config: AutopilotConfig,
    clock: Clock,
    *,
    vision: bool = True,
    vehicle: FreeVehicle | None = None,
) -> AsyncIterator[Rig]:
    """A mock autopilot on a FreeVehicle stepped on `clock`, with a vision feeder; all tasks
    are cancelled and sockets closed on exit."""
    veh = vehicle or FreeVehicle(FreeVehicleParams())
    if config.links is None:
        config.links = links_for_tests()
    async with MockAutopilot(config, veh, clock) as ap, asyncio.TaskGroup() as tg:
        feeder = VisionFeeder(veh, clock, ap.link_port("vision"), system_id=config.sysid)
        feeder.paused = not vision
        tasks = [tg.create_task(step_on_clock(veh, clock)), tg.create_task(feeder.run())]
        try:
            yield Rig(ap, veh, feeder, clock)
        finally:
            for t in tasks:
                t.cancel()
