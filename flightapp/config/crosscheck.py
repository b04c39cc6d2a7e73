"""Checks across the two vehicles' links, and the connection-URL grammar MAVSDK accepts.

Pure: the strings of the document only (the fly path's socket probe is in runtime.launch). Each
check returns (field path under `vehicles`, reason) pairs for `raise_issues`.

What counts as a conflict (docs/config.md, "Checks across vehicles"):

- the same MAVLink system id on both vehicles, whatever their links: MAVLink addresses a vehicle by
  its system id, and a lab's ground station or mavlink-router merges the links, after which two
  autopilots with one id cannot be told apart (commands reach both, telemetry interleaves);
- two listening UDP links on one port and overlapping addresses (0.0.0.0 overlaps every address):
  the second bind fails (EADDRINUSE), or with SO_REUSEADDR the datagrams split between the sockets;
- two sending UDP links to the same host and port, or two identical non-UDP URLs (one TCP endpoint,
  one serial device): that is one autopilot, not two.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Sequence

from flightapp.config.fields import Loc
from flightapp.config.vehicle import VehicleConfig
from flightapp.mavlink.url import UdpUrl, parse_udp_url

# --------------------------------------------------------------------------- the MAVSDK grammar

# Measured against MAVSDK 4.1.0 (Mavsdk.add_any_connection in the venv; docs/config.md lists the
# probes): udpin/tcpin need an IPv4 literal (a hostname is a SOCKET_ERROR, an empty host or port 0
# CONNECTION_URL_INVALID); udpout needs a host that is not 0.0.0.0; every port is 1..65535 in
# decimal digits; a serial path starts with '/' (or is COMn) and its baud rate is one MAVSDK maps
# to termios.
_MAVSDK_FORM = re.compile(
    r"^(?P<scheme>udp|udpin|udpout|tcp|tcpin|tcpout|serial|serial_flowcontrol)://(?P<rest>.*)$"
)
_HOST_PORT = re.compile(r"^(?P<host>[^:/?#\s]*):(?P<port>[0-9]+)$")
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?"
_HOSTNAME = re.compile(rf"^(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*$")
_SERIAL = re.compile(r"^(?P<path>/[^:\s]+|COM[0-9]+):(?P<baud>[0-9]+)$")
# the rates MAVSDK 4.1.0 maps to termios (measured: 9600 .. 4000000; 4800 and below, and rates
# between these, are BAUDRATE_UNKNOWN)
BAUD_RATES = frozenset(
    (
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        576000,
        921600,
        1000000,
        1152000,
        1500000,
        2000000,
        2500000,
        3000000,
        3500000,
        4000000,
    )
)
_EXAMPLES = (
    "e.g. udpin://0.0.0.0:14540, udpout://192.168.1.10:14555, tcpout://127.0.0.1:5760, "
    "serial:///dev/ttyACM0:57600"
)


def _ipv4(host: str) -> bool:
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        return False
    return True


def mavsdk_url_reason(url: str) -> str | None:
    """Why MAVSDK 4.x would refuse `url` (None: it parses). MAVSDK's own answer would come only
    when the link opens, as CONNECTION_URL_INVALID (or SOCKET_ERROR / DESTINATION_IP_UNKNOWN)."""
    m = _MAVSDK_FORM.match(url)
    if m is None:
        return f"{url!r} is not a MAVSDK connection url ({_EXAMPLES})"
    scheme, rest = m["scheme"], m["rest"]
    if scheme.startswith("serial"):
        s = _SERIAL.match(rest)
        if s is None:
            return (
                f"{url!r}: MAVSDK wants {scheme}://DEVICE:BAUD, DEVICE an absolute path (or COMn)"
            )
        if int(s["baud"]) not in BAUD_RATES:
            return f"{url!r}: baud rate {s['baud']} is not one MAVSDK sets (e.g. 57600, 115200, 921600)"
        return None
    hp = _HOST_PORT.match(rest)
    if hp is None:
        return f"{url!r}: MAVSDK wants {scheme}://HOST:PORT, PORT in decimal digits"
    host, port = hp["host"], int(hp["port"])
    if not 1 <= port <= 65535:
        return f"{url!r}: port {port} is not in 1..65535"
    if scheme in ("udpin", "tcpin") and not _ipv4(host):
        return (
            f"{url!r}: MAVSDK binds {scheme} to an IPv4 address, got {host or 'none'!r} "
            f"(0.0.0.0 for every interface, 127.0.0.1 for this machine only)"
        )
    if scheme == "udpout" and (not host or host == "0.0.0.0"):
        return (
            f"{url!r}: udpout needs the autopilot's address (0.0.0.0 and an empty host are refused)"
        )
    if host and not _ipv4(host) and not _HOSTNAME.match(host):
        return f"{url!r}: {host!r} is neither an IPv4 address nor a host name"
    return None


# ----------------------------------------------------------------------- across the two vehicles


def _udp(url: str) -> UdpUrl | None:
    """The URL as UDP, or None for another transport (tcp, serial: only compared as strings)."""
    try:
        return parse_udp_url(url)
    except ValueError:
        return None


def _overlap(a: str, b: str) -> bool:
    return a == b or "0.0.0.0" in (a, b)


def link_conflicts(vehicles: Sequence[VehicleConfig]) -> list[tuple[Loc, str]]:
    """The second vehicle's link fields that clash with the first's (module docstring)."""
    a, b = vehicles[0].link, vehicles[1].link
    issues: list[tuple[Loc, str]] = []
    if a.system_id == b.system_id:
        issues.append(
            (
                (1, "link", "system_id"),
                f"vehicles[0] is MAVLink system {a.system_id} too: a ground station or "
                "mavlink-router merging the two links cannot tell the autopilots apart; give each "
                "its own system id (PX4 MAV_SYS_ID, ArduPilot SYSID_THISMAV)",
            )
        )
    ua, ub = _udp(a.url), _udp(b.url)
    reason = None
    if ua is not None and ub is not None:
        if ua.mode == ub.mode == "in" and ua.port == ub.port and _overlap(ua.host, ub.host):
            reason = (
                f"listens on udp port {ub.port} as vehicles[0] does ({a.url!r}): two sockets "
                "cannot bind one port on overlapping addresses (0.0.0.0 is every address)"
            )
        elif ua.mode == ub.mode == "out" and (ua.host, ua.port) == (ub.host, ub.port):
            reason = (
                f"sends to {ub.host}:{ub.port} as vehicles[0] does: that is one autopilot, not two"
            )
    elif a.url.strip().lower() == b.url.strip().lower():
        reason = f"the same link as vehicles[0] ({a.url!r}): one endpoint is one autopilot, not two"
    if reason is not None:
        issues.append(((1, "link", "url"), reason))
    for i, v in enumerate(vehicles):
        if v.link.backend == "mavsdk" and (why := mavsdk_url_reason(v.link.url)):
            issues.append(((i, "link", "url"), why))
    return issues
