"""Issue 19: the whole stack flies through TCP and a serial line (a pty served by the mock
autopilot, at its baud rate's bytes per second), for both backends."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

# vehicle 0 over TCP (the SITL serves it, as ArduPilot SITL does on 5760), vehicle 1 over a serial
# line; short hover: the point is the transports, the tracking has its own tests
TRANSPORTS = [
    "vehicles[0].link.url=tcpout://127.0.0.1:5760",
    "vehicles[1].link.url=serial:///dev/ttyACM0:921600",
    "plan.steps[0].goto.duration=5.0",
]

# vehicle 0 listening on TCP (tcpin): the SITL autopilot connects out to the app, as a companion
# computer or mavlink-router does towards a ground station
TCPIN = ["vehicles[0].link.url=tcpin://0.0.0.0:5760", "plan.steps[0].goto.duration=5.0"]


def _assert_hovered_and_landed(s) -> None:  # type: ignore[no-untyped-def]
    assert s.completed, s.abort_reason
    assert not s.aborted
    assert "both vehicles disarmed" in [e.text for e in s.events]
    assert s.bar_pos_err_final_m is not None
    assert s.bar_pos_err_final_m < 0.05
    assert s.sim is not None
    assert s.sim.safe, s.sim


@pytest.mark.timeout(300)
def test_pymavlink_hovers_through_tcp_and_serial(tmp_path: Path) -> None:
    over = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]
    s = fly_sitl("hover.yaml", tmp_path, [*over, *TRANSPORTS], speed=math.inf)
    _assert_hovered_and_landed(s)
    assert not list(tmp_path.glob("*.tty-*"))  # the pty's symlink is gone with the world
    # the summary says what each link carried: both streams connected once, nothing lost or
    # dropped on the loopback and the 921600-baud line (92 kB/s for the mission's 9 kB/s)
    tcp, serial = s.links
    assert tcp.url.startswith("tcpout://")
    assert serial.url.startswith("serial://")
    for lt in (tcp, serial):
        assert lt.connects == 1
        assert lt.disconnects == 0
        assert lt.rx_lost == 0
        assert lt.tx_dropped_queue == 0
        assert lt.tx_bytes is not None
        assert lt.tx_bytes >= 51 * lt.tx_setpoints  # every setpoint's frame went out
    assert "links" in s.as_json()


@pytest.mark.realtime
@pytest.mark.timeout(200)
@pytest.mark.parametrize("transports", [TRANSPORTS, TCPIN], ids=["tcpout-serial", "tcpin"])
def test_mavsdk_hovers_through_tcp_and_serial(transports: list[str], tmp_path: Path) -> None:
    over = ["vehicles[0].link.backend=mavsdk", "vehicles[1].link.backend=mavsdk"]
    s = fly_sitl("hover.yaml", tmp_path, [*over, *transports], speed=1.0)
    _assert_hovered_and_landed(s)
    scheme = transports[0].split("=")[1].split("://")[0]  # tcpout or tcpin
    assert s.links[0].url.startswith(f"{scheme}://127.0.0.1:")


@pytest.mark.timeout(300)
def test_a_57600_baud_line_flies_the_rate_that_fits(tmp_path: Path) -> None:
    """The paper's 100 Hz over 57600 baud is refused at load (tests/links/test_budget.py); at
    25 Hz it fits (78 % of 5760 B/s up) and the hover flies through the emulated line."""
    from flightapp.config import ConfigError

    radio = ["vehicles[1].link.url=serial:///dev/ttyUSB0:57600", "plan.steps[0].goto.duration=8.0"]
    over = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink", *radio]
    with pytest.raises(ConfigError, match="uplink needs 8991 B/s"):
        fly_sitl("hover.yaml", tmp_path, over, speed=math.inf)
    s = fly_sitl(
        "hover.yaml", tmp_path, [*over, "mocap={system: sim, rate_hz: 25.0}"], speed=math.inf
    )
    _assert_hovered_and_landed(s)
    serial = s.links[1]
    assert serial.url.endswith(":57600")
    assert serial.connects == 1
    assert serial.rx_lost == 0
    # a frame or two may meet a full queue (a vision frame behind a setpoint); never a pile-up
    assert serial.tx_dropped_queue is not None
    assert serial.tx_dropped_queue <= 0.01 * serial.tx_setpoints


@pytest.mark.timeout(300)
def test_pymavlink_hovers_with_the_app_listening_on_tcp(tmp_path: Path) -> None:
    over = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]
    s = fly_sitl("hover.yaml", tmp_path, [*over, *TCPIN], speed=math.inf)
    _assert_hovered_and_landed(s)
    tcp = s.links[0]
    assert tcp.url.startswith("tcpin://127.0.0.1:")  # loopback, on a port the OS chose
    assert tcp.url != "tcpin://127.0.0.1:5760"
    assert tcp.connects == 1
    assert tcp.disconnects == 0
    assert tcp.rx_lost == 0
    assert tcp.tx_dropped_queue == 0
