"""`flightapp sim MISSION`: the world alone, reachable by tools written for PX4 SITL."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
from pymavlink import mavutil

from flightapp.mavlink.udp import free_udp_port
from flightapp.mocap.wire import decode_frame
from tests.sitl.flights import MISSIONS

pytestmark = pytest.mark.sitl


def test_sim_prints_its_endpoints_and_a_plain_pymavlink_script_connects() -> None:
    api, mocap = free_udp_port(), free_udp_port()
    mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api}", source_system=255)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", mocap))
    rx.settimeout(10.0)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "sim",
            str(MISSIONS / "hover.yaml"),
            "--duration",
            "30",
            "--set",
            f"vehicles[0].link.url=udpin://0.0.0.0:{api}",
            "--set",
            f"mocap={{system: sim, port: {mocap}}}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        banner = [proc.stdout.readline() for _ in range(4)]
        assert "endpoints" in banner[0]
        assert f"127.0.0.1:{api}" in banner[1]
        assert f"127.0.0.1:{mocap}" in banner[3]
        hb = mav.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None
        assert hb.get_srcSystem() == 1
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        # ask for a parameter the way QGroundControl does, and get PX4's answer
        mav.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        pv = mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
        assert pv is not None
        assert pv.param_id == "COM_OF_LOSS_T"
        assert pv.param_value == pytest.approx(1.0)
        frame = decode_frame(rx.recv(4096))
        names = sorted(b.name for b in frame.bodies)
        assert names == ["astec", "bar", "tarot"]
        bar = next(b for b in frame.bodies if b.name == "bar")
        assert bar.position[2] < 0.1  # lying on the ground before take-off
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        mav.close()
        rx.close()
        if proc.stdout is not None:
            proc.stdout.close()
        if proc.stderr is not None:
            proc.stderr.close()
