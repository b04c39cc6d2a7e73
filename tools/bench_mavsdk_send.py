"""The MAVSDK backend's own floor: MavlinkDirect.send_message, from the call to the datagram on the wire.

    .venv/bin/python tools/bench_mavsdk_send.py [--count 3000] [--rate 250] [--busy-us 0 300]
        [--telemetry off on] [--subscribe none read all] [--fields short full]
        [--between sleep|spin] [--runs 3]

One process, nothing else of flightapp's: a MAVSDK (native 4.x, its synchronous public API)
instance connected on loopback to a bare UDP "autopilot" (a thread that sends a HEARTBEAT every
0.5 s so MAVSDK discovers a system, and receives with kernel receive stamps, SO_TIMESTAMPNS,
CLOCK_REALTIME). The main thread sends SET_ATTITUDE_TARGET through MavlinkDirect.send_message at
--rate Hz, as flightapp's MAVSDK link does (JSON fields, one message per call), stamping time.time()
just before each call. Latency = kernel arrival - call start. --busy-us N: after each call the main
thread runs N us of Python (holding the GIL), as the flight loop does after its sends (tensions,
supervisor, log record); 0 = idle.

--telemetry on: the "autopilot" also streams what flightapp asks an autopilot for in flight
(flightapp.mavlink.budget.TELEMETRY_RATES_HZ: ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz, ...), so
MAVSDK's I/O thread parses it while it sends. --subscribe: what crosses into Python meanwhile:
none; read = one MavlinkDirect subscription per message flightapp's link reads (HEARTBEAT,
ATTITUDE, ...); all = the "" subscription (every message, as with a .tlog). Each subscription's
callback does what the link's does: queue the message and wake an asyncio loop once per burst.
--fields: the setpoint's JSON as the link sends it (short: its non-zero fields, formatted) or every
field through json.dumps (full: the link before 2026-12-18). --between spin: the main thread spins
instead of sleeping between two sends, so each call runs on a warm CPU (the cost of the call
itself, without the wake-up from a sleep).

MAVSDK 4 queues each message (MavlinkDirectImpl::send_message -> SystemImpl::queue_message) for its
own I/O thread; this tool shows what that costs with no other process, so that the flight
benchmark's MAVSDK figures (tools/bench_latency.py) can be split into MAVSDK's part and flightapp's.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import os
import socket
import statistics
import struct
import sys
import threading
import time
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.links.mavsdk_link import _READ_MESSAGES, _first_autopilot
from flightapp.mavlink.budget import TELEMETRY_RATES_HZ
from flightapp.mavlink.udp import free_udp_port

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux asm-generic value
SET_ATTITUDE_TARGET = 82


def _telemetry_message(msg_id: int) -> Any:
    """A plausible message of each id flightapp asks the autopilot to stream."""
    m = mavlink
    if msg_id == m.MAVLINK_MSG_ID_ATTITUDE:
        return m.MAVLink_attitude_message(0, 0.01, -0.02, 0.5, 0.0, 0.0, 0.0)
    if msg_id == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return m.MAVLink_local_position_ned_message(0, 1.0, 2.0, -1.5, 0.0, 0.0, 0.0)
    if msg_id == m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return m.MAVLink_extended_sys_state_message(0, 2)
    if msg_id == m.MAVLINK_MSG_ID_SYS_STATUS:
        return m.MAVLink_sys_status_message(0, 0, 0, 500, 15800, -1, 80, 0, 0, 0, 0, 0, 0)
    if msg_id == m.MAVLINK_MSG_ID_BATTERY_STATUS:
        return m.MAVLink_battery_status_message(
            0, 0, 0, 2500, [4000] * 10, -1, -1, -1, 80
        )  # fmt: skip
    raise ValueError(msg_id)


class FakeAutopilot(threading.Thread):
    """HEARTBEATs (and with telemetry, the streams) to MAVSDK's port; the kernel's arrival stamp
    of every SET_ATTITUDE_TARGET."""

    def __init__(self, mavsdk_port: int, telemetry: bool) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.settimeout(0.002)
        self.target = ("127.0.0.1", mavsdk_port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.arrivals: list[float] = []
        self.stop = threading.Event()
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3)  # quadrotor, PX4, armed-able
        self.streams: list[tuple[Any, float]] = [(hb, 2.0)]
        if telemetry:
            self.streams += [(_telemetry_message(i), hz) for i, hz in TELEMETRY_RATES_HZ.items()]

    def run(self) -> None:
        due = [0.0] * len(self.streams)
        while not self.stop.is_set():
            now = time.monotonic()
            for k, (msg, hz) in enumerate(self.streams):
                if now >= due[k]:
                    self.sock.sendto(msg.pack(self.mav), self.target)
                    due[k] = max(due[k] + 1.0 / hz, now)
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


class Inbox:
    """What MavsdkLink does with a message on MAVSDK's callback thread: queue it, wake the loop
    once per burst; the loop decodes it."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.queue: collections.deque[tuple[str, int, int, str]] = collections.deque()
        self.pending = False
        self.received = 0

    def from_thread(self, msg: Any, _user: Any) -> None:
        self.queue.append((msg.message_name, msg.system_id, msg.component_id, msg.fields_json))
        if not self.pending:
            self.pending = True
            self.loop.call_soon_threadsafe(self.drain)

    def drain(self) -> None:
        self.pending = False
        while self.queue:
            json.loads(self.queue.popleft()[3])
            self.received += 1


async def one_run(
    count: int,
    rate: float,
    busy_us: float,
    telemetry: bool,
    subscribe: str,
    fields: str,
    between: str = "sleep",
) -> tuple[np.ndarray, np.ndarray, int, int]:
    from mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

    from flightapp.links.mavsdk_link import _SAT_JSON

    port = free_udp_port()
    ap = FakeAutopilot(port, telemetry)
    ap.start()
    starts: list[float] = []
    calls: list[float] = []
    inbox = Inbox(asyncio.get_running_loop())
    sdk = Mavsdk(Configuration.create_manual(245, 190, True))
    try:
        sdk.add_any_connection_with_handle(f"udpin://127.0.0.1:{port}")
        direct = MavlinkDirect(await _first_autopilot(sdk))
        names = {"none": (), "read": _READ_MESSAGES, "all": ("",)}[subscribe]
        for name in names:
            direct.subscribe_message(name, inbox.from_thread)
        await asyncio.sleep(0.3)  # the streams going
        for k in range(count):
            t0 = time.time()
            if fields == "short":  # what the link sends: the non-zero fields, formatted
                js = _SAT_JSON % (k, 7, 0.99, 0.01, -0.02, 0.1, 0.5)
            else:  # every field, json.dumps of a dict (the link before 2026-12-18)
                js = json.dumps(
                    {
                        "time_boot_ms": k, "target_system": 1, "target_component": 1,
                        "type_mask": 7, "q": [0.99, 0.01, -0.02, 0.1], "body_roll_rate": 0.0,
                        "body_pitch_rate": 0.0, "body_yaw_rate": 0.0, "thrust": 0.5,
                        "thrust_body": [0.0, 0.0, 0.0],
                    }
                )  # fmt: skip
            direct.send_message(MavlinkMessage("SET_ATTITUDE_TARGET", 245, 190, 1, 1, js))
            t1 = time.time()
            starts.append(t0)
            calls.append(t1 - t0)
            if busy_us > 0:
                while time.time() - t1 < busy_us * 1e-6:
                    pass
            if between == "spin":  # the thread stays on its CPU: caches warm, vCPU not halted
                while time.time() - t0 < 1.0 / rate:
                    pass
                await asyncio.sleep(0)
            else:
                await asyncio.sleep(1.0 / rate)
        await asyncio.sleep(0.2)  # the last datagrams
    finally:
        ap.stop.set()
        ap.join(1.0)
        sdk.destroy()
    n = min(len(starts), len(ap.arrivals))
    lat = (np.asarray(ap.arrivals[:n]) - np.asarray(starts[:n])) * 1e6
    return lat, np.asarray(calls) * 1e6, len(ap.arrivals), inbox.received


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--count", type=int, default=3000, help="messages per run")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--busy-us", type=float, nargs="+", default=[0.0, 300.0])
    ap.add_argument("--telemetry", nargs="+", choices=["off", "on"], default=["off"])
    ap.add_argument("--subscribe", nargs="+", choices=["none", "read", "all"], default=["none"])
    ap.add_argument("--fields", nargs="+", choices=["short", "full"], default=["short"])
    ap.add_argument(
        "--between",
        choices=["sleep", "spin"],
        default="sleep",
        help="between two sends the main thread sleeps (as the flight loop does) or spins",
    )
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args(argv)
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}; {a.runs} runs x {a.count} messages at {a.rate:g} Hz; "
        f"between sends the main thread {'spins' if a.between == 'spin' else 'sleeps'}"
    )
    print(
        f"{'busy after call':<16} {'fields':>6} {'telemetry':>9} {'subscribe':>9} {'arrived':>11} "
        f"{'into Python':>11} {'p50 us':>7} {'p99 us':>7} {'call p50 us':>12}"
    )
    grid = [
        (b, f, t, s) for b in a.busy_us for f in a.fields for t in a.telemetry for s in a.subscribe
    ]
    for busy, fields, telemetry, sub in grid:
        p50, p99, call, got, into = [], [], [], 0, 0
        for _ in range(a.runs):
            lat, calls, arrived, received = asyncio.run(
                one_run(a.count, a.rate, busy, telemetry == "on", sub, fields, a.between)
            )
            p50.append(float(np.percentile(lat, 50)))
            p99.append(float(np.percentile(lat, 99)))
            call.append(float(np.percentile(calls, 50)))
            got += arrived
            into += received
        print(
            f"{busy:>11.0f} us  {fields:>6} {telemetry:>9} {sub:>9} {got:>5}/{a.runs * a.count:<5} "
            f"{into:>11} {statistics.median(p50):>7.0f} {statistics.median(p99):>7.0f} "
            f"{statistics.median(call):>12.1f}",
            flush=True,
        )
    print(
        "(latency: call start -> the datagram in the receiver's socket, kernel stamp; medians of "
        "runs; into Python: messages the subscriptions delivered, all runs)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
