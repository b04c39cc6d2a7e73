"""Emulators of the mocap systems' servers, speaking their real wire protocols (docs/mocap.md).

Each is a frame sink for the SITL mocap emitter (flightapp.sim.mocap_emitter): it takes world-frame
frames (ENU, z up, m), converts them to the system's convention and serves or pushes them as that
system does: `QtmServer` (QTM RT protocol over TCP/UDP), `NatNetServer` (Motive's NatNet command
port, multicast or unicast frames), `ViconTrackerSink` (Tracker's UDP object stream), `SitlUdpSink`
(flightapp's own wire format). `make_sink(format, ...)` builds one by name.
"""

from flightapp.sim.mocap_servers.base import FrameSink, SitlUdpSink, make_sink
from flightapp.sim.mocap_servers.natnet_server import NatNetServer
from flightapp.sim.mocap_servers.qtm_server import QtmServer
from flightapp.sim.mocap_servers.vicon_server import ViconTrackerSink

__all__ = ["FrameSink", "NatNetServer", "QtmServer", "SitlUdpSink", "ViconTrackerSink", "make_sink"]
