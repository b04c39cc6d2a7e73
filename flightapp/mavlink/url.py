"""Connection URLs, the MAVSDK spelling, so one string configures either backend:

- ``udpin://HOST:PORT``  listen on HOST:PORT; reply to whoever sends (PX4 SITL sends to 14540+i)
- ``udpout://HOST:PORT`` send to HOST:PORT from an OS-chosen port (and hear the replies)
- ``udp://:PORT`` (legacy MAVSDK spelling) = ``udpin://0.0.0.0:PORT``
- ``tcpin://HOST:PORT``  listen for one TCP client (the newest connection wins)
- ``tcpout://HOST:PORT`` connect to a TCP server (ArduPilot SITL 5760, mavlink-router), reconnecting
- ``serial://DEVICE[:BAUD]`` a serial device, e.g. ``serial:///dev/ttyACM0:921600``; BAUD defaults to
  57600 (a SiK radio's rate, and MAVSDK's)

``parse_url`` returns one of UdpUrl / TcpUrl / SerialUrl (LinkUrl); ``parse_udp_url`` stays for
callers that only handle UDP (it refuses the others with the reason).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar
from urllib.parse import urlsplit

# Baud rates a POSIX tty can be set to (termios B* constants); anything else is a typo.
SERIAL_BAUDS = (
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000,
    921600, 1000000, 1152000, 1500000, 2000000, 3000000, 4000000,
)  # fmt: skip
DEFAULT_BAUD = 57600
# 8N1: a start bit, 8 data bits, a stop bit per byte
BITS_PER_SERIAL_BYTE = 10


@dataclass(frozen=True, slots=True)
class _NetworkUrl:
    mode: str  # "in": we listen (bind / serve); "out": we send to / connect to HOST:PORT
    host: str
    port: int
    scheme: ClassVar[str] = ""

    def __str__(self) -> str:
        return f"{self.scheme}{self.mode}://{self.host}:{self.port}"


class UdpUrl(_NetworkUrl):
    __slots__ = ()
    scheme = "udp"


class TcpUrl(_NetworkUrl):
    """in: a server for one client (the newest connection wins); out: a client, reconnecting."""

    __slots__ = ()
    scheme = "tcp"


@dataclass(frozen=True, slots=True)
class SerialUrl:
    device: str  # an absolute path, e.g. /dev/ttyACM0 or /dev/serial/by-id/...
    baud: int = DEFAULT_BAUD

    @property
    def bytes_per_s(self) -> float:
        """The line's capacity in each direction (full duplex, 8N1)."""
        return self.baud / BITS_PER_SERIAL_BYTE

    def __str__(self) -> str:
        return f"serial://{self.device}:{self.baud}"


LinkUrl = UdpUrl | TcpUrl | SerialUrl

_EXPECTED = "udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT or serial://DEVICE[:BAUD]"


def parse_url(url: str) -> LinkUrl:
    """Parse any supported connection URL; ValueError with the reason otherwise."""
    scheme = url.split(":", 1)[0].lower() if ":" in url else ""
    if scheme in ("udpin", "udpout", "udp"):
        return parse_udp_url(url)
    if scheme in ("tcpin", "tcpout"):
        return _parse_tcp(url, scheme)
    if scheme == "tcp":
        raise ValueError(
            f"connection URL {url!r}: tcp:// is ambiguous (MAVSDK deprecated it): "
            "write tcpout://HOST:PORT to connect or tcpin://HOST:PORT to listen"
        )
    if scheme == "serial":
        return _parse_serial(url)
    raise ValueError(f"unsupported connection URL {url!r}: expected {_EXPECTED}")


def _parse_tcp(url: str, scheme: str) -> TcpUrl:
    if not url[len(scheme) + 1 :].startswith("//"):
        raise ValueError(f"connection URL {url!r}: write {scheme}://HOST:PORT")
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError as exc:
        raise ValueError(f"bad port in connection URL {url!r}") from exc
    if port is None or (port == 0 and scheme == "tcpout"):  # tcpin :0 = an OS-chosen port
        raise ValueError(f"connection URL {url!r} has no port")
    host = parts.hostname or ""
    if scheme == "tcpout" and not host:
        raise ValueError(f"connection URL {url!r}: tcpout needs a host")
    return TcpUrl("in" if scheme == "tcpin" else "out", host or "0.0.0.0", port)


def _parse_serial(url: str) -> SerialUrl:
    rest = url[len("serial:") :]
    if not rest.startswith("//"):
        raise ValueError(f"connection URL {url!r}: write serial://DEVICE[:BAUD], e.g. serial:///dev/ttyACM0:57600")
    rest = rest[2:]
    device, sep, baud_text = rest.rpartition(":")
    if not sep:
        device, baud_text = rest, ""
    if not device.startswith("/") or len(device) < 2:
        raise ValueError(
            f"connection URL {url!r}: the serial device must be an absolute path (serial:///dev/ttyACM0:57600)"
        )
    if not sep:
        return SerialUrl(device)
    try:
        baud = int(baud_text)
    except ValueError:
        raise ValueError(f"connection URL {url!r}: baud rate {baud_text!r} is not a number") from None
    if baud not in SERIAL_BAUDS:
        raise ValueError(
            f"connection URL {url!r}: {baud} baud is not a rate a serial port can be set to "
            f"({', '.join(map(str, SERIAL_BAUDS))})"
        )
    return SerialUrl(device, baud)


def parse_udp_url(url: str) -> UdpUrl:
    """Parse a UDP URL (MAVSDK's ``udpin://HOST:PORT`` or pymavlink's ``udpin:HOST:PORT``);
    ValueError with the reason otherwise."""
    for scheme in ("udpin", "udpout", "udp"):
        if url.lower().startswith(scheme + ":") and not url[len(scheme) + 1 :].startswith("//"):
            url = f"{scheme}://{url[len(scheme) + 1 :]}"  # pymavlink spelling
            break
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in ("udpin", "udpout", "udp"):
        raise ValueError(
            f"unsupported connection URL {url!r}: expected udpin://HOST:PORT or udpout://HOST:PORT"
        )
    try:
        port = parts.port
    except ValueError as exc:
        raise ValueError(f"bad port in connection URL {url!r}") from exc
    if port is None:
        raise ValueError(f"connection URL {url!r} has no port")
    host = parts.hostname or ("0.0.0.0" if scheme != "udpout" else "")
    if scheme == "udpout" and not host:
        raise ValueError(f"connection URL {url!r}: udpout needs a host")
    return UdpUrl("out" if scheme == "udpout" else "in", host, port)
