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

With `sim=True` (flightapp fly --sim) the SITL world's emitter speaks the SITL wire format, so the
source decodes that whatever `system` says (the mission names the real system it will fly with);
`sim_format` selects another emitter format for adapter tests of the SITL stack.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from flightapp.clock import Clock
from flightapp.config.loader import Mission
from flightapp.config.schema import MocapConfig
from flightapp.mocap import natnet, qualisys, vicon
from flightapp.mocap.conventions import Y_UP, Z_UP, SourceConvention, parse_axes
from flightapp.mocap.receiver import BodyMap, MocapReceiver

DEFAULT_CONVENTION: dict[str, SourceConvention] = {
    "qualisys": SourceConvention(Z_UP, "mm"),
    "vicon": SourceConvention(Z_UP, "mm"),
    "optitrack": SourceConvention(Y_UP, "m"),
}
SITL_PORT = 5005


class MocapConfigError(ValueError):
    """The mocap section cannot be used as it stands (says why): e.g. a server host is missing."""


def convention_of(mcfg: MocapConfig) -> SourceConvention | None:
    """The source convention the adapter applies (None for the SITL format: declared per frame)."""
    if mcfg.system == "sim":
        return None
    base = DEFAULT_CONVENTION[mcfg.system]
    axes = parse_axes(mcfg.axes) if mcfg.axes is not None else base.axes
    return SourceConvention(axes, mcfg.unit or base.unit)


def body_map(mission: Mission) -> BodyMap:
    mcfg = mission.config.mocap
    a, b = mission.vehicle_ids
    return BodyMap(mcfg.bar_body, (mcfg.vehicle_bodies.get(a, a), mcfg.vehicle_bodies.get(b, b)))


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
    client: qualisys.QtmClient | natnet.NatNetClient | None = None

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
) -> MocapSource:
    """The mission's mocap input. `listen`/`port` override the mission's (SITL: 127.0.0.1, 0)."""
    mcfg = mission.config.mocap
    bodies = body_map(mission)
    allow = allow_from
    if allow is None and mcfg.allow_from is not None:
        allow = frozenset(mcfg.allow_from)
    rx = MocapReceiver(bodies, clock, allow_from=allow)
    set_fields = mcfg.model_fields_set
    host_l = listen if listen is not None else ("127.0.0.1" if sim else mcfg.listen)

    def udp_port(default: int) -> int:
        if port is not None:
            return port
        return mcfg.port if "port" in set_fields else default

    names = (
        f"bodies: bar = {bodies.bar!r}, {mission.vehicle_ids[0]} = {bodies.vehicles[0]!r}, "
        f"{mission.vehicle_ids[1]} = {bodies.vehicles[1]!r}"
    )
    if sim or mcfg.system == "sim":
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
