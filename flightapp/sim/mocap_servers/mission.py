"""The SITL world's mocap output for a mission: the emulator of the configured `mocap.system`.

`flightapp fly --sim` and `flightapp mocap --sim` stream the world's poses through it, so the
flight reads them with the adapter it uses in the lab (flightapp.mocap.adapters, `sim_peer`):

| mocap.system | emulator | the adapter reading it |
|---|---|---|
| sim | SitlUdpSink (SITL wire v1) | the SITL wire decoder |
| qualisys | QtmServer (TCP; frames over TCP or UDP as configured) | QtmClient |
| optitrack | NatNetServer (multicast or unicast as configured) | NatNetClient |
| vicon | ViconTrackerSink (UDP push) | ViconTrackerDecoder |
| motioncapture, backend qualisys | QtmServer | libmotioncapture's Qualisys SDK |
| motioncapture, backend optitrack | NatNetServer, multicast (what that backend reads) | libmotioncapture's NatNet client |

Each emulator sends in the mission's configured axes (and the system's native unit: mm for QTM and
Vicon unless `unit` says otherwise), so a y-up or millimetre convention is exercised end to end.
libmotioncapture's vicon (DataStream SDK) and vrpn backends have no emulator here: refused.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightapp.clock import Clock
from flightapp.config.loader import Mission
from flightapp.mavlink.udp import free_udp_port
from flightapp.mocap import natnet
from flightapp.mocap.adapters import (
    MocapSource,
    SimMocapPeer,
    body_map,
    convention_of,
    make_mocap_source,
)
from flightapp.mocap.conventions import SourceConvention
from flightapp.sim.mocap_servers.base import FrameSink, SitlUdpSink
from flightapp.sim.mocap_servers.natnet_server import NatNetServer
from flightapp.sim.mocap_servers.qtm_server import QtmServer
from flightapp.sim.mocap_servers.vicon_server import ViconTrackerSink

HOST = "127.0.0.1"


class SimMocapError(ValueError):
    """The configured mocap system has no SITL emulator (says which and what to use instead)."""


@dataclass
class SimMocap:
    """The world's emulator of the mission's system. `peer`: where a client connects (port 0 for
    Vicon Tracker, which pushes; None for the SITL wire format); `aim()` points a push system at the
    receiver once it is bound."""

    sink: FrameSink
    peer: SimMocapPeer | None
    describe: str

    def aim(self, target: tuple[str, int]) -> None:
        if isinstance(self.sink, SitlUdpSink | ViconTrackerSink):
            self.sink.target = target
            self.describe = f"{self.describe} -> udp {target[0]}:{target[1]}"


async def start_sim_mocap(mission: Mission, *, auto_ports: bool) -> SimMocap:
    """Build and start (bind) the emulator of the mission's mocap system on loopback. With
    `auto_ports` every port is OS-chosen; else the mission's (or the system's default) ports."""
    mcfg = mission.config.mocap
    names = list(body_map(mission).names())
    if mcfg is None or mcfg.system == "sim":
        return SimMocap(SitlUdpSink((HOST, 0)), None, "SITL wire v1")
    conv = convention_of(mcfg)
    assert conv is not None
    system, backend = mcfg.system, mcfg.backend
    if system == "vicon":
        sink = ViconTrackerSink((HOST, 0), names, conv)
        return SimMocap(sink, SimMocapPeer(HOST, 0), "Vicon Tracker emulator")
    if system == "qualisys" or backend == "qualisys":
        # libmotioncapture hands QTM's millimetres over in metres: the server speaks QTM's mm
        qconv = SourceConvention(conv.axes, "mm") if system == "motioncapture" else conv
        port = 0 if auto_ports else (mcfg.server_port or 22223)
        qtm = QtmServer(HOST, port, names, qconv)
        await qtm.start()
        return SimMocap(
            qtm, SimMocapPeer(HOST, qtm.port), f"QTM RT emulator at tcp {HOST}:{qtm.port}"
        )
    if system == "optitrack" or backend == "optitrack":
        multicast = system == "motioncapture" or (mcfg.transport or "multicast") == "multicast"
        group = (mcfg.multicast_group or natnet.MULTICAST_GROUP) if multicast else None
        data_port = natnet.DATA_PORT
        if auto_ports:
            data_port = free_udp_port(HOST)
        elif "port" in mcfg.model_fields_set:
            data_port = mcfg.port
        version = natnet.parse_version(mcfg.natnet_version) if mcfg.natnet_version else (4, 1)
        cport = 0 if auto_ports else (mcfg.server_port or natnet.COMMAND_PORT)
        nn = NatNetServer(HOST, cport, names, version, group, data_port, conv)
        await nn.start()
        where = f"multicast {group}:{data_port}" if group else "unicast"
        return SimMocap(
            nn,
            SimMocapPeer(HOST, nn.command_port, data_port if group else None, group),
            f"NatNet {version[0]}.{version[1]} emulator at udp {HOST}:{nn.command_port}, {where}",
        )
    raise SimMocapError(
        f"mocap.backend {backend}: no SITL emulator for libmotioncapture's {backend} backend "
        "(Vicon DataStream SDK, VRPN); fly motioncapture in SITL through its qualisys or optitrack "
        "backend, e.g. --set mocap.backend=qualisys"
    )


async def open_sim_mocap_source(
    mission: Mission, clock: Clock, *, auto_ports: bool
) -> tuple[SimMocap, MocapSource, int]:
    """The emulator of the mission's system, started, and the flight's source reading it, opened
    (and the emulator aimed at it if it pushes); returns both and the receiver's UDP port (the
    world's mocap target). `flightapp fly --sim` and `flightapp mocap --sim` both start here."""
    sim_mocap = await start_sim_mocap(mission, auto_ports=auto_ports)
    try:
        source = make_mocap_source(
            mission, clock, sim=True, port=0 if auto_ports else None, sim_peer=sim_mocap.peer
        )
        port = await source.open()
    except BaseException:
        await sim_mocap.sink.close()
        raise
    sim_mocap.aim((HOST, port))
    return sim_mocap, source, port
