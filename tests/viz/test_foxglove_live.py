"""During a SITL flight, Foxglove WebSocket clients (foxglove.websocket.v1) get the flight's channels
at the configured rate; one that stops reading does not slow the flight or the others."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from flightapp.runtime.app import RuntimeOptions
from flightapp.viz.foxglove_live import FoxgloveAddress, FoxgloveError, LiveServer, parse_address
from flightapp.viz.foxglove_log import ChannelSpec, channel_specs
from tests.viz.conftest import fly, short_hover
from tests.viz.protobuf import decode
from tests.viz.wsclient import FoxgloveClient

# wall clock: the flight is lockstep, but the clients, the SDK's threads and the publish timings
# are real time, and their bounds (a stalled client slows nothing) are measured against it
pytestmark = pytest.mark.realtime

RATE_HZ = 10.0  # not the default 20: the configured rate is the one served and logged


class TimedServer:
    """The live server, every publish() timed: what the log writer's thread waits for."""

    def __init__(self, server: LiveServer) -> None:
        self.server = server
        self.durations: list[float] = []

    def advertise(self, specs: Sequence[ChannelSpec]) -> None:
        self.server.advertise(specs)

    def publish(self, spec: ChannelSpec, data: bytes, t_ns: int) -> None:
        t0 = time.perf_counter()
        self.server.publish(spec, data, t_ns)
        self.durations.append(time.perf_counter() - t0)


@pytest.mark.sitl
@pytest.mark.timeout(240)
def test_live_clients_get_the_scene_at_the_rate_and_a_stalled_one_slows_nothing(
    tmp_path: Path,
) -> None:
    server = LiveServer(
        FoxgloveAddress("127.0.0.1", 0), channel_specs(short_hover().vehicle_ids), backlog=64
    )
    timed = TimedServer(server)
    good = FoxgloveClient(server.port, {"/tf", "/scene", "/control"})
    stalled = FoxgloveClient(server.port, {"/tf", "/scene", "/control"}, stall_after_subscribe=True)
    try:
        good.start()
        stalled.start()
        s = fly(short_hover(), tmp_path, RuntimeOptions(foxglove=timed, foxglove_rate_hz=RATE_HZ))
        assert stalled.subscribed.wait(5.0), "the stalled client never subscribed"
        time.sleep(0.5)  # the last batch on its way to the good client
    finally:
        good.stop()
        stalled.stop()
        server.close()
    assert good.error is None, good.error
    assert stalled.error is None, stalled.error
    # a subscription the server refused ("Unknown channel ID") shows here, not as a missing topic
    assert good.status_errors == [], good.status_errors
    assert s.completed, s.abort_reason
    assert good.subprotocol == "foxglove.sdk.v1"  # (foxglove.websocket.v1 by its SDK name)
    assert good.server_info is not None
    assert good.server_info["name"] == "flightapp"

    by_topic: dict[str, list[Any]] = {}
    for r in good.received:
        by_topic.setdefault(r.topic, []).append(r)
    ads = {a.topic: a for a in good.channels.values()}
    assert ads["/scene"].schema_name == "foxglove.SceneUpdate"
    assert ads["/tf"].schema_name == "foxglove.FrameTransforms"
    assert ads["/control"].schema_encoding == "jsonschema"
    # every scene and transform decodes with the advertised schema, and is the flight's
    for topic in ("/scene", "/tf"):
        a = ads[topic]
        msgs = [decode(a.schema_name, a.schema, r.payload) for r in by_topic[topic]]
        assert msgs
    ents = {
        e["id"]
        for e in decode(
            ads["/scene"].schema_name, ads["/scene"].schema, by_topic["/scene"][-1].payload
        )["entities"]
    }
    vids = short_hover().vehicle_ids
    assert {
        "bar",
        "geofence",
        *(f"vehicle/{v}" for v in vids),
        *(f"cable/{v}" for v in vids),
    } <= ents
    json.loads(by_topic["/control"][-1].payload)  # the log's own channels come live too

    # the configured rate (log time), and what the log has is what was served
    t = np.array([r.log_time_ns for r in by_topic["/scene"]]) / 1e9
    assert np.median(np.diff(t)) == pytest.approx(1 / RATE_HZ, abs=2e-3)
    assert s.log is not None
    with open(s.log, "rb") as fh:
        logged = [m.log_time for _, ch, m in make_reader(fh).iter_messages(topics=["/scene"])]
    assert [r.log_time_ns for r in by_topic["/scene"]] == logged[-len(by_topic["/scene"]) :]

    # the stalled client: the server dropped for it (it got a fraction of what the other got) and
    # never made the log writer's thread wait for it: it read nothing for the whole flight (~25 s),
    # and no publish took more than a scheduling hiccup on a loaded machine (a publish waiting for
    # that client would have waited for the rest of the flight)
    assert len(stalled.received) < 0.5 * len(good.received)
    assert max(timed.durations) < 0.25, max(timed.durations)
    assert np.median(timed.durations) < 1e-3


def test_the_sdk_server_speaks_the_protocol_under_its_new_name_only() -> None:
    """Measured, so that docs/foxglove.md stays true: a client offering only
    `foxglove.websocket.v1` is refused; one offering both gets `foxglove.sdk.v1`."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    old, new = Subprotocol("foxglove.websocket.v1"), Subprotocol("foxglove.sdk.v1")
    server = LiveServer(FoxgloveAddress("127.0.0.1", 0))
    url = f"ws://127.0.0.1:{server.port}"
    try:
        with pytest.raises(InvalidStatus, match="400"):
            connect(url, subprotocols=[old], open_timeout=5.0)
        with connect(url, subprotocols=[old, new], open_timeout=5.0) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            assert json.loads(ws.recv(timeout=5.0))["op"] == "serverInfo"
    finally:
        server.close()


def test_address_parses_and_a_taken_port_is_refused() -> None:
    assert parse_address("9000") == FoxgloveAddress("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:8765") == FoxgloveAddress("0.0.0.0", 8765)
    assert parse_address("[::1]:1234") == FoxgloveAddress("::1", 1234)
    for bad in ("host", "host:", "1:99999", "x:-1"):
        with pytest.raises(FoxgloveError, match="HOST:"):
            parse_address(bad)
    first = LiveServer(FoxgloveAddress("127.0.0.1", 0))
    try:
        with pytest.raises(FoxgloveError, match=f"127.0.0.1:{first.port}: cannot serve"):
            LiveServer(FoxgloveAddress("127.0.0.1", first.port))
    finally:
        first.close()


@pytest.mark.timeout(60)
def test_clients_that_subscribe_at_once_get_every_channel() -> None:
    """The SDK advertises a channel created while a client is connected before it can take that
    client's subscription (LiveServer's doc): the server is built with every channel in place,
    so clients that connect and subscribe at once (as the Foxglove app) are never refused.
    Several rounds of the flight's own channel set, each with two clients."""
    specs = channel_specs(("a", "b"))
    topics = {s.topic for s in specs}
    for _ in range(5):
        server = LiveServer(FoxgloveAddress("127.0.0.1", 0), specs)
        clients = [FoxgloveClient(server.port, None) for _ in range(2)]
        try:
            for c in clients:
                c.start()
            for c in clients:
                assert c.subscribed.wait(10.0), "a client never subscribed"
            deadline = time.monotonic() + 10.0
            while (
                any({a.topic for a in c.channels.values()} != topics for c in clients)
                and time.monotonic() < deadline
            ):
                time.sleep(0.01)
            time.sleep(0.2)  # the last subscription on its way to the server
            server.advertise(specs)  # the flight's declaration: nothing new, nothing late
            for spec in specs:
                server.publish(spec, b"{}", 1)
            deadline = time.monotonic() + 10.0
            while (
                any({r.topic for r in c.received} != topics for c in clients)
                and time.monotonic() < deadline
            ):
                time.sleep(0.01)
        finally:
            for c in clients:
                c.stop()
            server.close()
        assert server.late_channels == []
        for c in clients:
            assert c.error is None, c.error
            assert c.status_errors == [], c.status_errors
            assert c.connections == 1  # no restart: one connection for the whole run
            assert {a.topic for a in c.channels.values()} == topics
            assert {r.topic for r in c.received} == topics


def test_a_channel_declared_late_is_served_and_named() -> None:
    server = LiveServer(FoxgloveAddress("127.0.0.1", 0), channel_specs(("a", "b")))
    try:
        server.advertise(channel_specs(("a", "c")))
    finally:
        server.close()
    assert server.late_channels == ["/pose/c"]


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="thread priorities via /proc")
def test_the_sdk_threads_yield_the_cores_and_python_threads_keep_their_priority() -> None:
    import os
    import threading

    from flightapp.viz.foxglove_live import SERVER_NICE

    server = LiveServer(FoxgloveAddress("127.0.0.1", 0), channel_specs(("a", "b")))
    try:
        python = {t.native_id for t in threading.enumerate()}
        prio = {
            int(t): os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir("/proc/self/task")
        }
        names = {int(t): Path(f"/proc/self/task/{t}/comm").read_text().strip() for t in prio}
    finally:
        server.close()
    sdk = {t for t, n in names.items() if n.startswith("tokio-")}
    assert sdk, names  # the SDK runs its server on tokio threads
    assert all(prio[t] == SERVER_NICE for t in sdk), (prio, names)
    # the flight's threads: untouched (an SDK thread that called into Python, a listener's
    # callback, is listed by threading too: the names tell them apart)
    ours = {t for t in python if t in prio and t not in sdk}
    assert ours
    assert all(prio[t] == 0 for t in ours), (prio, names)
