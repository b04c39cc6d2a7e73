"""Checks across the two vehicles' links (config/crosscheck.py) and MAVSDK's URL grammar, the
latter against MAVSDK itself: nothing MAVSDK refuses passes load, nothing it takes is refused."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any

import pytest

from flightapp.config import ConfigError, ConfigIssue, load_mission
from flightapp.config.crosscheck import mavsdk_url_reason
from tests.config.helpers import inline_mission_doc, write


def _issues(tmp_path: Path, doc: dict[str, Any]) -> tuple[ConfigIssue, ...]:
    with pytest.raises(ConfigError) as exc:
        load_mission(write(tmp_path, doc))
    return exc.value.issues


def _links(doc: dict[str, Any], *urls: str, backend: str = "pymavlink") -> None:
    for v, url in zip(doc["vehicles"], urls, strict=True):
        v["link"]["url"] = url
        v["link"]["backend"] = backend


def _at(issues: tuple[ConfigIssue, ...], path: str) -> str:
    hits = [i.reason for i in issues if i.path == path]
    assert hits, f"no issue at {path}: {[str(i) for i in issues]}"
    return hits[0]


# ---------------------------------------------------------------------------------- system ids


def test_same_system_id_on_distinct_links_is_refused(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][1]["link"]["system_id"] = doc["vehicles"][0]["link"]["system_id"]
    assert doc["vehicles"][0]["link"]["url"] != doc["vehicles"][1]["link"]["url"]
    reason = _at(_issues(tmp_path, doc), "vehicles[1].link.system_id")
    assert "system 1" in reason
    assert "mavlink-router" in reason


def test_distinct_system_ids_load(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][0]["link"]["system_id"] = 7
    doc["vehicles"][1]["link"]["system_id"] = 8
    assert load_mission(write(tmp_path, doc)).config.vehicles[1].link.system_id == 8


# -------------------------------------------------------------------------------------- ports


@pytest.mark.parametrize(
    ("a", "b"),
    [
        ("udpin://0.0.0.0:14560", "udpin://0.0.0.0:14560"),
        ("udpin://0.0.0.0:14560", "udpin://127.0.0.1:14560"),  # 0.0.0.0 covers loopback
        ("udpin://127.0.0.1:14560", "udpin:127.0.0.1:14560"),  # two spellings, one socket
        ("udp://:14560", "udpin://127.0.0.1:14560"),  # legacy udp:// listens too
    ],
)
def test_two_links_listening_on_one_port_are_refused(tmp_path: Path, a: str, b: str) -> None:
    doc = inline_mission_doc()
    _links(doc, a, b)
    assert "14560" in _at(_issues(tmp_path, doc), "vehicles[1].link.url")


def test_one_port_on_two_distinct_addresses_loads(tmp_path: Path) -> None:
    # two interfaces, one port each: both binds succeed, so it is not a conflict
    doc = inline_mission_doc()
    _links(doc, "udpin://127.0.0.1:14560", "udpin://127.0.0.2:14560")
    load_mission(write(tmp_path, doc))


def test_listen_and_send_on_one_port_load(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    _links(doc, "udpin://0.0.0.0:14560", "udpout://192.168.1.20:14560")
    load_mission(write(tmp_path, doc))


def test_two_links_sending_to_one_autopilot_are_refused(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    _links(doc, "udpout://192.168.1.20:14555", "udpout:192.168.1.20:14555")
    assert "one autopilot" in _at(_issues(tmp_path, doc), "vehicles[1].link.url")


def test_identical_non_udp_links_are_refused(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    _links(doc, "tcpout://10.0.0.5:5760", "tcpout://10.0.0.5:5760", backend="mavsdk")
    issues = _issues(tmp_path, doc)
    assert "one endpoint" in _at(issues, "vehicles[1].link.url")


# ----------------------------------------------------------------------------- MAVSDK grammar

ACCEPTED = [
    "udpin://0.0.0.0:14540",
    "udpin://127.0.0.1:14540",
    "udp://:14540",
    "udp://127.0.0.1:14540",
    "udpout://127.0.0.1:14555",
    "udpout://localhost:14555",
    "tcpin://0.0.0.0:5760",
    "tcpout://127.0.0.1:5760",
    "tcpout://:5760",
    "tcp://127.0.0.1:5760",
    "serial:///dev/ttyACM0:57600",
    "serial:///dev/ttyUSB0:921600",
    "serial_flowcontrol:///dev/ttyACM0:115200",
]
REFUSED = [
    "tcp://nowhere",  # the issue's case: no port
    "udpin://:14540",  # udpin needs an address
    "udpin://localhost:14540",  # ... an IPv4 literal (MAVSDK: SOCKET_ERROR)
    "udpin://01.0.0.1:14540",
    "udpin://[::1]:14540",
    "udpin://0.0.0.0:0",
    "udpin://0.0.0.0:65536",
    "udpin://0.0.0.0:+14540",
    "udpin://0.0.0.0:14540/",
    "udpin://0.0.0.0:14540?x=1",
    "UDPIN://0.0.0.0:14540",
    "udpin:0.0.0.0:14540",  # pymavlink's spelling
    "udpout://0.0.0.0:14555",
    "udpout://:14555",
    "udpout://127.0.0.1",
    "udpout://a_b:14555",
    "tcpin://localhost:5760",
    "tcpout://127.0.0.1",
    "serial:///dev/ttyACM0",
    "serial://ttyACM0:57600",
    "serial:///dev/ttyACM0:4800",  # MAVSDK maps 9600 .. 4000000 only
    "serial:///dev/ttyACM0:250000",
    " udpin://0.0.0.0:14540",
]


@pytest.mark.parametrize("url", ACCEPTED)
def test_mavsdk_urls_that_parse(url: str) -> None:
    assert mavsdk_url_reason(url) is None


@pytest.mark.parametrize("url", REFUSED)
def test_mavsdk_urls_that_do_not(url: str) -> None:
    reason = mavsdk_url_reason(url)
    assert reason is not None
    assert repr(url) in reason


def test_a_bad_mavsdk_url_is_refused_at_load_naming_the_field(tmp_path: Path) -> None:
    doc = inline_mission_doc()
    assert doc["vehicles"][0]["link"]["backend"] == "mavsdk"
    doc["vehicles"][0]["link"]["url"] = "tcp://nowhere"
    reason = _at(_issues(tmp_path, doc), "vehicles[0].link.url")
    # the transport grammar (config/vehicle.py) answers before MAVSDK's own (crosscheck)
    assert "'tcp://nowhere'" in reason
    assert "tcpout://HOST:PORT" in reason


def _free(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_grammar_agrees_with_mavsdk() -> None:
    """Each URL through MAVSDK 4.x's own add_any_connection: it refuses exactly the URLs the
    grammar refuses. The serial device is a pseudo-terminal, so that MAVSDK gets as far as
    setting the baud rate."""
    mavsdk = pytest.importorskip("mavsdk.mavsdk")
    cfg = mavsdk.Configuration.create_manual(245, 190, True)
    udp, tcp = _free(socket.SOCK_DGRAM), _free(socket.SOCK_STREAM)
    controller, device = os.openpty()
    dev = os.ttyname(device)
    urls = [
        u.replace("14540", str(udp)).replace("5760", str(tcp)).replace("/dev/ttyACM0", dev)
        for u in [*ACCEPTED, *REFUSED]
        if "ttyUSB0" not in u
    ]
    wrong = []
    try:
        for url in urls:
            with mavsdk.Mavsdk(cfg) as sdk:  # closed at once: its sockets too
                answer = sdk.add_any_connection(url).name
            if (answer == "SUCCESS") != (mavsdk_url_reason(url) is None):
                wrong.append((url, answer, mavsdk_url_reason(url)))
    finally:
        os.close(controller)
        os.close(device)
    assert not wrong
