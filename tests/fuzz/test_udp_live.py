"""The same fuzz over real UDP sockets, to live endpoints: a mocap receiver, the app's pymavlink
link and a running mock autopilot (signed), all on 127.0.0.1. A few thousand fuzzed datagrams, then
each must still work: the receiver takes the next valid frame, the link is connected and gets a
COMMAND_ACK and a parameter from the autopilot, and the autopilot was never armed, never changed
its mode and never took a setpoint."""

from __future__ import annotations

import asyncio
import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import WallClock
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.mavlink.modes import Flavour
from flightapp.mocap import wire
from flightapp.mocap.receiver import BodyMap, MocapReceiver
from flightapp.sim.autopilot import AutopilotConfig, MockAutopilot
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.free_vehicle import FreeVehicle
from tests.fuzz.common import FED, apply, random_mutations
from tests.fuzz.mav import HEADER_LAYOUT, KEY, TELEMETRY, WRONG_KEY, commands, encoder, pack
from tests.fuzz.packets import wire_layout

# wall clock: the endpoints answer within real-time deadlines, so it runs with the realtime tests
pytestmark = [pytest.mark.sitl, pytest.mark.asyncio, pytest.mark.realtime]

N_DATAGRAMS = 3000
NAMES = ("bar", "astec", "tarot")
Q = (1.0, 0.0, 0.0, 0.0)


def mocap_frame(fn: int) -> bytes:
    bodies = [wire.RigidBodyPose(i, n, (0.1 * i, 0.0, 1.0), Q) for i, n in enumerate(NAMES)]
    return wire.encode_frame(wire.make_frame(fn, fn * 10_000, bodies))


def signing_t0() -> int:
    return int((time.time() - 1420070400) * 1e5)


def fuzz_datagrams(rnd: random.Random, n: int) -> list[tuple[str, bytes]]:
    """(destination, datagram): 'mocap', 'link' or 'autopilot'; nothing in here is valid for its
    destination (wrong key, wrong target, mutated, random, forged signing timestamps)."""
    ap_enc = encoder(1, 1, WRONG_KEY, 0, signing_t0())  # pretends to be the autopilot
    foreign = encoder(7, 1, KEY, 0, signing_t0())  # a validly signed, other system
    gcs_bad = encoder(255, 190, WRONG_KEY, 0, signing_t0())
    ours = commands(1, 1)
    good_frame = mocap_frame(1)
    lay = wire_layout(3)
    out: list[tuple[str, bytes]] = []
    for _ in range(n):
        dest = rnd.choice(("mocap", "link", "autopilot"))
        roll = rnd.random()
        if roll < 0.25:
            out.append((dest, rnd.randbytes(rnd.randrange(400))))
            continue
        if dest == "mocap":
            data = good_frame
            for m in random_mutations(rnd, rnd.randint(1, 3)):
                data = apply(data, lay, m)
            if data == good_frame:
                continue
        elif dest == "link":
            mk = TELEMETRY[rnd.choice(list(TELEMETRY))]
            enc = ap_enc if roll < 0.6 else foreign
            data = pack(enc, mk(enc, rnd))
            if roll < 0.4:
                forged = bytearray(data)
                forged[-12:-6] = b"\xff" * 6  # the forged far-future timestamp
                data = bytes(forged)
        else:
            mk = ours[rnd.choice(list(ours))]
            data = pack(gcs_bad, mk(gcs_bad, rnd))
            for m in random_mutations(rnd, rnd.randint(0, 2)):
                data = apply(data, HEADER_LAYOUT, m)
        out.append((dest, data))
    return out


@pytest.mark.timeout(60)
async def test_thousands_of_fuzzed_datagrams_over_udp_leave_everything_working() -> None:
    clock = WallClock()
    rx = MocapReceiver(BodyMap(NAMES[0], NAMES[1:]), clock, allow_from=frozenset({"127.0.0.1"}))
    mocap_port = await rx.open("127.0.0.1", 0)
    settings = LinkSettings(
        "v1",
        Backend.PYMAVLINK,
        Flavour.PX4,
        "udpin://127.0.0.1:0",
        target_system=1,
        signing_key=KEY,
    )
    link = PymavlinkLink(settings, clock)
    await link.open()
    ap_cfg = AutopilotConfig(
        "px4", links=links_for_tests(api_remote_port=link.local_port), signing_key=KEY
    )
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fuzz.setblocking(False)
    try:
        async with MockAutopilot(ap_cfg, FreeVehicle(), clock) as ap, asyncio.TaskGroup() as tg:
            link_task = tg.create_task(link.run())
            await link.wait_connected(5.0)
            mode0 = ap.mode
            ports = {"mocap": mocap_port, "link": link.local_port}
            ap_ports = [ap.link_port("api"), ap.link_port("gcs")]
            rx.datagram_received(mocap_frame(10), ("127.0.0.1", 1))  # a first valid frame
            sent = 0
            for k, (dest, data) in enumerate(fuzz_datagrams(random.Random(20261212), N_DATAGRAMS)):
                port = ports.get(dest) or ap_ports[k % 2]
                try:
                    fuzz.sendto(data, ("127.0.0.1", port))
                    sent += 1
                except BlockingIOError:
                    pass
                if k % 50 == 49:
                    await asyncio.sleep(0.002)  # let the endpoints drain (no kernel drops)
                assert not ap.armed
                assert ap.attitude_target is None
                assert ap.position_target is None
            await asyncio.sleep(0.2)
            FED["udp_live"] = sent
            assert sent >= 2500
            # the mocap receiver: counted the garbage, takes the next valid frame
            assert rx.counters.rejected_total > 300
            assert rx.counters.rejected_total + rx.counters.stale + rx.counters.accepted >= 800
            # (a mutated copy may have claimed a newer frame number: the wire format has no
            # checksum; the estimator's gate is what keeps such a pose out of the control law)
            fuzz.sendto(mocap_frame(1_000_000), ("127.0.0.1", mocap_port))
            async with asyncio.timeout(5.0):
                obs = await rx.slot.take_newer()
                while obs.frame_number != 1_000_000:
                    obs = await rx.slot.take_newer()
            # the link: still connected to the autopilot, commands and parameters go through
            assert link.status().connected
            assert link.counters.rx_bad > 300  # forged / wrongly signed
            assert link.counters.rx_foreign > 100  # validly signed, another system
            ack = await link.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT))
            assert ack.accepted, ack
            assert await link.read_param("COM_OF_LOSS_T") is not None
            # the autopilot: never armed, same mode, no setpoint; everything counted, nothing raised
            assert not ap.armed
            assert ap.mode == mode0
            assert ap.attitude_target is None
            assert ap.counters.handler_errors == 0
            assert ap.counters.rx_bad_data + ap.counters.rx_bad_signature > 500
            assert not link.status().armed
            link_task.cancel()
    finally:
        fuzz.close()
        rx.close()
        await link.close()
