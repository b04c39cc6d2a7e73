"""The pymavlink link over TCP and a serial line (a pty served by the mock autopilot): connect,
acknowledged commands, setpoints through, and reconnection when the line goes and comes back."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from flightapp.clock import WallClock
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.links.base import Backend, LinkSettings
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.mavlink.modes import Flavour
from flightapp.sim.autopilot import AutopilotConfig, LinkConfig, MockAutopilot
from flightapp.sim.autopilot.stream_transport import PtySerialLink
from flightapp.sim.free_vehicle import FreeVehicle

pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(60)]


def _settings(url: str) -> LinkSettings:
    return LinkSettings("v1", Backend.PYMAVLINK, Flavour.PX4, url, target_system=1)


async def _exercise(ap: MockAutopilot, link: PymavlinkLink) -> None:
    await link.wait_connected(5.0)
    assert await link.read_param("COM_OF_LOSS_T") is not None
    sp = AttitudeThrustSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, False, False)
    n0 = ap.counters.rx_messages
    for _ in range(20):
        link.send_attitude_target(sp)
        await asyncio.sleep(0.01)
    await asyncio.sleep(0.2)
    # every frame through the stream parser whole (and the autopilot took them as setpoints)
    assert ap.counters.rx_messages - n0 >= 20
    assert ap.attitude_target is not None
    assert ap.attitude_target.thrust == pytest.approx(0.3)
    assert ap.counters.rx_bad_data == 0
    assert link.counters.rx_bad == 0


async def test_tcp_link_connects_and_commands() -> None:
    clock = WallClock()
    cfg = AutopilotConfig("px4", links=[LinkConfig("api", 0, transport="tcp")])
    async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
        link = PymavlinkLink(_settings(f"tcpout://127.0.0.1:{ap.link_port('api')}"), clock)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(link.run())
            await _exercise(ap, link)
            assert link.endpoint_stats().connects == 1
            task.cancel()


async def test_tcp_client_retries_until_the_server_is_up() -> None:
    """tcpout before the autopilot listens: the backoff retries (on the clock) until it does."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    clock = WallClock()
    link = PymavlinkLink(_settings(f"tcpout://127.0.0.1:{port}"), clock)
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(link.run())
        await asyncio.sleep(0.5)  # a few refused attempts
        assert not link.status().connected
        cfg = AutopilotConfig("px4", links=[LinkConfig("api", port, transport="tcp")])
        async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
            await _exercise(ap, link)
        task.cancel()


async def test_tcpin_the_mock_connects_out_retries_and_comes_back_when_dropped() -> None:
    """The app listens (tcpin); the mock connects out as a companion would: before the app
    listens it retries with backoff, and when the connection drops it connects again."""
    from flightapp.mavlink.stream import free_tcp_port
    from flightapp.sim.autopilot.stream_transport import TcpClientLink

    port = free_tcp_port()
    clock = WallClock()
    cfg = AutopilotConfig(
        "px4", links=[LinkConfig("api", 0, remote_port=port, transport="tcp_client")]
    )
    async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
        out = ap.endpoint.links["api"].link
        assert isinstance(out, TcpClientLink)
        await asyncio.sleep(0.5)  # refused: nobody listens yet (0.1 + 0.2 s of backoff)
        assert out.connects == 0
        link = PymavlinkLink(_settings(f"tcpin://127.0.0.1:{port}"), clock)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(link.run())
            await _exercise(ap, link)
            assert out.connects == 1
            out.drop_connection()
            await asyncio.sleep(0.3)
            assert out.disconnects == 1
            await asyncio.sleep(0.5)  # its next attempt, after 0.1 s, is accepted
            assert out.connects == 2
            assert link.endpoint_stats().connects == 2
            await _exercise(ap, link)
            task.cancel()


async def test_serial_link_through_a_pty_and_back_after_it_vanishes(tmp_path: Path) -> None:
    clock = WallClock()
    dev = tmp_path / "ttyMOCK0"
    cfg = AutopilotConfig(
        "px4", links=[LinkConfig("api", 0, transport="pty", device_path=str(dev))]
    )
    async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
        link = PymavlinkLink(_settings(f"serial://{dev}:921600"), clock)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(link.run())
            await _exercise(ap, link)
            line = ap.endpoint.links["api"].link
            assert isinstance(line, PtySerialLink)
            line.vanish(1.0)
            await asyncio.sleep(0.3)
            assert not dev.exists()
            assert link.endpoint_stats().disconnects == 1
            await asyncio.sleep(2.5)  # back after 1 s; the link reopens it within 0.2 s
            assert link.status().connected
            assert link.endpoint_stats().connects == 2
            await _exercise(ap, link)
            task.cancel()


async def test_a_saturated_serial_line_drops_stale_frames_not_queues_them(tmp_path: Path) -> None:
    """A 57600-baud line (5760 B/s, emulated) offered the paper mission's uplink (100 Hz
    SET_ATTITUDE_TARGET + 30 Hz vision, 8991 B/s by the budget): the line carries what it can,
    the rest is dropped at the sender and counted; what waits never grows past its bound."""
    clock = WallClock()
    dev = tmp_path / "ttyRADIO"
    cfg = AutopilotConfig(
        "px4",
        links=[LinkConfig("api", 0, transport="pty", device_path=str(dev), bytes_per_s=5760.0)],
    )
    async with MockAutopilot(cfg, FreeVehicle(), clock) as ap:
        link = PymavlinkLink(_settings(f"serial://{dev}:57600"), clock)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(link.run())
            await link.wait_connected(5.0)
            line = ap.endpoint.links["api"].link
            rx0, stats = line.rx_bytes, link.endpoint_stats()
            tx0, drop0 = stats.tx_bytes, stats.tx_dropped_queue
            sp = AttitudeThrustSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, False, False)
            t0, queue_max, share_max = clock.now(), 0, 0.0
            for k in range(300):  # 3 s at 100 Hz
                link.send_attitude_target(sp)
                if k % 3 == 0:
                    link.send_vision(np.zeros(3), (0.0, 0.0, 0.0))
                queue_max = max(queue_max, link.queue_bytes)
                share_max = max(share_max, link.status().link_tx_drop_fraction)
                await asyncio.sleep(0.01)
            dt = clock.now() - t0
            offered = (300 * 51 + 100 * 129) / dt  # [B/s] the frames' sizes (budget: 51, 129 B)
            carried = (line.rx_bytes - rx0) / dt
            sent = (stats.tx_bytes - tx0) / dt
            dropped = stats.tx_dropped_queue - drop0
            print(f"offered {offered:.0f} B/s, sent {sent:.0f}, carried {carried:.0f}, "
                  f"dropped {dropped} frames, queue max {queue_max} B, "
                  f"dropped share of setpoints max {share_max:.2f}")
            assert offered > 5760.0  # the test saturates the line (a slow host offers less)
            assert carried <= 5760.0 * 1.1, carried  # the line's rate, give or take a tick
            assert carried >= 5760.0 * 0.85, carried  # and it is used
            assert sent <= 5760.0 * 1.1 + link._ep.max_queue_bytes / dt, sent
            assert dropped > 0  # the excess dropped at the sender, counted
            assert queue_max <= link._ep.max_queue_bytes, queue_max  # never more waits
            # what the supervisor sees (rule link_saturated: > 0.1 for 1 s in flight); here the
            # drops fall mostly on the larger vision frames (printed; not asserted: it depends on
            # how the host paces the sends)
            assert 0.0 <= share_max <= 1.0
            task.cancel()



async def test_tcpin_serves_the_newest_client() -> None:
    """tcpin: flightapp listens (a companion computer's router connects to it); a second client
    replaces the first, whose connection is closed."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    clock = WallClock()
    link = PymavlinkLink(_settings("tcpin://127.0.0.1:0"), clock)
    await link.open()
    port = link.local_port
    enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(enc.heartbeat_encode(2, 12, 0, 0, 3).pack(enc))
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(link.run())
        r1, w1 = await asyncio.open_connection("127.0.0.1", port)
        w1.write(hb)
        await link.wait_connected(5.0)
        assert await asyncio.wait_for(r1.read(1), 3.0)  # our HEARTBEAT comes back to it
        r2, w2 = await asyncio.open_connection("127.0.0.1", port)
        w2.write(hb)
        await asyncio.sleep(0.2)
        assert await asyncio.wait_for(r1.read(), 3.0) is not None  # closed: read to EOF
        assert r1.at_eof()
        assert await asyncio.wait_for(r2.read(1), 3.0)  # the link now talks to the new client
        assert link.endpoint_stats().connects == 2
        w1.close()
        w2.close()
        task.cancel()


async def test_the_dropped_share_of_setpoints_is_what_the_supervisor_sees() -> None:
    """status().link_tx_drop_fraction follows the setpoints the endpoint drops at its bound."""
    from flightapp.clock import ManualClock
    from flightapp.mavlink.udp import EndpointStats

    class FullLine:
        stats = EndpointStats()
        full = True

        def send(self, data: bytes) -> bool:
            if self.full:
                self.stats.tx_dropped_queue += 1
            return not self.full

    link = PymavlinkLink(_settings("serial:///dev/ttyNONE:57600"), ManualClock())
    line = FullLine()
    link._ep = line  # type: ignore[assignment]
    sp = AttitudeThrustSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, False, False)
    assert link.status().link_tx_drop_fraction == 0.0
    for _ in range(60):
        link.send_attitude_target(sp)
    assert link.status().link_tx_drop_fraction > 0.9  # every one dropped: saturated
    line.full = False
    for _ in range(100):
        link.send_attitude_target(sp)
    assert link.status().link_tx_drop_fraction < 0.01  # the line recovered

