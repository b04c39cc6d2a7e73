"""How the SITL serves each vehicle's offboard-API link in the transport its mission names, and the
URL the app then connects with (so `flightapp fly --sim` flies through TCP or a serial line too):

- udpin/udpout: the mock sends to the app's UDP port (PX4 SITL's layout), as before;
- tcpout://HOST:PORT: the mock is the TCP server (as ArduPilot SITL on 5760 or mavlink-router),
  on PORT, or on a free port with auto_ports; the app connects to 127.0.0.1;
- tcpin://HOST:PORT: the app listens on 127.0.0.1:PORT (a free port with auto_ports) and the mock
  connects out to it, reconnecting with backoff (a companion computer, mavlink-router's
  TcpEndpoint towards a ground station);
- serial://DEVICE:BAUD: the mock opens a pty pair and publishes its far end as a symlink
  PREFIX.tty-VEHICLE (beside the flight's log; the mission's DEVICE is real hardware: never
  touched; the mock removes the symlink when it stops); the line carries BAUD / 10
  bytes per second (or the link's capacity_bytes_per_s), emulated, so saturation is visible.
A serial vehicle named in `sim.radios` gets a line that acts as a SiK radio pair (RADIO_STATUS).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flightapp.config.loader import Mission
from flightapp.mavlink.stream import free_tcp_port
from flightapp.mavlink.url import SerialUrl, TcpUrl, parse_url
from flightapp.sim.autopilot.transport import LinkConfig


@dataclass(frozen=True, slots=True)
class ServedLink:
    config: LinkConfig  # the mock's "api" link
    app_url: str  # what the app connects with


def serve_api_link(
    url: str,
    vehicle_id: str,
    udp_api_port: int,
    device_prefix: Path,
    auto_ports: bool,
    capacity_bytes_per_s: float | None = None,
    radio: bool = False,
) -> ServedLink:
    """The mock's API link for a mission url; ValueError naming the vehicle if not servable."""
    parsed = parse_url(url)
    if radio and not isinstance(parsed, SerialUrl):
        raise ValueError(
            f"vehicle {vehicle_id}: sim.radios: {url} is not a serial link (a SiK radio is one)"
        )
    if isinstance(parsed, TcpUrl):
        port = free_tcp_port() if auto_ports else parsed.port
        if parsed.mode == "in":  # the app listens on loopback; the mock connects out to it
            return ServedLink(
                LinkConfig("api", 0, remote_port=port, transport="tcp_client"),
                f"tcpin://127.0.0.1:{port}",
            )
        return ServedLink(
            LinkConfig("api", port, transport="tcp"), f"tcpout://127.0.0.1:{port}"
        )
    if isinstance(parsed, SerialUrl):
        path = Path(f"{device_prefix}.tty-{vehicle_id}")
        rate = capacity_bytes_per_s if capacity_bytes_per_s is not None else parsed.bytes_per_s
        return ServedLink(
            LinkConfig(
                "api", 0, transport="pty", device_path=str(path), bytes_per_s=rate, radio=radio
            ),
            f"serial://{path}:{parsed.baud}",
        )
    return ServedLink(
        LinkConfig("api", 0, remote_port=udp_api_port), f"udpin://127.0.0.1:{udp_api_port}"
    )


def serve_sim_links(
    mission: Mission, udp_api_ports: tuple[int, int], device_prefix: Path, auto_ports: bool
) -> tuple[ServedLink, ServedLink]:
    """Both vehicles' API links for `fly --sim`; ValueError naming the vehicle if one cannot be
    served."""
    vs = mission.config.vehicles
    radios = mission.config.sim.radios  # ids checked at load (config.documents)
    out = [
        serve_api_link(
            v.link.url,
            v.id,
            udp_api_ports[i],
            device_prefix,
            auto_ports,
            v.link.capacity_bytes_per_s,
            radio=v.id in radios,
        )
        for i, v in enumerate(vs)
    ]
    return out[0], out[1]
