"""Helper processes of tools/bench_latency.py (not a user tool; run by the bench).

Roles (`python tools/_benchpeer.py ROLE ...`):

- ``probe``: plays the mocap system and timestamps what comes back. One thread, no asyncio, no
  GIL sharing: it streams mocap frames (flightapp/mocap/wire.py v1: the bar and both vehicles in a
  static hover pose with mm noise; each vehicle on the floor below its hover point until its
  mock autopilot's relayed HEARTBEAT says armed, as the preflight wants) at R Hz to the app's
  mocap port, and sits between the app's two
  MAVLink links and the mock autopilots as a UDP tap (mock <-> tap <-> app). Every datagram the app
  sends towards an autopilot is stamped by the *kernel* on arrival (SO_TIMESTAMPNS, CLOCK_REALTIME),
  so the stamp does not depend on when this process gets to read it; datagrams holding a MAVLink
  SET_ATTITUDE_TARGET (msgid 82) are recorded per vehicle. A frame's send time is time.time() taken
  immediately before its sendto(). All stamps are on one clock, in one process.
- ``autopilots``: the two MockAutopilots of the mission's flavours (real MAVLink 2: heartbeats,
  parameters, commands, mode switch, arming), each on a HoverPort: an airframe that rests on the
  ground until armed and then "hovers" exactly at the static pose the probe streams (no physics:
  nothing here competes with the app for the CPU but the autopilots' own loops).
- ``echo``: the floor. A bare asyncio UDP program: for every datagram on the mocap port it sends two
  SET_ATTITUDE_TARGET-sized datagrams back to the probe, one per "vehicle" socket, measured by the
  probe exactly as the app is.
"""

from __future__ import annotations

import argparse
import array
import asyncio
import json
import math
import random
import selectors
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from flightapp.config import load_mission
from flightapp.config.loader import Mission
from flightapp.mocap.wire import RigidBodyPose, encode_frame, make_frame
from flightapp.sim.interfaces import ActuatorCommand, FloatArray, VehicleTruth

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux asm-generic value
MSGID_SET_ATTITUDE_TARGET = 82
_TIMESPEC = struct.Struct("@ll")


# ---------------------------------------------------------------------------- the static scene
@dataclass(frozen=True, slots=True)
class Scene:
    names: tuple[str, str, str]  # bar, vehicle 0, vehicle 1 (mocap body names)
    positions: tuple[tuple[float, float, float], ...]  # ENU [m]
    yaw: float  # [rad], all three bodies


def hover_scene(mission: Mission) -> Scene:
    """The bar at the plan's first pose, each vehicle straight above its attachment point at its
    cable length (cables taut, vertical): the equilibrium the controller is built around."""
    plan = mission.plan
    assert plan is not None
    first = plan.timeline()[0]
    p = np.array([float(v) for v in first.target])
    yaw = math.radians(first.yaw_deg)
    axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    prm = mission.system_params()
    pos: list[tuple[float, float, float]] = [(float(p[0]), float(p[1]), float(p[2]))]
    for vp in prm.vehicles:
        q = p + vp.d * axis + np.array([0.0, 0.0, vp.cable_length])
        pos.append((float(q[0]), float(q[1]), float(q[2])))
    mcfg = mission.config.mocap
    ids = mission.vehicle_ids
    names = (
        mcfg.bar_body,
        mcfg.vehicle_bodies.get(ids[0], ids[0]),
        mcfg.vehicle_bodies.get(ids[1], ids[1]),
    )
    return Scene(names, tuple(pos), yaw)


def _yaw_rot(yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class HoverPort:
    """VehiclePort: on the ground until the autopilot commands armed, then at the hover pose."""

    def __init__(self, position: tuple[float, float, float], yaw: float) -> None:
        self._p = np.array(position, dtype=float)
        self._R = _yaw_rot(yaw)
        self._armed = False
        self.t = 0.0

    def truth(self) -> VehicleTruth:
        return VehicleTruth(
            t=self.t,
            position=self._p.copy(),
            velocity=np.zeros(3),
            attitude=self._R.copy(),
            angular_rate_body=np.zeros(3),
            on_ground=not self._armed,
            thrust_n=0.0,
        )

    def command(self, cmd: ActuatorCommand) -> None:
        self._armed = bool(cmd.armed)


# ---------------------------------------------------------------------------- role: autopilots
async def _autopilots(args: argparse.Namespace) -> None:
    from flightapp.clock import WallClock
    from flightapp.safety.autopilot_params import field_kit_values
    from flightapp.sim.autopilot import AutopilotConfig, LinkConfig, MockAutopilot

    mission = load_mission(args.mission, args.set or ())
    scene = hover_scene(mission)
    clock = WallClock()
    aps = []
    for i, v in enumerate(mission.config.vehicles):
        # what the preflight's parameter checks ask (the table flightapp.sim.world reads too)
        params = field_kit_values(v.link.flavour)
        cfg = AutopilotConfig(
            flavour=v.link.flavour,
            instance=i,
            system_id=v.link.system_id,
            component_id=v.link.component_id,
            links=[LinkConfig("api", 0, remote_port=args.tap_ports[i])],
            params=params,
        )
        aps.append(MockAutopilot(cfg, HoverPort(scene.positions[1 + i], scene.yaw), clock))
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    async with aps[0], aps[1]:
        print("ready", flush=True)
        await stop.wait()


# ---------------------------------------------------------------------------- role: echo
def _attitude_target_bytes() -> bytes:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
    return bytes(msg.pack(mav))


class _Echo(asyncio.DatagramProtocol):
    def __init__(self, targets: list[tuple[str, int]]) -> None:
        self.targets = targets
        self.payload = _attitude_target_bytes()
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        assert self.transport is not None
        for t in self.targets:
            self.transport.sendto(self.payload, t)


async def _echo(args: argparse.Namespace) -> None:
    loop = asyncio.get_running_loop()
    targets = [("127.0.0.1", p) for p in args.reply_ports]
    transport, _ = await loop.create_datagram_endpoint(
        lambda: _Echo(targets), local_addr=("127.0.0.1", args.port)
    )
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    print("ready", flush=True)
    try:
        await stop.wait()
    finally:
        transport.close()


# ---------------------------------------------------------------------------- role: probe
def mavlink_msgids(data: bytes) -> list[int]:
    """Message ids of the MAVLink 1/2 packets in one datagram (header peek, no CRC check)."""
    out = []
    o, n = 0, len(data)
    while o + 8 <= n:
        stx = data[o]
        if stx == 0xFD and o + 10 <= n:
            plen, incompat = data[o + 1], data[o + 2]
            out.append(data[o + 7] | (data[o + 8] << 8) | (data[o + 9] << 16))
            o += 12 + plen + (13 if incompat & 1 else 0)
        elif stx == 0xFE:
            out.append(data[o + 5])
            o += 8 + data[o + 1]
        else:
            break
    return out


def heartbeat_armed(data: bytes) -> bool | None:
    """MAV_MODE_FLAG_SAFETY_ARMED of the last MAVLink 2 HEARTBEAT in a datagram (None: none)."""
    out = None
    o, n = 0, len(data)
    while o + 10 <= n and data[o] == 0xFD:
        plen, incompat = data[o + 1], data[o + 2]
        msgid = data[o + 7] | (data[o + 8] << 8) | (data[o + 9] << 16)
        if msgid == 0:  # HEARTBEAT: custom_mode u32, type, autopilot, base_mode, ...
            payload = data[o + 10 : o + 10 + plen] + bytes(9)  # MAVLink 2 trims trailing zeros
            out = bool(payload[6] & 0x80)
        o += 12 + plen + (13 if incompat & 1 else 0)
    return out


def _stamped_socket(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


def _kernel_stamp(ancdata: list[tuple[int, int, bytes]]) -> float:
    for level, typ, raw in ancdata:
        if level == socket.SOL_SOCKET and typ == SO_TIMESTAMPNS:
            sec, nsec = _TIMESPEC.unpack(raw[: _TIMESPEC.size])
            return float(sec) + float(nsec) * 1e-9
    return time.time()  # no stamp (should not happen on Linux): the read time


class Probe:
    def __init__(self, args: argparse.Namespace) -> None:
        mission = load_mission(args.mission, args.set or ())
        self.scene = hover_scene(mission)
        self.rate = float(args.rate)
        self.seconds = float(args.seconds)
        self.noise_m = float(args.noise_mm) * 1e-3
        self.echo = bool(args.echo)
        self.mocap_dst = ("127.0.0.1", int(args.mocap_port))
        self.app_ports = [int(p) for p in args.app_ports]
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tx.setblocking(True)
        # vehicle i: to_app[i] talks to the app's link i, to_mock[i] to mock autopilot i
        self.to_app = [_stamped_socket(p) for p in args.reply_ports]
        self.to_mock = [_stamped_socket(p) for p in args.tap_ports] if not self.echo else []
        self.mock_addr: list[tuple[str, int] | None] = [None, None]
        self.sel = selectors.DefaultSelector()
        for i, s in enumerate(self.to_app):
            self.sel.register(s, selectors.EVENT_READ, ("app", i))
        for i, s in enumerate(self.to_mock):
            self.sel.register(s, selectors.EVENT_READ, ("mock", i))
        self.frame_t = array.array("d")  # send time of frame k+1 (frame numbers start at 1)
        self.sp_t: list[array.array[float]] = [array.array("d"), array.array("d")]
        self.other_from_app = [0, 0]
        self.forwarded = [0, 0]
        self.armed = [False, False]  # from the mock autopilots' HEARTBEATs, as relayed
        self.rng = random.Random(1)
        self.running = True

    def _frame(self, k: int) -> bytes:
        bodies = []
        qz = (math.cos(self.scene.yaw / 2), 0.0, 0.0, math.sin(self.scene.yaw / 2))
        g = self.rng.gauss
        for i, (name, p) in enumerate(zip(self.scene.names, self.scene.positions, strict=True)):
            if i > 0 and not self.armed[i - 1]:
                p = (p[0], p[1], 0.0)  # on the floor below its hover point until armed
            pn = (p[0] + g(0, self.noise_m), p[1] + g(0, self.noise_m), p[2] + g(0, self.noise_m))
            bodies.append(RigidBodyPose(i + 1, name, pn, qz))
        ts = int(time.monotonic() * 1e6)
        return encode_frame(make_frame(k, ts, bodies, latency_us=1000))

    def _drain(self, timeout: float) -> None:
        for key, _ in self.sel.select(timeout):
            role, i = key.data
            sock: socket.socket = key.fileobj  # type: ignore[assignment]
            while True:
                try:
                    data, anc, _flags, addr = sock.recvmsg(4096, 256)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue  # e.g. ECONNREFUSED left by an ICMP error: ignore
                if role == "app":
                    t = _kernel_stamp(anc)
                    if self.echo or MSGID_SET_ATTITUDE_TARGET in mavlink_msgids(data):
                        self.sp_t[i].append(t)
                    else:
                        self.other_from_app[i] += 1
                    dst = self.mock_addr[i]
                    if dst is not None:
                        self.to_mock[i].sendto(data, dst)
                else:
                    armed = heartbeat_armed(data)
                    if armed is not None:
                        self.armed[i] = armed
                    self.mock_addr[i] = (str(addr[0]), int(addr[1]))
                    self.to_app[i].sendto(data, ("127.0.0.1", self.app_ports[i]))
                    self.forwarded[i] += 1

    def run(self) -> dict[str, Any]:
        period = 1.0 / self.rate
        t_end = time.monotonic() + self.seconds
        t_next = time.monotonic() + period
        k = 0
        late = 0
        while self.running:
            now = time.monotonic()
            if now >= t_end:
                break
            rem = t_next - now
            if rem <= 0.0:
                k += 1
                data = self._frame(k)
                self.frame_t.append(time.time())
                self.tx.sendto(data, self.mocap_dst)
                if -rem > 0.5 * period:
                    late += 1  # this frame left more than half a period late
                t_next += period
                if t_next < now - period:  # fell behind a whole period: start again from now
                    t_next = now + period
                # A mocap system's frames are paced by its cameras. When this process ran late
                # (descheduled), the next frame must not leave right behind this one, or the two
                # meet in the app's socket and the app is charged a skip the source made: at
                # least half a period between frames (the schedule catches up at <= 2x the rate).
                t_next = max(t_next, now + 0.5 * period)
                continue
            if rem > 0.0012:
                self._drain(rem - 0.001)  # epoll rounds its timeout up to whole ms
            else:
                self._drain(0.0)
                rem = t_next - time.monotonic()
                if rem > 0:
                    time.sleep(rem)
        self._drain(0.0)
        return {
            "rate_hz": self.rate,
            "frames": list(self.frame_t),
            "setpoints": [list(self.sp_t[0]), list(self.sp_t[1])],
            "other_from_app": self.other_from_app,
            "forwarded_to_app": self.forwarded,
            "late_sends": late,
        }


def _probe(args: argparse.Namespace) -> None:
    probe = Probe(args)

    def _stop(_sig: int, _frm: object) -> None:
        probe.running = False

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print("ready", flush=True)
    out = probe.run()
    Path(args.out).write_text(json.dumps(out))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="role", required=True)
    p = sub.add_parser("probe")
    p.add_argument("--mission", required=True)
    p.add_argument("--set", action="append")
    p.add_argument("--rate", type=float, required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--noise-mm", type=float, default=1.0)
    p.add_argument("--mocap-port", type=int, required=True)
    p.add_argument("--app-ports", type=int, nargs=2, default=[0, 0])
    p.add_argument("--reply-ports", type=int, nargs=2, required=True)
    p.add_argument("--tap-ports", type=int, nargs=2, default=[0, 0])
    p.add_argument("--echo", action="store_true")
    p.add_argument("--out", required=True)
    a = sub.add_parser("autopilots")
    a.add_argument("--mission", required=True)
    a.add_argument("--set", action="append")
    a.add_argument("--tap-ports", type=int, nargs=2, required=True)
    e = sub.add_parser("echo")
    e.add_argument("--port", type=int, required=True)
    e.add_argument("--reply-ports", type=int, nargs=2, required=True)
    args = ap.parse_args(argv)
    if args.role == "probe":
        _probe(args)
    elif args.role == "autopilots":
        asyncio.run(_autopilots(args))
    else:
        asyncio.run(_echo(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
