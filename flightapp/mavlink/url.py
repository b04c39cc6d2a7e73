"""Connection URLs, the MAVSDK spelling, so one string configures either backend:

- ``udpin://HOST:PORT``  listen on HOST:PORT; reply to whoever sends (PX4 SITL sends to 14540+i)
- ``udpout://HOST:PORT`` send to HOST:PORT from an OS-chosen port (and hear the replies)
- ``udp://:PORT`` (legacy MAVSDK spelling) = ``udpin://0.0.0.0:PORT``
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import urlsplit


@dataclass(frozen=True, slots=True)
class UdpUrl:
    mode: str  # "in" or "out"
    host: str
    port: int

    def __str__(self) -> str:
        return f"udp{self.mode}://{self.host}:{self.port}"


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
