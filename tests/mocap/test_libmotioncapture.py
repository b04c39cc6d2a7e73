"""`mocap.system: motioncapture`: the worker's records, our numbering and arrival stamps, the
convention, the options handed to libmotioncapture, the config rules and the missing-extra error.
The worker runs for real where the package is installed (its `mock` backend needs no server)."""

from __future__ import annotations

import asyncio
import contextlib
import io
import math
import sys
import types
from typing import Any

import pytest

from flightapp.clock import WallClock
from flightapp.config.errors import ConfigError
from flightapp.config.loader import load_mission
from flightapp.mocap import libmotioncapture as lmc
from flightapp.mocap import libmotioncapture_worker as worker
from flightapp.mocap.adapters import MocapConfigError, make_mocap_source
from flightapp.mocap.conventions import Y_UP, SourceConvention
from flightapp.mocap.receiver import BodyMap, MocapReceiver, ProtocolError
from tests.mocap.waiting import wait_for

BODIES = BodyMap("bar", ("astec", "tarot"))
HOVER = "missions/hover.yaml"
MC = "mocap={system: motioncapture, backend: %s, host: 10.0.0.7%s}"
S = math.sqrt(0.5)


def _records(data: bytes) -> list[tuple[bytes, bytes]]:
    out, pos = [], 0
    while pos < len(data):
        kind, n = worker.RECORD.unpack_from(data, pos)
        pos += worker.RECORD.size
        out.append((kind, data[pos : pos + n]))
        pos += n
    return out


# ---------------------------------------------------------------- records and frames
def test_body_records_round_trip_and_truncation_is_rejected_by_reason() -> None:
    bodies = (
        worker.RawBody("bar", (0.1, -0.2, 0.3), (1.0, 0.0, 0.0, 0.0)),
        worker.RawBody("crazyflie_über_long_name_07", (1.0, 2.0, 3.0), (S, 0.0, S, 0.0)),
    )
    rec = worker.encode_bodies(bodies)
    ((kind, payload),) = _records(rec)
    assert kind == b"F"
    assert lmc.decode_bodies(payload) == bodies
    for cut, reason in ((2, "too_short"), (5, "truncated"), (len(payload) - 1, "truncated")):
        with pytest.raises(ProtocolError) as e:
            lmc.decode_bodies(payload[:cut])
        assert e.value.reason == reason
    with pytest.raises(ProtocolError) as e:
        lmc.decode_bodies(payload + b"\x00")
    assert e.value.reason == "bad_length"


def test_frames_are_numbered_and_stamped_by_us_in_the_configured_convention() -> None:
    raw = [
        worker.RawBody("tarot", (1.0, 2.0, 3.0), (S, 0.0, S, 0.0)),  # yaw 90 deg about y-up's up
        worker.RawBody(
            "bar", (math.nan,) * 3, (math.nan,) * 4
        ),  # the Qualisys SDK's untracked body
    ]
    f = lmc.to_frame(41, 12.5, raw, BODIES.names(), SourceConvention(Y_UP, "m"))
    assert f.frame_number == 41
    assert f.timestamp_us == 12_500_000
    assert f.latency_us == 0
    tarot, bar = f.bodies
    assert (tarot.id, tarot.name, tarot.valid) == (3, "tarot", True)
    assert tarot.position == (1.0, -3.0, 2.0)  # world (x, -z, y)
    assert tarot.quaternion == pytest.approx((S, 0.0, 0.0, S))  # yaw about world z
    assert not bar.valid
    with pytest.raises(ProtocolError) as e:
        lmc.to_frame(0, 0.0, [worker.RawBody("bar", (0, 0, 0), (0.9, 0, 0, 0))], ("bar",), Y_UP_M)
    assert e.value.reason == "bad_quaternion"


Y_UP_M = SourceConvention(Y_UP, "m")


def test_library_options_per_backend() -> None:
    assert lmc.library_options("vicon", "10.0.0.1", None, "0.0.0.0", {}) == {"hostname": "10.0.0.1"}
    assert lmc.library_options("vicon", "10.0.0.1", 801, "0.0.0.0", {}) == {
        "hostname": "10.0.0.1:801"
    }
    # the Qualisys SDK connects to its base port + 1 (the little-endian server)
    assert lmc.library_options("qualisys", "h", 22223, "0.0.0.0", {})["port"] == "22222"
    assert lmc.library_options("optitrack", "h", 1510, "192.168.1.5", {"x": "1"}) == {
        "hostname": "h",
        "port_command": "1510",
        "interface_ip": "192.168.1.5",
        "x": "1",
    }


# ---------------------------------------------------------------- the worker
def test_worker_sends_the_named_bodies_and_reports_failures(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    class RB:
        def __init__(self, name: str, p: tuple[float, float, float]) -> None:
            self.name = name
            self.position = list(p)
            self.rotation = types.SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0)

    class Fake:
        frames = 0

        def waitForNextFrame(self) -> None:
            Fake.frames += 1
            if Fake.frames > 2:
                raise RuntimeError("server gone")

        @property
        def rigidBodies(self) -> dict[str, Any]:
            return {"bar": RB("bar", (1.0, 2.0, 3.0)), "cf7": RB("cf7", (0.0, 0.0, 0.0))}

    seen: list[tuple[str, dict[str, str]]] = []

    def connect(backend: str, options: dict[str, str]) -> Fake:
        seen.append((backend, options))
        return Fake()

    monkeypatch.setitem(sys.modules, "motioncapture", types.SimpleNamespace(connect=connect))
    out = io.BytesIO()
    assert worker.serve("qualisys", {"hostname": "h"}, frozenset({"bar"}), out) == 1
    recs = _records(out.getvalue())
    assert [k for k, _ in recs] == [b"C", b"F", b"F", b"E"]
    assert lmc.decode_bodies(recs[1][1]) == (
        worker.RawBody("bar", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)),
    )
    assert recs[3][1] == b"RuntimeError: server gone"
    assert seen == [("qualisys", {"hostname": "h"})]


needs_motioncapture = pytest.mark.skipif(
    not lmc.available(),
    reason="the optional motioncapture package is not installed (pip install 'flightapp[motioncapture]')",
)


class CountingClock(WallClock):
    """Wall-clock sleeps, but now() is ours: arrival stamps must come from the injected clock."""

    def __init__(self) -> None:
        self.t = 1000.0

    def now(self) -> float:
        self.t += 0.25
        return self.t


@needs_motioncapture
@pytest.mark.asyncio
async def test_client_runs_the_worker_numbers_frames_and_restarts_it() -> None:
    clock = CountingClock()
    rx = MocapReceiver(BODIES, clock)
    client = lmc.MotionCaptureClient(
        rx,
        "mock",  # libmotioncapture's own test backend: two bodies, no server
        {"rate": "100", "rigid_bodies": "bar(0.5,0.0,1.0,1,0,0,0);astec(0,0,0,1,0,0,0)"},
        SourceConvention(),
        BODIES.names(),
        clock,
    )
    task = asyncio.create_task(client.run())
    try:
        obs = None
        async with asyncio.timeout(20):
            while obs is None or obs.seq < 5:
                obs = await rx.slot.take_newer()
        assert client.status.connected
        assert obs.frame_number == obs.seq - 1  # numbered by us, from 0
        assert obs.t_arrival > 1000.0  # stamped on the injected clock
        # no capture time from the library: the source time is our stamp on arrival (the clock's
        # previous reading; the receiver reads it once more when it accepts the frame)
        assert obs.t_arrival - obs.t_source == pytest.approx(0.25)
        assert obs.bar is not None
        assert list(obs.bar.position) == pytest.approx([0.5, 0.0, 1.0])
        assert obs.vehicles[1] is None  # tarot is not in the stream
        assert rx.counters.body_missing[2] >= 5
        proc = client._proc
        assert proc is not None
        proc.kill()  # the worker dies: restarted, and the frame numbers go on
        n = client.status.frames
        await wait_for(lambda: client.status.starts >= 2 and client.status.frames > n + 3, 20)
        assert rx.counters.restarts == 0
        assert rx.counters.stale == 0
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await client.close()


# ---------------------------------------------------------------- config and factory
def test_config_requires_a_backend_and_refuses_its_fields_elsewhere() -> None:
    with pytest.raises(ConfigError, match="backend"):
        load_mission(HOVER, ["mocap={system: motioncapture, host: h}"])
    with pytest.raises(ConfigError, match="backend"):
        load_mission(HOVER, ["mocap={system: vicon, backend: vicon}"])
    with pytest.raises(ConfigError, match="backend_options"):
        load_mission(HOVER, ["mocap={system: vicon, backend_options: {a: b}}"])
    with pytest.raises(ConfigError, match="transport"):
        load_mission(HOVER, [MC % ("vicon", ", transport: udp")])


def test_factory_shows_backend_options_and_convention(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lmc, "available", lambda: True)
    src = make_mocap_source(
        load_mission(HOVER, [MC % ("optitrack", ", server_port: 1510")]), WallClock()
    )
    assert src.system == "motioncapture"
    assert "backend optitrack (hostname=10.0.0.7, port_command=1510)" in src.describe[0]
    assert "y-up" in src.describe[1]
    assert src.receiver.adapter.startswith("libmotioncapture optitrack")
    v = make_mocap_source(load_mission(HOVER, [MC % ("vicon", ", axes: [y, -x, z]")]), WallClock())
    assert "hostname=10.0.0.7" in v.describe[0]
    assert "(y, -x, z) x 1" in v.describe[1]  # metres: the library converts Vicon's mm


def test_missing_extra_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lmc, "available", lambda: False)
    with pytest.raises(
        MocapConfigError, match=r"not installed \(pip install 'flightapp\[motioncapture\]'\)"
    ):
        make_mocap_source(load_mission(HOVER, [MC % ("vicon", "")]), WallClock())


@needs_motioncapture
@pytest.mark.timeout(60)
def test_worker_dies_with_its_parent_even_when_the_parent_is_killed() -> None:
    import os
    import signal
    import subprocess
    import time

    # a parent that starts the worker (mock backend: it would stream forever), prints its pid, waits
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import subprocess, sys, time\n"
            "w = subprocess.Popen([sys.executable, '-m', 'flightapp.mocap.libmotioncapture_worker',"
            " 'mock', '{\"rate\": \"100\"}'], stdout=subprocess.DEVNULL)\n"
            "print(w.pid, flush=True)\n"
            "time.sleep(60)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert parent.stdout is not None
        pid = int(parent.stdout.readline())
        time.sleep(1.0)  # the worker is up and streaming
        os.kill(pid, 0)  # alive
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, os.WNOHANG)
            time.sleep(0.05)
        else:
            os.kill(pid, signal.SIGKILL)
            pytest.fail("the worker outlived its killed parent")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if parent.stdout is not None:
            parent.stdout.close()
