"""Mocap adapters: the mission's `mocap` section -> a receiver fed by the right protocol client.

    source = make_mocap_source(mission, clock, sim=opts.sim, port=0 if auto_ports else None)
    port = await source.open()          # the UDP port bound (the SITL emitter's target)
    receiver = source.receiver          # what FlightRuntime consumes (slot, counters, bodies)
    ...
    await source.close()

| system    | protocol                          | module     | default convention      |
|-----------|-----------------------------------|------------|-------------------------|
| sim       | flightapp SITL wire v1 (UDP)       | wire.py    | declared on the wire    |
| qualisys  | QTM RT protocol 1.25 (TCP or UDP)  | qualisys.py| z up, mm                |
| optitrack | NatNet 3.0-4.1 (multicast/unicast) | natnet.py  | y up ([x, -z, y]), m    |
| vicon     | Tracker UDP object stream          | vicon.py   | z up, mm                |
| motioncapture | libmotioncapture (Vicon DataStream SDK, VRPN, Qualisys, OptiTrack) | libmotioncapture.py | per backend: optitrack y up, others z up; m |

With `sim=True` alone the source decodes flightapp's SITL wire format on 127.0.0.1 whatever `system`
says. With `sim_peer` as well (flightapp fly --sim, flightapp mocap --sim) it is the configured
system's own adapter, reading the SITL world's emulator of that system
(flightapp.sim.mocap_servers.mission): the same code as in the lab, against a server on loopback.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from flightapp.clock import Clock
from flightapp.config.loader import Mission
from flightapp.config.schema import MocapConfig
from flightapp.mocap import libmotioncapture, natnet, qualisys, vicon
from flightapp.mocap.conventions import Y_UP, Z_UP, SourceConvention, parse_axes
from flightapp.mocap.receiver import BodyMap, MocapReceiver

DEFAULT_CONVENTION: dict[str, SourceConvention] = {
    "qualisys": SourceConvention(Z_UP, "mm"),
    "vicon": SourceConvention(Z_UP, "mm"),
    "optitrack": SourceConvention(Y_UP, "m"),
}
# libmotioncapture hands positions over in metres, in the system's own axes
MOTIONCAPTURE_CONVENTION: dict[str, SourceConvention] = {
    "optitrack": SourceConvention(Y_UP, "m"),
    "qualisys": SourceConvention(Z_UP, "m"),
    "vicon": SourceConvention(Z_UP, "m"),
    "vrpn": SourceConvention(Z_UP, "m"),
}
SITL_PORT = 5005


class MocapConfigError(ValueError):
    """The mocap section cannot be used as it stands (says why): e.g. a server host is missing."""


def convention_of(mcfg: MocapConfig) -> SourceConvention | None:
    """The source convention the adapter applies (None for the SITL format: declared per frame)."""
    if mcfg.system == "sim":
        return None
    if mcfg.system == "motioncapture":
        assert mcfg.backend is not None  # the schema requires it
        base = MOTIONCAPTURE_CONVENTION[mcfg.backend]
    else:
        base = DEFAULT_CONVENTION[mcfg.system]
    axes = parse_axes(mcfg.axes) if mcfg.axes is not None else base.axes
    return SourceConvention(axes, mcfg.unit or base.unit)


def body_map(mission: Mission) -> BodyMap:
    mcfg = mission.config.mocap
    a, b = mission.vehicle_ids
    return BodyMap(mcfg.bar_body, (mcfg.vehicle_bodies.get(a, a), mcfg.vehicle_bodies.get(b, b)))


@dataclass(frozen=True, slots=True)
class SimMocapPeer:
    """Where the SITL world's emulator of the configured system serves, on loopback."""

    host: str
    port: int  # QTM RT TCP port, NatNet command port (0: a push system, nothing to connect to)
    data_port: int | None = None  # NatNet multicast data port
    multicast_group: str | None = None


def adapter_name(mcfg: MocapConfig) -> str:
    """The adapter that reads `mcfg.system`'s frames (the summary's and the log's `adapter`)."""
    if mcfg.system == "qualisys":
        return (
            f"flightapp QtmClient (QTM RT {qualisys.PROTOCOL_VERSION}, {mcfg.transport or 'tcp'})"
        )
    if mcfg.system == "optitrack":
        return f"flightapp NatNetClient ({mcfg.transport or 'multicast'})"
    if mcfg.system == "vicon":
        return "flightapp ViconTrackerDecoder (Tracker UDP object stream)"
    if mcfg.system == "motioncapture":
        return f"libmotioncapture {mcfg.backend} (motioncapture worker process)"
    return "flightapp SITL wire v1 decoder"


def mocap_labels(mission: Mission) -> tuple[str, str]:
    """(system, adapter) of the mission's mocap input, as the flight log's start record says."""
    mcfg = mission.config.mocap
    return mcfg.system, adapter_name(mcfg)


@dataclass
class MocapSource:
    """A receiver plus whatever protocol client feeds it. `describe` is shown to the operator."""

    receiver: MocapReceiver
    system: str
    protocol: str
    listen: tuple[str, int] | None  # UDP socket the receiver binds (None: no datagram input)
    describe: list[str] = field(default_factory=list)
    _start: Callable[[], Awaitable[int | None]] | None = None
    _stop: Callable[[], Awaitable[None]] | None = None
    _tasks: list[asyncio.Task[None]] = field(default_factory=list)
    port: int | None = None
    client: (
        qualisys.QtmClient | natnet.NatNetClient | libmotioncapture.MotionCaptureClient | None
    ) = None

    async def open(self) -> int:
        """Bind / connect; returns the UDP port bound (0 if frames do not come over our socket)."""
        if self.listen is not None:
            self.port = await self.receiver.open(*self.listen)
        if self._start is not None:
            p = await self._start()
            if p is not None and self.port is None:
                self.port = p
        return self.port or 0

    def add_task(self, task: asyncio.Task[None]) -> None:
        self._tasks.append(task)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._tasks.clear()
        if self._stop is not None:
            await self._stop()
        self.receiver.close()


def make_mocap_source(
    mission: Mission,
    clock: Clock,
    *,
    sim: bool = False,
    listen: str | None = None,
    port: int | None = None,
    allow_from: frozenset[str] | None = None,
    sim_peer: SimMocapPeer | None = None,
) -> MocapSource:
    """The mission's mocap input. `listen`/`port` override the mission's (SITL: 127.0.0.1, 0);
    `sim_peer` (with sim): the configured system's adapter against the SITL world's emulator."""
    mcfg = mission.config.mocap
    if sim and sim_peer is not None and mcfg.system != "sim":
        update: dict[str, object] = {"host": sim_peer.host, "listen": "127.0.0.1"}
        if sim_peer.port:
            update["server_port"] = sim_peer.port
        if sim_peer.multicast_group is not None:
            update["multicast_group"] = sim_peer.multicast_group
        mcfg = mcfg.model_copy(update=update)
        data_port = sim_peer.data_port if sim_peer.data_port is not None else port
        src = _system_source(mission, mcfg, clock, "127.0.0.1", data_port, allow_from)
        src.describe[0] += " [SITL emulator]"
        return src
    return _system_source(
        mission, mcfg, clock, listen, port, allow_from, sitl_wire=sim or mcfg.system == "sim"
    )


def _system_source(
    mission: Mission,
    mcfg: MocapConfig,
    clock: Clock,
    listen: str | None,
    port: int | None,
    allow_from: frozenset[str] | None,
    sitl_wire: bool = False,
) -> MocapSource:
    bodies = body_map(mission)
    allow = allow_from
    if allow is None and mcfg.allow_from is not None:
        allow = frozenset(mcfg.allow_from)
    rx = MocapReceiver(bodies, clock, allow_from=allow)
    rx.system = mcfg.system
    rx.adapter = adapter_name(mcfg) if not sitl_wire else adapter_name(MocapConfig(system="sim"))
    set_fields = mcfg.model_fields_set
    host_l = listen if listen is not None else ("127.0.0.1" if sitl_wire else mcfg.listen)

    def udp_port(default: int) -> int:
        if port is not None:
            return port
        return mcfg.port if "port" in set_fields else default

    names = (
        f"bodies: bar = {bodies.bar!r}, {mission.vehicle_ids[0]} = {bodies.vehicles[0]!r}, "
        f"{mission.vehicle_ids[1]} = {bodies.vehicles[1]!r}"
    )
    if sitl_wire:
        p = udp_port(SITL_PORT)
        return MocapSource(
            rx,
            mcfg.system,
            "flightapp SITL wire v1",
            (host_l, p),
            [
                f"mocap: SITL wire format v1 on udp {host_l}:{p} (convention declared per frame)",
                names,
            ],
        )
    conv = convention_of(mcfg)
    assert conv is not None
    shown = f"frame: {conv.describe()}"
    if mcfg.system == "vicon":
        rx.decoder = vicon.ViconTrackerDecoder(conv, mcfg.rate_hz)
        rx.partial_frames = True
        p = udp_port(vicon.DEFAULT_PORT)
        return MocapSource(
            rx,
            "vicon",
            "Vicon Tracker UDP object stream",
            (host_l, p),
            [
                f"mocap: Vicon Tracker UDP object stream on udp {host_l}:{p} "
                "(no source timestamps: time = frame / rate_hz, latency unknown)",
                shown,
                names,
            ],
        )
    if mcfg.host is None:
        raise MocapConfigError(
            f"mocap.host: required for system {mcfg.system} (the server's address)"
        )
    if mcfg.system == "motioncapture":
        return _motioncapture_source(mcfg, mcfg.host, rx, clock, conv, shown, names)
    if mcfg.system == "qualisys":
        transport = mcfg.transport or "tcp"
        sport = mcfg.server_port or qualisys.DEFAULT_PORT
        udp = transport == "udp"
        src = MocapSource(
            rx,
            "qualisys",
            f"QTM RT {qualisys.PROTOCOL_VERSION} ({transport})",
            (host_l, udp_port(SITL_PORT)) if udp else None,
        )
        host = mcfg.host

        async def start_qtm() -> int | None:
            client = qualisys.QtmClient(
                rx, host, sport, conv, rate_hz=mcfg.rate_hz, udp_port=src.port if udp else None
            )
            src.client = client
            src.add_task(asyncio.create_task(client.run(), name="qtm-client"))
            return None

        src._start = start_qtm
        src.describe = [
            f"mocap: QTM RT {qualisys.PROTOCOL_VERSION} at tcp {host}:{sport}, 6D bodies at "
            f"{mcfg.rate_hz:g} Hz over {transport} (no latency in the protocol)",
            shown,
            names,
        ]
        return src
    # optitrack
    transport = mcfg.transport or "multicast"
    group = (mcfg.multicast_group or natnet.MULTICAST_GROUP) if transport == "multicast" else None
    version = natnet.parse_version(mcfg.natnet_version) if mcfg.natnet_version else None
    cport = mcfg.server_port or natnet.COMMAND_PORT
    dport = udp_port(natnet.DATA_PORT)
    client = natnet.NatNetClient(rx, mcfg.host, cport, dport, group, host_l, conv, version)
    src = MocapSource(rx, "optitrack", f"NatNet ({transport})", None)
    src.client = client

    async def start_nn() -> int | None:
        return await client.open()

    src._start, src._stop = start_nn, client.close
    where = f"multicast {group}:{dport}" if group else "unicast"
    src.describe = [
        f"mocap: NatNet from {mcfg.host}:{cport}, frames by {where}, version "
        f"{mcfg.natnet_version or 'from the server'}",
        shown,
        names,
    ]
    return src


def _motioncapture_source(
    mcfg: MocapConfig,
    host: str,
    rx: MocapReceiver,
    clock: Clock,
    conv: SourceConvention,
    shown: str,
    names: str,
) -> MocapSource:
    try:
        libmotioncapture.require()
    except libmotioncapture.MotionCaptureMissing as exc:
        raise MocapConfigError(str(exc)) from None
    assert mcfg.backend is not None  # the schema requires it
    options = libmotioncapture.library_options(
        mcfg.backend, host, mcfg.server_port, mcfg.listen, mcfg.backend_options
    )
    client = libmotioncapture.MotionCaptureClient(
        rx, mcfg.backend, options, conv, rx.bodies.names(), clock
    )
    src = MocapSource(rx, "motioncapture", f"libmotioncapture {mcfg.backend}", None)
    src.client = client

    async def start_mc() -> int | None:
        src.add_task(asyncio.create_task(client.run(), name="motioncapture-client"))
        return None

    src._start, src._stop = start_mc, client.close
    shown_opts = ", ".join(f"{k}={v}" for k, v in sorted(options.items()))
    src.describe = [
        f"mocap: libmotioncapture backend {mcfg.backend} ({shown_opts}) in a worker process; "
        "frames numbered and stamped on arrival (the binding gives no capture time or latency)",
        shown,
        names,
    ]
    return src
