"""The MAVSDK backend's own floor: MavlinkDirect.send_message, from the call to the datagram on the wire.

    .venv/bin/python tools/bench_mavsdk_send.py [--count 3000] [--rate 250] [--busy-us 0 300] [--runs 3]

One process, nothing else of flightapp's: a MAVSDK (native 4.x) instance connected on loopback to a
bare UDP "autopilot" (a thread that sends a HEARTBEAT every 0.5 s so MAVSDK discovers a system, and
receives with kernel receive stamps, SO_TIMESTAMPNS, CLOCK_REALTIME). The main thread sends
SET_ATTITUDE_TARGET through MavlinkDirect.send_message at --rate Hz, as flightapp's MAVSDK link does
(JSON fields, one message per call), stamping time.time() just before each call. Latency = kernel
arrival - call start. --busy-us N: after each call the main thread runs N us of Python (holding the
GIL), as the flight loop does after its sends (tensions, supervisor, log record); 0 = idle.

MAVSDK 4 queues each message (MavlinkDirectImpl::send_message -> SystemImpl::queue_message) for its
own I/O thread; this tool shows what that costs with no other load, so that the flight benchmark's
MAVSDK figures (tools/bench_latency.py) can be split into MAVSDK's part and flightapp's.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import statistics
import struct
import sys
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.mavlink.udp import free_udp_port

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux asm-generic value
SET_ATTITUDE_TARGET = 82


class FakeAutopilot(threading.Thread):
    """HEARTBEATs to MAVSDK's port; the kernel's arrival stamp of every SET_ATTITUDE_TARGET."""

    def __init__(self, mavsdk_port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.settimeout(0.05)
        self.target = ("127.0.0.1", mavsdk_port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.arrivals: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3)  # quadrotor, PX4, armed-able
        next_hb = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_hb:
                self.sock.sendto(hb.pack(self.mav), self.target)
                next_hb = time.monotonic() + 0.5
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(4096, 256)
            except TimeoutError:
                continue
            if len(data) < 10 or data[0] != 253:
                continue
            if data[7] | (data[8] << 8) | (data[9] << 16) != SET_ATTITUDE_TARGET:
                continue
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, ns = struct.unpack("qq", raw[:16])
                    self.arrivals.append(sec + ns * 1e-9)


async def one_run(count: int, rate: float, busy_us: float) -> tuple[np.ndarray, np.ndarray, int]:
    from mavsdk.asyncio import Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    port = free_udp_port()
    ap = FakeAutopilot(port)
    ap.start()
    fields = {
        "time_boot_ms": 0,
        "target_system": 1,
        "target_component": 1,
        "type_mask": 7,
        "q": [1.0, 0.0, 0.0, 0.0],
        "body_roll_rate": 0.0,
        "body_pitch_rate": 0.0,
        "body_yaw_rate": 0.0,
        "thrust": 0.5,
        "thrust_body": [0.0, 0.0, 0.0],
    }
    starts: list[float] = []
    calls: list[float] = []
    try:
        async with Mavsdk(Configuration.create_manual(245, 190, True)) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = None
            while system is None:
                system = await sdk.first_autopilot(timeout_s=1.0)
            plugin = MavlinkDirectAsync(system)  # kept: its sync plugin dies with it
            direct = plugin._plugin
            for _ in range(count):
                t0 = time.time()
                direct.send_message(
                    MavlinkMessage("SET_ATTITUDE_TARGET", 245, 190, 1, 1, json.dumps(fields))
                )
                t1 = time.time()
                starts.append(t0)
                calls.append(t1 - t0)
                if busy_us > 0:
                    while time.time() - t1 < busy_us * 1e-6:
                        pass
                await asyncio.sleep(1.0 / rate)
            await asyncio.sleep(0.2)  # the last datagrams
    finally:
        ap.stop.set()
        ap.join(1.0)
    n = min(len(starts), len(ap.arrivals))
    lat = (np.asarray(ap.arrivals[:n]) - np.asarray(starts[:n])) * 1e6
    return lat, np.asarray(calls) * 1e6, len(ap.arrivals)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--count", type=int, default=3000, help="messages per run")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--busy-us", type=float, nargs="+", default=[0.0, 300.0])
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args(argv)
    import os

    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}; {a.runs} runs x {a.count} messages at {a.rate:g} Hz"
    )
    print(f"{'busy after call':<16} {'arrived':>9} {'p50 us':>7} {'p99 us':>7} {'call p50 us':>12}")
    for busy in a.busy_us:
        p50, p99, call, got = [], [], [], 0
        for _ in range(a.runs):
            lat, calls, arrived = asyncio.run(one_run(a.count, a.rate, busy))
            p50.append(float(np.percentile(lat, 50)))
            p99.append(float(np.percentile(lat, 99)))
            call.append(float(np.percentile(calls, 50)))
            got += arrived
        print(
            f"{busy:>11.0f} us  {got:>5}/{a.runs * a.count:<5} {statistics.median(p50):>6.0f} "
            f"{statistics.median(p99):>7.0f} {statistics.median(call):>12.0f}",
            flush=True,
        )
    print(
        "(latency: call start -> the datagram in the receiver's socket, kernel stamp; medians of runs)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
