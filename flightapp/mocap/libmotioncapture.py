"""`mocap.system: motioncapture`: libmotioncapture (PyPI `motioncapture`, the library Crazyswarm2 uses)
as a frame source: its Vicon DataStream SDK, VRPN, Qualisys and OptiTrack clients.

The library's Python binding (1.1) has two calls: `connect(backend, options)` and a blocking
`waitForNextFrame()`, after which `rigidBodies` maps each tracked body's name to its position [m]
and quaternion, in the system's own axes. It gives no frame number, no capture time and no latency.

It runs in a worker process (`python -m flightapp.mocap.libmotioncapture_worker`), not in a thread of
the flight process: `connect()` holds the interpreter lock for the whole handshake (measured: a
thread in `connect("qualisys", ...)` froze the event loop until the SDK's 5 s timeout, so an emulator
on that loop could never answer), and a `waitForNextFrame()` that never returns cannot be cancelled
in a thread but a process can be killed. The worker writes one record per frame to a pipe; here, on
the event loop, each frame is numbered (our count, monotonic across worker restarts) and stamped with
its arrival time on the injected clock, converted once to the world frame by the configured
convention, and handed to `MocapReceiver.accept`: newest wins, stale checks, counters and the
runtime's mocap gate apply as for every other source. The worker is restarted after it exits
(connection refused, server gone), every `reconnect_s`.

Worker -> client records: <c I> kind, payload length; then the payload.
  b"C": connected (payload: the backend name)
  b"F": a frame: <I> body count; per body <H> name length, the UTF-8 name, <7d> x y z qw qx qy qz
  b"E": an error text; the worker exits after it
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import json
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from flightapp.clock import Clock
from flightapp.mocap.conventions import SourceConvention
from flightapp.mocap.libmotioncapture_worker import (
    COUNT,
    NAME_LEN,
    POSE,
    RECORD,
    RawBody,
)
from flightapp.mocap.receiver import MocapReceiver, ProtocolError
from flightapp.mocap.wire import MocapFrame, RigidBodyPose

log = logging.getLogger(__name__)

BACKENDS = ("vicon", "vrpn", "qualisys", "optitrack")
MAX_RECORD = 1 << 20
QUAT_NORM_TOL = 1e-3
INSTALL_HINT = "pip install 'flightapp[motioncapture]'"


class MotionCaptureMissing(RuntimeError):
    """The optional `motioncapture` package is not installed."""


def available() -> bool:
    return importlib.util.find_spec("motioncapture") is not None


def require() -> None:
    if not available():
        raise MotionCaptureMissing(
            f"mocap.system motioncapture: the motioncapture package is not installed ({INSTALL_HINT})"
        )


# ------------------------------------------------------------------ records
def decode_bodies(payload: bytes) -> tuple[RawBody, ...]:
    """A frame record's payload -> its bodies. Strict: every byte accounted for."""
    if len(payload) < COUNT.size:
        raise ProtocolError("too_short", f"{len(payload)} bytes")
    (n,) = COUNT.unpack_from(payload, 0)
    pos = COUNT.size
    out = []
    for _ in range(n):
        if pos + NAME_LEN.size > len(payload):
            raise ProtocolError("truncated", "body name length past the end")
        (k,) = NAME_LEN.unpack_from(payload, pos)
        pos += NAME_LEN.size
        if pos + k + POSE.size > len(payload):
            raise ProtocolError("truncated", "body past the end")
        try:
            name = payload[pos : pos + k].decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("bad_name", "not UTF-8") from None
        pos += k
        v = POSE.unpack_from(payload, pos)
        pos += POSE.size
        out.append(RawBody(name, (v[0], v[1], v[2]), (v[3], v[4], v[5], v[6])))
    if pos != len(payload):
        raise ProtocolError("bad_length", f"{len(payload) - pos} bytes after the bodies")
    return tuple(out)


def to_frame(
    frame_number: int,
    t_arrival: float,
    bodies: Sequence[RawBody],
    names: Sequence[str],
    conv: SourceConvention,
) -> MocapFrame:
    """Our frame from the library's bodies: numbered by us, stamped with the arrival time (the
    binding gives no capture time: source time = arrival, latency 0 = unknown), in the world frame.
    A body with non-finite values is not tracked (the Qualisys backend reports NaN); a quaternion
    that is not unit (|q| off by more than 1e-3) rejects the frame."""
    ids = {n: k + 1 for k, n in enumerate(names)}
    out: list[RigidBodyPose] = []
    for b in bodies:
        bid = ids.get(b.name, len(ids) + len(out) + 1)
        vals = (*b.position, *b.quaternion)
        if not all(math.isfinite(v) for v in vals):
            out.append(RigidBodyPose(bid, b.name, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), False))
            continue
        w, x, y, z = b.quaternion
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise ProtocolError("bad_quaternion", f"body {b.name!r}: |q| = {norm:.6f}")
        q = (w / norm, x / norm, y / norm, z / norm)
        out.append(
            RigidBodyPose(
                bid, b.name, conv.position_to_world(b.position), conv.quaternion_to_world(q), True
            )
        )
    return MocapFrame(frame_number, round(t_arrival * 1e6), 0, tuple(out))


# ------------------------------------------------------------------ options
def library_options(
    backend: str,
    host: str,
    server_port: int | None,
    listen: str,
    extra: Mapping[str, str],
) -> dict[str, str]:
    """The options libmotioncapture's `connect` takes for `backend`, from the mission's fields:
    vicon, vrpn: hostname (host[:server_port]); qualisys: hostname, port = its *base* port (the SDK
    connects to base + 1, the little-endian server, so server_port 22223 -> port 22222);
    optitrack: hostname, port_command (server_port), interface_ip (listen). `extra` last, as given."""
    opts: dict[str, str] = {"hostname": host}
    if backend in ("vicon", "vrpn") and server_port is not None:
        opts["hostname"] = f"{host}:{server_port}"
    elif backend == "qualisys" and server_port is not None:
        opts["port"] = str(server_port - 1)
    elif backend == "optitrack":
        if server_port is not None:
            opts["port_command"] = str(server_port)
        if listen not in ("", "0.0.0.0"):
            opts["interface_ip"] = listen
    opts.update(extra)
    return opts


# ------------------------------------------------------------------ the client
@dataclass(slots=True)
class MotionCaptureStatus:
    connected: bool = False
    starts: int = 0  # worker processes started
    frames: int = 0  # frame records received
    last_error: str = ""


class MotionCaptureClient:
    """Runs the libmotioncapture worker and feeds its frames to `receiver` (restarting it)."""

    def __init__(
        self,
        receiver: MocapReceiver,
        backend: str,
        options: Mapping[str, str],
        convention: SourceConvention,
        names: Sequence[str],
        clock: Clock,
        reconnect_s: float = 1.0,
    ) -> None:
        self.receiver = receiver
        self.backend = backend
        self.options = dict(options)
        self.conv = convention
        self.names = tuple(names)
        self.clock = clock
        self.reconnect_s = reconnect_s
        self.status = MotionCaptureStatus()
        self._proc: asyncio.subprocess.Process | None = None

    def command(self) -> list[str]:
        return [
            sys.executable,
            "-m",
            "flightapp.mocap.libmotioncapture_worker",
            self.backend,
            json.dumps(self.options),
            *self.names,
        ]

    async def run(self) -> None:
        while True:
            try:
                await self._session()
            except (OSError, ProtocolError) as exc:
                self.status.last_error = str(exc)
                log.warning("motioncapture: %s", exc)
            self.status.connected = False
            await self.clock.sleep(self.reconnect_s)

    async def _session(self) -> None:
        cmd = self.command()
        proc = await asyncio.create_subprocess_exec(
            *cmd,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        self._proc = proc
        self.status.starts += 1
        assert proc.stdout is not None
        assert proc.stderr is not None
        errs = asyncio.create_task(_log_lines(proc.stderr), name="motioncapture-stderr")
        try:
            await self._read(proc.stdout)
        finally:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
            errs.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await errs
            self._proc = None

    async def _read(self, stdout: asyncio.StreamReader) -> None:
        while True:
            try:
                head = await stdout.readexactly(RECORD.size)
            except asyncio.IncompleteReadError:
                return  # the worker exited
            kind, size = RECORD.unpack(head)
            if size > MAX_RECORD:
                raise ProtocolError("bad_size", f"worker record of {size} bytes")
            payload = await stdout.readexactly(size)
            if kind == b"F":
                self._frame(payload)
            elif kind == b"C":
                self.status.connected = True
                log.info("motioncapture: connected (%s)", payload.decode("utf-8", "replace"))
            elif kind == b"E":
                self.status.last_error = payload.decode("utf-8", "replace")
                log.warning("motioncapture: %s", self.status.last_error)
            else:
                raise ProtocolError("bad_type", f"worker record {kind!r}")

    def _frame(self, payload: bytes) -> None:
        rx = self.receiver
        rx.counters.datagrams += 1
        try:
            frame = to_frame(
                self.status.frames, self.clock.now(), decode_bodies(payload), self.names, self.conv
            )
        except ProtocolError as exc:
            rx.reject(exc.reason)
            return
        self.status.frames += 1
        rx.accept(frame)

    async def close(self) -> None:
        proc = self._proc
        if proc is not None and proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()


async def _log_lines(stream: asyncio.StreamReader) -> None:
    """The library's own messages (it prints to stdout and stderr) to our log."""
    while line := await stream.readline():
        log.info("motioncapture: %s", line.decode("utf-8", "replace").rstrip())
