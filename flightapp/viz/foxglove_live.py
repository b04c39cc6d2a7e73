"""The flight live in Foxglove: the Foxglove WebSocket protocol (`foxglove.websocket.v1`) served by
the Foxglove SDK (docs/foxglove.md).

Off the control loop by construction: the messages come from foxglove_log.FoxgloveView, which runs
on the flight log's writer thread (batches every 0.1 s of flight time, after the control loop put
its records in the log's bounded queue). The SDK's server runs on its own (Rust) threads; `publish`
hands it the encoded bytes and returns. Each client has a bounded backlog (`backlog` messages):
when a client does not read, its oldest data messages are dropped, nothing queues without bound
and nothing waits for it.

Loopback (127.0.0.1) unless an address is given: the protocol has no authentication, and a server
on another interface shows the flight to anyone who can reach that port (docs/foxglove.md).
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import msgspec
from foxglove.websocket import ServerListener, WebSocketServer
from mcap.reader import make_reader

import foxglove
from flightapp.log.flightlog import read_log
from flightapp.viz.foxglove_log import DEFAULT_RATE_HZ, ChannelSpec, FoxgloveView, channel_specs
from flightapp.viz.foxglove_scene import SceneGeometry
from foxglove import Schema

__all__ = [
    "DEFAULT_BACKLOG",
    "DEFAULT_PORT",
    "FoxgloveAddress",
    "FoxgloveError",
    "LiveServer",
    "log_geometry",
    "parse_address",
    "replay_log",
]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765  # Foxglove's default for a WebSocket connection
SUBSCRIBE_GRACE_S = 0.5
DEFAULT_BACKLOG = 256  # messages per client; ~1 s of every channel at the default 20 Hz


class FoxgloveError(ValueError):
    """A --foxglove address that does not parse, or a server that cannot start (the reason)."""


@dataclass(frozen=True, slots=True)
class FoxgloveAddress:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT


def parse_address(text: str) -> FoxgloveAddress:
    """[HOST:]PORT (PORT 0: one the OS chooses; "": the default address); a bare HOST is refused."""
    if text == "":
        return FoxgloveAddress()
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    if not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise FoxgloveError(f"--foxglove {text!r}: expected [HOST:]PORT with PORT 0-65535")
    return FoxgloveAddress(host, int(port_s))


SERVER_NICE = 19  # the SDK threads' nice value (Linux: per thread); the flight's threads keep 0


SDK_THREAD_PREFIX = "tokio-"  # the SDK's runtime names its threads tokio-*
NAMING_WITHIN_S = 0.2  # a new thread carries its parent's name until it sets its own


def _thread_names() -> dict[int, str]:
    """This process's threads by id and name (empty off Linux, without /proc)."""
    out: dict[int, str] = {}
    try:
        for t in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{t}/comm") as fh:
                    out[int(t)] = fh.read().strip()
            except OSError:  # ended while listed
                continue
    except OSError:
        pass
    return out


def _new_sdk_threads(before: set[int]) -> set[int]:
    """The threads started since `before` that the SDK named: by name, not by "not Python's", so
    that a Python thread starting at the same moment (no native id yet) is never taken for one.
    Waits up to NAMING_WITHIN_S for new threads still bearing their parent's name."""
    deadline = time.monotonic() + NAMING_WITHIN_S
    while True:
        new = {t: n for t, n in _thread_names().items() if t not in before}
        unnamed = [n for n in new.values() if not n.startswith(SDK_THREAD_PREFIX)]
        if not unnamed or time.monotonic() >= deadline:
            return {t for t, n in new.items() if n.startswith(SDK_THREAD_PREFIX)}
        time.sleep(0.005)


def _renice(tids: set[int], nice: int) -> int:
    """Set the nice value of these threads of this process (never lowers it: no privilege needed);
    returns how many were changed. Only the SDK's (`_new_sdk_threads`): a Python thread at a low
    priority could hold the interpreter lock while the control loop waits for it."""
    n = 0
    for tid in tids:
        try:
            if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
                n += 1
        except OSError:  # the thread ended, or not permitted: its priority stays
            continue
    return n


class _Subscriptions(ServerListener):
    """The SDK's ServerListener (called on its threads): has any client subscribed yet?"""

    def __init__(self) -> None:
        self.any = threading.Event()

    def on_subscribe(self, client: object, channel: object) -> None:
        self.any.set()


class LiveServer:
    """A Foxglove WebSocket server with its own SDK context (no global state: two servers, or a
    test's, do not share channels).

    Every channel of the flight is created in the context *before* the server starts (`specs`):
    a client then reads the advertisement of every channel before the SDK reads its first
    message, so it can subscribe to any of them at once. Why not create them as they come: the
    SDK (connected_client.rs `advertise_channels`, read in its 0.26 source; 0.30.3 reproduces it)
    sends a connected client the advertisement of a newly created channel *before* it records the
    channel for that client, so a client that subscribes as soon as it reads the advertisement
    (the Foxglove app and the tests' client do) can be refused ("unknown channel") and never get
    that channel for the whole flight (seen on a loaded machine: the live test lost /control).
    The flight's channels are known before take-off (foxglove_log.channel_specs: the vehicles'
    ids), so the CLI declares them when it starts the server, before any link opens."""

    def __init__(
        self,
        address: FoxgloveAddress,
        specs: Sequence[ChannelSpec] = (),
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        threads_before = set(_thread_names())
        self._ctx = foxglove.Context()
        self._subs = _Subscriptions()
        self.host = address.host
        self._backlog = backlog
        self._channels: dict[str, foxglove.Channel] = {}
        for spec in specs:  # before the server: no client can be connected yet (class doc)
            self._channel(spec)
        self._server = self._start(address.port)
        # the SDK's own threads (Rust, they never hold the interpreter) yield the cores to the
        # control loop: at the default priority their websocket work for a client took the
        # loop's core often enough to raise its p99 (docs/foxglove.md, measured)
        self.reniced = _renice(_new_sdk_threads(threads_before), SERVER_NICE)
        self.published = 0
        self._closed = False
        self.late_channels: list[str] = []  # created while serving (the SDK's race applies)

    def _start(self, port: int) -> WebSocketServer:
        try:
            return foxglove.start_server(
                name="flightapp",
                host=self.host,
                port=port,
                context=self._ctx,
                server_listener=self._subs,
                message_backlog_size=self._backlog,
            )
        except Exception as e:  # the SDK raises its own RuntimeError for a bind failure
            for ch in self._channels.values():
                ch.close()
            raise FoxgloveError(f"--foxglove {self.host}:{port}: cannot serve ({e})") from None

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def wait_for_subscriber(self, timeout: float | None = None) -> bool:
        """Block until a client subscribed to a channel (True) or the timeout passed (False)."""
        return self._subs.any.wait(timeout)

    def advertise(self, specs: Sequence[ChannelSpec]) -> None:
        """The sink's declaration (foxglove_log.FoxgloveSink): the channels were created with the
        server; one that was not is created now, while clients may be connected, and logged (a
        client that subscribes to it at once may be refused: the class doc)."""
        if self._closed:
            return
        for spec in specs:
            if spec.topic not in self._channels:
                self._channel(spec)
                self.late_channels.append(spec.topic)
                log.warning(
                    "foxglove: channel %s declared after the server started: a client may miss it",
                    spec.topic,
                )

    def _channel(self, spec: ChannelSpec) -> foxglove.Channel:
        """The channel of `spec`, created (advertised to every client) if it was not yet."""
        ch = self._channels.get(spec.topic)
        if ch is None:
            ch = foxglove.Channel(
                spec.topic,
                schema=Schema(
                    name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                ),
                message_encoding=spec.message_encoding,
                context=self._ctx,
            )
            self._channels[spec.topic] = ch
        return ch

    def publish(self, spec: ChannelSpec, data: bytes, t_ns: int) -> None:
        if self._closed:
            return
        self._channel(spec).log(data, log_time=t_ns)
        self.published += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for ch in self._channels.values():
            ch.close()
        self._server.stop()


def replay_log(
    path: Path,
    server: LiveServer,
    speed: float = 1.0,
    rate_hz: float = DEFAULT_RATE_HZ,
    wait_for_client: float | None = None,
    sleep: Callable[[float], None] = time.sleep,
    now: Callable[[], float] = time.monotonic,
) -> int:
    """Serve a flight log's channels live at `speed` x the flight's pace, through the same view as
    a flight (FoxgloveView). Every channel is advertised first; with `wait_for_client` (seconds;
    inf: until one comes), the replay starts when a client subscribed (and SUBSCRIBE_GRACE_S
    later: a client subscribes to several channels at once, the SDK reports them one by one). Returns the number of records played. Raises FoxgloveError for a log without the scene's
    geometry (one written before flightapp wrote Foxglove channels) or no client in time, and the
    log's own LogFormatError / LogVersionError."""
    if not (math.isfinite(speed) and speed > 0):
        raise FoxgloveError(f"--speed must be a finite K > 0, got {speed}")
    geometry = log_geometry(path)
    view = FoxgloveView(geometry, [server], rate_hz)
    server.advertise(channel_specs(geometry.vehicle_ids))
    t_wall0: float | None = None
    t_log0 = 0.0
    n = 0
    if wait_for_client is not None:
        timeout = None if math.isinf(wait_for_client) else wait_for_client
        if not server.wait_for_subscriber(timeout):
            raise FoxgloveError(f"{server.url}: no client subscribed in {wait_for_client} s")
        sleep(SUBSCRIBE_GRACE_S)
    for rec in read_log(path):
        if t_wall0 is None:
            t_wall0, t_log0 = now(), rec.t
        ahead = (rec.t - t_log0) / speed - (now() - t_wall0)
        if ahead > 0:
            sleep(ahead)
        view(rec.topic, rec.t, rec.data)
        n += 1
    return n


def log_geometry(path: Path) -> SceneGeometry:
    """The scene geometry a flight log carries in its metadata; FoxgloveError (the reason) for a
    log without it."""
    try:
        with open(path, "rb") as fh:
            for md in make_reader(fh).iter_metadata():
                if md.name == SceneGeometry.METADATA_NAME:
                    return SceneGeometry.from_metadata(dict(md.metadata))
    except (msgspec.ValidationError, msgspec.DecodeError, KeyError) as e:
        raise FoxgloveError(f"{path}: metadata {SceneGeometry.METADATA_NAME!r}: {e}") from None
    except Exception as e:  # mcap raises assorted errors on a file without a summary
        raise FoxgloveError(
            f"{path}: cannot read its metadata ({type(e).__name__}: {e}); a truncated log has no "
            "summary section, so no scene geometry"
        ) from None
    raise FoxgloveError(
        f"{path}: no scene geometry (metadata {SceneGeometry.METADATA_NAME!r}): the log was "
        "written before flightapp wrote Foxglove channels; `flightapp replay` without --foxglove "
        "still plays it"
    )
