"""MavsdkLink's SET_ATTITUDE_TARGET on the wire, through the real MAVSDK library: the link hands
MavlinkDirect only the non-zero fields as formatted JSON (flightapp.links.mavsdk_link._SAT_JSON),
so what arrives must still be the whole message pymavlink would encode for the same setpoint:
the targets (set by MAVSDK from the message's target ids), the type mask, the quaternion and the
thrust as float32, the body rates and thrust_body zero. A non-finite setpoint is not sent."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import WallClock
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.mavsdk_link import MavsdkLink
from flightapp.links.pymavlink_link import ATTITUDE_TARGET_IGNORE_BODY_RATES
from flightapp.mavlink.modes import Flavour
from flightapp.mavlink.udp import free_udp_port

pytestmark = [pytest.mark.realtime, pytest.mark.timeout(30)]

TARGET_SYSTEM = 7


def _setpoint(q: list[float], thrust: float) -> AttitudeThrustSetpoint:
    return AttitudeThrustSetpoint(np.array(q), 0.0, 0.0, 0.0, thrust, 0.0, 0.0, False, False)


async def _fly_setpoints(sps: list[AttitudeThrustSetpoint]) -> list[Any]:
    """The link on a real MAVSDK, a bare UDP 'autopilot' (HEARTBEATs from system 7) that
    decodes what arrives; the SET_ATTITUDE_TARGETs it got."""
    port = free_udp_port()
    settings = LinkSettings(
        "v1", Backend.MAVSDK, Flavour.PX4, f"udpin://127.0.0.1:{port}", TARGET_SYSTEM
    )
    link = MavsdkLink(settings, WallClock())
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.setblocking(False)
    ap = mavlink.MAVLink(None, srcSystem=TARGET_SYSTEM, srcComponent=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(ap)
    parser = mavlink.MAVLink(None)
    got: list[Any] = []
    loop = asyncio.get_running_loop()
    task = loop.create_task(link.run())
    try:
        while link._direct is None:  # MAVSDK found the autopilot and the link subscribed
            peer.sendto(heartbeat, ("127.0.0.1", port))
            await asyncio.sleep(0.05)
        for sp in sps:
            link.send_attitude_target(sp)
        deadline = loop.time() + 2.0
        while loop.time() < deadline and len(got) < len(sps):
            with contextlib.suppress(BlockingIOError):
                data = peer.recv(2048)
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "SET_ATTITUDE_TARGET":
                        got.append(msg)
                continue
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.2)  # anything else that would arrive (it must not)
        with contextlib.suppress(BlockingIOError):
            while True:
                for msg in parser.parse_buffer(peer.recv(2048)) or []:
                    if msg.get_type() == "SET_ATTITUDE_TARGET":
                        got.append(msg)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        peer.close()
    return got


def test_the_short_json_arrives_as_the_whole_message() -> None:
    rng = np.random.default_rng(3)
    sps = []
    for _ in range(5):
        q = rng.normal(size=4)
        sps.append(_setpoint(list(q / np.linalg.norm(q)), float(rng.uniform(0.05, 0.95))))
    sps.append(_setpoint([1.0, 0.0, 0.0, 0.0], 0.0))  # every float field zero but q0
    got = asyncio.run(_fly_setpoints(sps))
    assert len(got) == len(sps)
    for sp, m in zip(sps, got, strict=True):
        assert m.target_system == TARGET_SYSTEM
        assert m.target_component == 1
        assert m.type_mask == ATTITUDE_TARGET_IGNORE_BODY_RATES
        assert list(m.q) == np.asarray(sp.q_ned_frd, dtype=np.float32).tolist()
        assert m.thrust == float(np.float32(sp.thrust))
        assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)
        # thrust_body (a MAVLink 2 extension this pymavlink dialect does not know): zero, i.e.
        # trimmed off the payload, which is then no longer than the base message's 39 bytes
        assert m.get_msgbuf()[1] <= 39
        assert m.get_srcSystem() == 245


def test_a_non_finite_setpoint_is_not_sent() -> None:
    good = _setpoint([1.0, 0.0, 0.0, 0.0], 0.5)
    got = asyncio.run(_fly_setpoints([_setpoint([1.0, 0.0, 0.0, 0.0], math.nan), good]))
    assert [m.thrust for m in got] == [0.5]
