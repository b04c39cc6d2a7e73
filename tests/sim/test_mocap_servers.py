"""SITL emitter -> each system's server emulator (real wire protocol) -> the flight adapter -> receiver.

The decode path exercised here is the one a real flight uses: MocapReceiver with the adapter's
decoder/client from flightapp.mocap, fed over loopback sockets with OS-chosen ports.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import math
from collections.abc import AsyncIterator
from dataclasses import dataclass

import numpy as np
import pytest

from flightapp.clock import WallClock
from flightapp.mocap.conventions import Y_UP, SourceConvention
from flightapp.mocap.libmotioncapture import MotionCaptureClient, library_options
from flightapp.mocap.natnet import NatNetClient
from flightapp.mocap.qualisys import QtmClient
from flightapp.mocap.receiver import BodyMap, MocapObservation, MocapReceiver
from flightapp.mocap.vicon import ViconTrackerDecoder
from flightapp.sim.mocap_emitter import EmitterConfig, MocapEmitter
from flightapp.sim.mocap_servers import NatNetServer, QtmServer, ViconTrackerSink
from tests.mocap.waiting import wait_for

BODIES = BodyMap("bar", ("astec", "tarot"))
S = math.sqrt(0.5)


@dataclass(frozen=True)
class P:
    name: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


# a yawed, tilted bar and two vehicles: non-trivial orientations catch axis/handedness mistakes
_QBAR = (math.cos(0.2), math.sin(0.2) * 0.6, 0.0, math.sin(0.2) * 0.8)
POSES = [
    P("bar", (0.25, -0.4, 0.9), _QBAR),
    P("astec", (1.1, 0.2, 2.0), (math.cos(0.5), 0.0, 0.0, math.sin(0.5))),
    P("tarot", (-0.9, -0.3, 1.7), (S, 0.0, S, 0.0)),
]


def source() -> list[P]:
    return POSES


def _same_rotation(q: np.ndarray, ref: tuple[float, float, float, float]) -> float:
    return 1.0 - abs(float(np.dot(q, np.asarray(ref))))


def check(obs: MocapObservation, tol: float = 2e-4) -> None:
    poses = [obs.bar, *obs.vehicles]
    for got, ref in zip(poses, POSES, strict=True):
        assert got is not None, ref.name
        assert np.allclose(got.position, ref.position, atol=tol), (ref.name, got.position)
        assert _same_rotation(got.q_wxyz, ref.quaternion) < 1e-6, (ref.name, got.q_wxyz)


async def _run_until(
    rx: MocapReceiver, emitter: MocapEmitter, n: int = 20, within: float = 5.0
) -> MocapObservation:
    task = asyncio.create_task(emitter.run())
    try:
        async with asyncio.timeout(within):
            while True:
                obs = await rx.slot.take_newer()
                if obs.seq >= n and all(p is not None for p in (obs.bar, *obs.vehicles)):
                    return obs
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task


@pytest.mark.asyncio
@pytest.mark.parametrize("transport", ["tcp", "udp"])
async def test_qtm_end_to_end(transport: str) -> None:
    clock = WallClock()
    server = QtmServer("127.0.0.1", 0, [p.name for p in POSES])
    emitter = MocapEmitter(
        source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=200, latency_s=0.001), sink=server
    )
    rx = MocapReceiver(BODIES, clock)
    udp_port = await rx.open("127.0.0.1", 0) if transport == "udp" else None
    task = asyncio.create_task(emitter.run())
    await wait_for(lambda: server._server is not None)
    client = QtmClient(
        rx, "127.0.0.1", server.port, SourceConvention(unit="mm"), rate_hz=100, udp_port=udp_port
    )
    ctask = asyncio.create_task(client.run())
    try:
        async with asyncio.timeout(5):
            while True:
                obs = await rx.slot.take_newer()
                if obs.seq >= 10 and obs.bar is not None:
                    break
        check(obs, tol=2e-6 * 1000)  # float32 millimetres
        assert client.status.body_names == ("bar", "astec", "tarot")
        assert any(c.startswith("StreamFrames Frequency:100") for c in server.commands)
        # decimated to 100 Hz from 200 Hz: frame numbers step by 2
        assert rx.counters.missed >= rx.counters.accepted - 2
        assert obs.t_source > 0
        assert obs.latency == 0.0  # QTM gives no latency
    finally:
        ctask.cancel()
        task.cancel()
        await asyncio.gather(ctask, task, return_exceptions=True)
        rx.close()


@pytest.mark.asyncio
@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
async def test_natnet_unicast_end_to_end(version: tuple[int, int]) -> None:
    clock = WallClock()
    server = NatNetServer("127.0.0.1", 0, [p.name for p in POSES], version=version)
    emitter = MocapEmitter(
        source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=100, latency_s=0.003), sink=server
    )
    rx = MocapReceiver(BODIES, clock)
    task = asyncio.create_task(emitter.run())
    await wait_for(lambda: server._cmd is not None)
    client = NatNetClient(
        rx,
        "127.0.0.1",
        server.command_port,
        multicast_group=None,
        local="127.0.0.1",
        convention=SourceConvention(Y_UP, "m"),
        keepalive_s=0.2,
    )
    await client.open()
    try:
        async with asyncio.timeout(5):
            while True:
                obs = await rx.slot.take_newer()
                if obs.bar is not None and obs.vehicles[1] is not None:
                    break
        check(obs, tol=1e-6)
        assert client.server_info is not None
        assert client.server_info.natnet_version[:2] == version
        assert obs.latency == pytest.approx(0.003, abs=1e-6)  # (transmit - mid-exposure) / clock
        assert rx.counters.control >= 2  # server info + model definitions
    finally:
        await client.close()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@pytest.mark.asyncio
async def test_natnet_multicast_end_to_end() -> None:
    clock = WallClock()
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        data_port = s.getsockname()[1]
    group = "239.255.42.99"
    server = NatNetServer(
        "127.0.0.1", 0, [p.name for p in POSES], multicast_group=group, data_port=data_port
    )
    emitter = MocapEmitter(source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=100), sink=server)
    rx = MocapReceiver(BODIES, clock)
    task = asyncio.create_task(emitter.run())
    await wait_for(lambda: server._cmd is not None)
    client = NatNetClient(rx, "127.0.0.1", server.command_port, data_port, group, "127.0.0.1")
    await client.open()
    try:
        async with asyncio.timeout(5):
            while True:
                obs = await rx.slot.take_newer()
                if obs.bar is not None and obs.vehicles[1] is not None:
                    break
        check(obs, tol=1e-6)
    finally:
        await client.close()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@pytest.mark.asyncio
@pytest.mark.parametrize("per_packet", [255, 1])
async def test_vicon_end_to_end(per_packet: int) -> None:
    clock = WallClock()
    rx = MocapReceiver(
        BODIES, clock, decoder=ViconTrackerDecoder(SourceConvention(unit="mm"), 100.0)
    )
    rx.partial_frames = True
    port = await rx.open("127.0.0.1", 0)
    sink = ViconTrackerSink(
        ("127.0.0.1", port), [p.name for p in POSES], items_per_packet=per_packet
    )
    emitter = MocapEmitter(
        source, ("127.0.0.1", port), clock, EmitterConfig(rate_hz=100), sink=sink
    )
    try:
        obs = await _run_until(rx, emitter, n=10)
        check(obs, tol=1e-9)
        if per_packet == 1:
            assert rx.counters.merged > 0
    finally:
        rx.close()


# ---------------------------------------------------------------- independent clients
# The vendors' / third-party Python clients talk to our emulators: the emulators speak the
# protocol as others implement it, not only as we read it (skipped where the package is absent).
@pytest.mark.asyncio
async def test_qtm_emulator_serves_the_official_qtm_rt_sdk() -> None:
    qtm_rt = pytest.importorskip("qtm_rt")
    from flightapp.mocap.conventions import quat_to_matrix

    clock = WallClock()
    server = QtmServer("127.0.0.1", 0, [p.name for p in POSES])
    emitter = MocapEmitter(source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=100), sink=server)
    task = asyncio.create_task(emitter.run())
    await wait_for(lambda: server._server is not None)
    try:
        conn = await qtm_rt.connect("127.0.0.1", port=server.port, version="1.25", timeout=3)
        assert conn is not None
        xml = await conn.get_parameters(parameters=["6d"])
        assert b"<Name>astec</Name>" in xml
        got: list[object] = []
        await conn.stream_frames(components=["6d"], on_packet=got.append)
        await wait_for(lambda: len(got) >= 3, 3)
        await conn.stream_frames_stop()
        conn.disconnect()
        _info, bodies = got[-1].get_6d()  # type: ignore[attr-defined]
        pos, rot = bodies[0]
        assert (pos.x, pos.y, pos.z) == pytest.approx((250.0, -400.0, 900.0), abs=1e-3)
        r = quat_to_matrix(_QBAR)
        column_major = [r[row][col] for col in range(3) for row in range(3)]
        assert list(rot.matrix) == pytest.approx(column_major, abs=1e-6)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@pytest.mark.asyncio
async def test_natnet_emulator_serves_the_natnet_package() -> None:
    natnet = pytest.importorskip("natnet")
    clock = WallClock()
    server = NatNetServer("127.0.0.1", 0, [p.name for p in POSES], version=(3, 1))
    emitter = MocapEmitter(source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=100), sink=server)
    task = asyncio.create_task(emitter.run())
    await wait_for(lambda: server._cmd is not None)
    frames: list[object] = []
    descs: list[object] = []
    client = natnet.NatNetClient(
        server_ip_address="127.0.0.1",
        local_ip_address="127.0.0.1",
        command_port=server.command_port,
        use_multicast=False,
    )
    client.on_data_frame_received_event.handlers.append(frames.append)
    client.on_data_description_received_event.handlers.append(descs.append)
    try:
        await asyncio.to_thread(client.connect, 3.0)
        client.request_modeldef()
        async with asyncio.timeout(3):
            while len(frames) < 3 or not descs:
                await asyncio.to_thread(client.update_sync)
                await asyncio.sleep(0.02)
        assert [rb.name for rb in descs[-1].rigid_bodies] == ["bar", "astec", "tarot"]  # type: ignore[attr-defined]
        rb = frames[-1].rigid_bodies[0]  # type: ignore[attr-defined]
        assert rb.tracking_valid
        assert tuple(rb.pos) == pytest.approx((0.25, 0.9, 0.4), abs=1e-6)  # y-up: (x, z, -y)
    finally:
        await asyncio.to_thread(client.shutdown)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@pytest.mark.asyncio
async def test_qtm_corrupt_tcp_stream_reconnects_and_counts() -> None:
    from flightapp.mocap.qualisys import QtmEvent

    clock = WallClock()
    server = QtmServer("127.0.0.1", 0, [p.name for p in POSES])
    await server.start()
    rx = MocapReceiver(BODIES, clock)
    client = QtmClient(rx, "127.0.0.1", server.port, reconnect_s=0.05)
    ctask = asyncio.create_task(client.run())
    try:
        await wait_for(lambda: client.status.connected, 3)
        server.event(QtmEvent.CAPTURE_STARTED)
        server.inject(b"\x04\x00\x00\x00\x03\x00\x00\x00")  # size 4 < header: the stream is lost
        await wait_for(lambda: client.status.connects >= 2 and client.status.connected, 3)
        assert rx.counters.rejected["bad_size"] == 1
        assert client.status.events == 1
    finally:
        ctask.cancel()
        await asyncio.gather(ctask, return_exceptions=True)
        await server.close()


@pytest.mark.asyncio
async def test_emitter_output_option_builds_the_sink() -> None:
    clock = WallClock()
    rx = MocapReceiver(
        BODIES, clock, decoder=ViconTrackerDecoder(SourceConvention(unit="mm"), 100.0)
    )
    rx.partial_frames = True
    port = await rx.open("127.0.0.1", 0)
    emitter = MocapEmitter(
        source, ("127.0.0.1", port), clock, EmitterConfig(rate_hz=100, output="vicon")
    )
    try:
        obs = await _run_until(rx, emitter, n=5)
        check(obs, tol=1e-9)
        assert isinstance(emitter.sink, ViconTrackerSink)
    finally:
        rx.close()
    with pytest.raises(ValueError, match="output"):
        EmitterConfig(output="vrpn")


# ---------------------------------------------------------------- libmotioncapture (vendor SDKs)
# libmotioncapture's Qualisys backend is Qualisys' C++ RT SDK; its OptiTrack backend is its own NatNet
# client. Each runs in flightapp's worker process (as `mocap.system: motioncapture` does) against
# our emulator, side by side with flightapp's own client of the same emulator: both must read the
# source poses. What the SDKs needed from the emulators: QTM protocol 1.19's 6D parameters layout
# (a <Bodies> count, RGBColor, points, Euler definition), the 6DEuler and 3DNoLabels components, UDP
# streaming to the SDK's fixed port; NatNet's server info with its data port and multicast group.
needs_motioncapture = pytest.mark.skipif(
    importlib.util.find_spec("motioncapture") is None,
    reason="the optional motioncapture package is not installed (pip install 'flightapp[motioncapture]')",
)


async def _first_full(rx: MocapReceiver, n: int = 5, within: float = 10.0) -> MocapObservation:
    async with asyncio.timeout(within):
        while True:
            obs = await rx.slot.take_newer()
            if obs.seq >= n and all(p is not None for p in (obs.bar, *obs.vehicles)):
                return obs


@contextlib.asynccontextmanager
async def _emitting(server: QtmServer | NatNetServer, clock: WallClock) -> AsyncIterator[None]:
    """The emitter streams POSES through `server` (started) until the block ends."""
    await server.start()  # before the emitter: its run() then finds it started
    emitter = MocapEmitter(source, ("127.0.0.1", 0), clock, EmitterConfig(rate_hz=100), sink=server)
    task = asyncio.create_task(emitter.run())
    try:
        yield
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@contextlib.asynccontextmanager
async def _vendor(
    backend: str, server_port: int, conv: SourceConvention, clock: WallClock
) -> AsyncIterator[tuple[MocapReceiver, MotionCaptureClient]]:
    """libmotioncapture's `backend` in flightapp's worker process, feeding its own receiver."""
    rx = MocapReceiver(BODIES, clock)
    opts = library_options(backend, "127.0.0.1", server_port, "127.0.0.1", {})
    client = MotionCaptureClient(rx, backend, opts, conv, BODIES.names(), clock)
    task = asyncio.create_task(client.run())
    try:
        yield rx, client
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await client.close()


@needs_motioncapture
@pytest.mark.asyncio
async def test_libmotioncapture_qualisys_sdk_reads_the_qtm_emulator() -> None:
    clock = WallClock()
    server = QtmServer("127.0.0.1", 0, [p.name for p in POSES])
    own_rx = MocapReceiver(BODIES, clock)
    async with _emitting(server, clock):
        own = asyncio.create_task(
            QtmClient(own_rx, "127.0.0.1", server.port, SourceConvention(unit="mm")).run()
        )
        # the SDK's millimetres come out of the library in metres
        async with _vendor("qualisys", server.port, SourceConvention(unit="m"), clock) as (rx, mc):
            try:
                check(await _first_full(rx), tol=1e-4)  # float32 mm -> m
                check(await _first_full(own_rx), tol=1e-4)
            finally:
                own.cancel()
                await asyncio.gather(own, return_exceptions=True)
            assert mc.status.connected
            assert not rx.counters.rejected
    assert "Version 1.19" in server.commands  # the SDK's protocol version, not ours (1.25)
    assert any("6DEuler" in c for c in server.commands)


@needs_motioncapture
@pytest.mark.asyncio
@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
async def test_libmotioncapture_optitrack_reads_the_natnet_emulator(
    version: tuple[int, int],
) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        data_port = s.getsockname()[1]
    group = "239.255.42.99"
    clock = WallClock()
    server = NatNetServer(
        "127.0.0.1", 0, [p.name for p in POSES], version, multicast_group=group, data_port=data_port
    )
    own_rx = MocapReceiver(BODIES, clock)
    async with _emitting(server, clock):
        own = NatNetClient(own_rx, "127.0.0.1", server.command_port, data_port, group, "127.0.0.1")
        await own.open()
        # Motive's y-up metres, as the library hands them over
        conv = SourceConvention(Y_UP, "m")
        async with _vendor("optitrack", server.command_port, conv, clock) as (rx, mc):
            try:
                check(await _first_full(rx), tol=1e-6)
                check(await _first_full(own_rx), tol=1e-6)
            finally:
                await own.close()
            assert mc.status.connected
            assert not rx.counters.rejected
