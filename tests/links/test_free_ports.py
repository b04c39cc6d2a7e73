"""--auto-ports' free ports: from FLIGHTAPP_PORT_RANGE when set, each once, never a held one."""

from __future__ import annotations

import socket

import pytest

from flightapp.mavlink import udp
from flightapp.mavlink.stream import free_tcp_port


def test_free_ports_come_from_the_configured_range_each_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv(udp.PORT_RANGE_ENV, "28000-28009")
    monkeypatch.setattr(udp._PortCursor, "next", None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 28001))  # taken: skipped
        got = [udp.free_udp_port() for _ in range(4)]
        assert got == [28000, 28002, 28003, 28004]  # never the same twice, never a held one
        assert free_tcp_port() == 28005
    monkeypatch.setenv(udp.PORT_RANGE_ENV, "28000")
    with pytest.raises(ValueError, match="expected LO-HI"):
        udp.free_udp_port()


def test_without_a_range_the_os_chooses(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(udp.PORT_RANGE_ENV, raising=False)
    p = udp.free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", p))  # it is free


def test_a_held_port_is_never_handed_to_another_process_with_the_same_range(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The SITL's GCS port is sent to and never read: held, so that a process starting on the
    same range (another test run, a campaign) cannot be handed it and hear that traffic."""
    monkeypatch.setenv(udp.PORT_RANGE_ENV, "28100-28103")
    monkeypatch.setattr(udp._PortCursor, "next", None)
    held = udp.held_udp_socket()
    try:
        port = held.getsockname()[1]
        assert port == 28100
        monkeypatch.setattr(udp._PortCursor, "next", None)  # another process: from the start
        assert udp.free_udp_port() == 28101
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other, pytest.raises(
            OSError, match="in use"
        ):
            other.bind(("127.0.0.1", port))
    finally:
        held.close()
