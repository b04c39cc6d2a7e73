"""The connection URL grammar (flightapp.mavlink.url) and its check per backend at load."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.config import ConfigError, load_mission
from flightapp.mavlink.url import SerialUrl, TcpUrl, UdpUrl, parse_udp_url, parse_url
from tests.config.helpers import inline_mission_doc, write


@pytest.mark.parametrize(
    ("url", "parsed"),
    [
        ("udpin://0.0.0.0:14540", UdpUrl("in", "0.0.0.0", 14540)),
        ("udpout://192.168.1.10:14555", UdpUrl("out", "192.168.1.10", 14555)),
        ("udp://:14550", UdpUrl("in", "0.0.0.0", 14550)),
        ("tcpin://0.0.0.0:5760", TcpUrl("in", "0.0.0.0", 5760)),
        ("tcpin://:5760", TcpUrl("in", "0.0.0.0", 5760)),
        ("tcpout://127.0.0.1:5760", TcpUrl("out", "127.0.0.1", 5760)),
        ("serial:///dev/ttyACM0:921600", SerialUrl("/dev/ttyACM0", 921600)),
        ("serial:///dev/ttyUSB0", SerialUrl("/dev/ttyUSB0", 57600)),
        ("serial:///dev/serial/by-id/usb-3D_Robotics-if00:57600",
         SerialUrl("/dev/serial/by-id/usb-3D_Robotics-if00", 57600)),
    ],
)
def test_parse_url(url: str, parsed: object) -> None:
    assert parse_url(url) == parsed
    assert parse_url(str(parsed)) == parsed  # str() is a URL that parses back to the same


@pytest.mark.parametrize(
    ("url", "reason"),
    [
        ("tcp://127.0.0.1:5760", "ambiguous"),
        ("tcpout://:5760", "needs a host"),
        ("tcpin://0.0.0.0", "no port"),
        ("tcpout://h:99999", "bad port"),
        ("tcpout:h:5760", "tcpout://HOST:PORT"),
        ("serial:/dev/ttyACM0:57600", "serial://DEVICE"),
        ("serial://ttyACM0:57600", "absolute path"),
        ("serial:///dev/ttyACM0:fast", "not a number"),
        ("serial:///dev/ttyACM0:57601", "not a rate"),
        ("http://x:1", "unsupported"),
        ("", "unsupported"),
    ],
)
def test_bad_url_says_why(url: str, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        parse_url(url)


def test_parse_udp_url_refuses_the_others() -> None:
    assert parse_udp_url("udpin:0.0.0.0:14540") == UdpUrl("in", "0.0.0.0", 14540)
    with pytest.raises(ValueError, match="udpin://HOST:PORT"):
        parse_udp_url("tcpout://127.0.0.1:5760")


def test_serial_capacity_is_baud_over_ten() -> None:
    assert SerialUrl("/dev/ttyACM0", 57600).bytes_per_s == 5760.0


@pytest.mark.parametrize("backend", ["mavsdk", "pymavlink"])
@pytest.mark.parametrize(
    "url", ["tcpout://127.0.0.1:5760", "tcpin://0.0.0.0:5760", "serial:///dev/ttyACM0:921600"]
)
def test_both_backends_take_every_transport(tmp_path: Path, backend: str, url: str) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["link"].update(backend=backend, url=url)
    m = load_mission(write(tmp_path, doc))
    assert m.config.vehicles[1].link.url == url


@pytest.mark.parametrize(
    ("backend", "url", "reason"),
    [
        ("pymavlink", "serial:///dev/ttyACM0:12345", "12345 baud"),
        ("mavsdk", "tcp://127.0.0.1:5760", "ambiguous"),
        ("mavsdk", "udpin:0.0.0.0:14540", "not a MAVSDK connection url"),
    ],
)
def test_bad_url_names_vehicle_url_and_reason(
    tmp_path: Path, backend: str, url: str, reason: str
) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["link"].update(backend=backend, url=url)
    with pytest.raises(ConfigError) as err:
        load_mission(write(tmp_path, doc))
    text = err.value.format()
    assert "vehicles[1].link.url" in text
    assert f"vehicle {doc['vehicles'][1]['id']}" in text
    assert url in text
    assert reason in text
