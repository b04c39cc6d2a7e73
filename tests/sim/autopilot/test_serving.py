"""The SITL serves each vehicle's link in its mission's transport (flightapp.sim.autopilot.serving)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.sim.autopilot.serving import serve_api_link


def test_udp_stays_as_it_was() -> None:
    s = serve_api_link("udpin://0.0.0.0:14540", "astec", 40001, Path("/tmp/x"), auto_ports=True)
    assert (s.config.transport, s.config.remote_port) == ("udp", 40001)
    assert s.app_url == "udpin://127.0.0.1:40001"


def test_tcpout_is_served_by_the_mock() -> None:
    fixed = serve_api_link("tcpout://10.0.0.2:5760", "astec", 0, Path("/tmp/x"), auto_ports=False)
    assert (fixed.config.transport, fixed.config.local_port) == ("tcp", 5760)
    assert fixed.app_url == "tcpout://127.0.0.1:5760"  # the mission's host is a real vehicle's
    auto = serve_api_link("tcpout://10.0.0.2:5760", "astec", 0, Path("/tmp/x"), auto_ports=True)
    assert auto.config.local_port > 0  # a free port chosen by the OS
    assert auto.app_url == f"tcpout://127.0.0.1:{auto.config.local_port}"


def test_serial_becomes_a_pty_beside_the_log_at_the_lines_rate() -> None:
    s = serve_api_link("serial:///dev/ttyACM0:57600", "tarot", 0, Path("/logs/f1"), auto_ports=True)
    assert s.config.transport == "pty"
    assert s.config.device_path == "/logs/f1.tty-tarot"  # never the mission's /dev/ttyACM0
    assert s.config.bytes_per_s == 5760.0
    assert s.app_url == "serial:///logs/f1.tty-tarot:57600"
    radio = serve_api_link("serial:///dev/ttyUSB0:57600", "tarot", 0, Path("/l"), True, 3000.0)
    assert radio.config.bytes_per_s == 3000.0  # the configured capacity, not the baud rate's


def test_tcpin_the_app_listens_and_the_mock_connects_out() -> None:
    fixed = serve_api_link("tcpin://0.0.0.0:5760", "astec", 0, Path("/tmp/x"), auto_ports=False)
    assert fixed.config.transport == "tcp_client"
    assert (fixed.config.remote_host, fixed.config.remote_port) == ("127.0.0.1", 5760)
    assert fixed.app_url == "tcpin://127.0.0.1:5760"  # loopback: the world is on this machine
    auto = serve_api_link("tcpin://0.0.0.0:5760", "astec", 0, Path("/tmp/x"), auto_ports=True)
    assert auto.config.remote_port not in (0, 5760)
    assert auto.app_url == f"tcpin://127.0.0.1:{auto.config.remote_port}"


def test_a_radio_is_a_serial_line_only() -> None:
    radio = serve_api_link("serial:///dev/ttyUSB0:57600", "tarot", 0, Path("/l"), True, radio=True)
    assert radio.config.radio
    with pytest.raises(ValueError, match=r"vehicle astec: sim\.radios: tcpin://.*not a serial"):
        serve_api_link("tcpin://0.0.0.0:5760", "astec", 0, Path("/tmp/x"), True, radio=True)
