"""The MCAP flight log: typed records per channel, a JSON Schema per channel that every message
meets, crash tolerance, and the version-1 logs of earlier flightapp releases."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from pymavlink.dialects.v20 import common as mavlink2

from flightapp.flight.profile import Phase
from flightapp.links.base import AutopilotStatus
from flightapp.log.flightlog import (
    FlightLogWriter,
    LogFormatError,
    LogVersionError,
    TlogWriter,
    read_channel,
    read_log,
    to_jsonable,
)
from flightapp.log.records import (
    CHANNELS,
    CONTROL,
    SCHEMA_VERSION,
    EventRecord,
    FlightRecord,
    GateCounts,
    GateRecord,
    MonitorRecord,
    SummaryRecord,
    json_schema,
    monitor_record,
)
from flightapp.runtime.events import EventKind
from tests.log.test_control_record import cycles

V1_LOG = Path(__file__).parent / "data" / "v1-hover.mcap"  # a SITL hover by the v1 writer, thinned
# the records below (FLIGHT, 20 /control of cycles(20), EVENT, GATE, SUMMARY) by the v2 writer
V2_LOG = Path(__file__).parent / "data" / "v2-records.mcap"

FLIGHT = FlightRecord(
    mission="test",
    vehicle_ids=("astec", "tarot"),
    backends=("pymavlink", "mavsdk"),
    flavours=("px4", "ardupilot"),
    tension_limits_n=(2.0, 18.0),
    bar_mass_config_kg=1.48,
    m_hat_kg=1.5,
    cable_lengths_m=(1.45, 1.2),
)
EVENT = EventRecord(t=0.5, kind=EventKind.PHASE, text="hold")
GATE = GateRecord.of_counts(
    {"bar": {"reacquired": 0}, "astec": {"frozen": 3, "reacquired": 1}, "tarot": {"reacquired": 0}}
)
SUMMARY = SummaryRecord(
    completed=False,
    aborted=True,
    abort_reason="mocap lost",
    duration_s=12.5,
    bar_pos_err_rms_m=math.nan,  # not finite: null in the log, None decoded
    bar_pos_err_final_m=0.01,
    bar_yaw_err_final_deg=None,
    tension_min_N={"astec": 7.0, "tarot": None},
    tension_max_N={"astec": 7.5, "tarot": None},
    events=(EVENT,),
    log="f.mcap",
)


def _monitor() -> MonitorRecord:
    args = cycles(1)[0]
    landing = AutopilotStatus(armed=True, mode_name="LAND", landed_state=4, position_ned=None)
    down = AutopilotStatus(armed=False, mode_name="AUTO_LAND", landed_state=1)
    return monitor_record(args[0], "aborting in flight", args[2], args[3], (landing, down))


def _link() -> Any:
    """A /link record: one measured link with a capacity, one MAVSDK link (its nulls)."""
    from flightapp.links.base import LinkTraffic
    from flightapp.runtime.linkstats import LinkMeter

    serial = LinkTraffic("astec", "serial:///dev/ttyUSB0:57600", 400, 0, 2, 100, 5100, 3400, 1,
                         160, 1, 0)  # fmt: skip
    mavsdk = LinkTraffic("tarot", "udp://:14541", 380, 0, None, 100, None, None, None, None,
                         None, None)  # fmt: skip
    return LinkMeter([]).sample(1.0, (serial, mavsdk))


def _write_flight(path: Path) -> list[Any]:
    w = FlightLogWriter(path, metadata={"mission": "test"})
    w.write("/flight", 0.0, FLIGHT)
    controls = [FlightLogWriter.encode(cycle_record) for cycle_record in _control_records(100)]
    for k, data in enumerate(controls):
        w.write("/control", k * 0.01, data)
    w.write("/event", 0.5, EVENT)
    w.write("/monitor", 0.9, FlightLogWriter.encode(_monitor()))
    w.write("/link", 1.0, _link())
    w.write("/mocap/gate", 1.0, GATE)
    w.write("/summary", 1.0, SUMMARY)
    w.close()
    return controls


def _control_records(n: int) -> list[Any]:
    from flightapp.log.records import control_record as _control_record

    return [_control_record(*args) for args in cycles(n)]


def test_every_channel_round_trips_to_its_typed_record(tmp_path: Path) -> None:
    _write_flight(tmp_path / "f.mcap")
    recs = list(read_log(tmp_path / "f.mcap"))
    assert [r.topic for r in recs[:2]] == ["/flight", "/control"]
    assert recs[0].data == FLIGHT
    ctrl = list(read_channel(tmp_path / "f.mcap", CONTROL))
    assert [c for _, c in ctrl] == _control_records(100)
    assert abs(ctrl[42][0] - 0.42) < 1e-9
    by_topic = {r.topic: r.data for r in recs}
    assert by_topic["/event"] == EVENT
    assert by_topic["/mocap/gate"] == GATE
    mon = by_topic["/monitor"]
    assert mon == _monitor()
    assert isinstance(mon, MonitorRecord)
    assert mon.autopilots[0].armed
    assert mon.autopilots[0].p_ned is None
    assert mon.autopilots[1].mode == "AUTO_LAND"
    assert mon.mocap[0] == pytest.approx(cycles(1)[0][2].bar.position.tolist())
    assert GATE.bodies[1] == GateCounts(body="astec", frozen=3, reacquired=1)
    assert by_topic["/link"] == _link()
    s = by_topic["/summary"]
    assert isinstance(s, SummaryRecord)
    assert s.bar_pos_err_rms_m is None  # NaN when written
    assert s == SummaryRecord(**{**_fields(SUMMARY), "bar_pos_err_rms_m": None})
    assert [r.topic for r in read_log(tmp_path / "f.mcap", topics={"/event"})] == ["/event"]


def _fields(rec: Any) -> dict[str, Any]:
    return {f: getattr(rec, f) for f in rec.__struct_fields__}


def test_each_channel_declares_its_json_schema_and_every_message_meets_it(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    _write_flight(path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        seen = set()
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            assert schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            spec = CHANNELS[channel.topic]
            assert schema.name == f"flightapp.{spec.type.__name__}"
            doc = json.loads(schema.data)
            assert doc == json_schema(spec)
            assert doc["type"] == "object"
            assert doc["properties"]
            assert "$ref" not in schema.data.decode()  # self-contained (Foxglove, PlotJuggler)
            jsonschema.Draft202012Validator(doc).validate(json.loads(message.data))
            seen.add(channel.topic)
    assert seen == set(CHANNELS)
    assert header.library == f"flightapp-log/{SCHEMA_VERSION}"


def test_the_control_schema_names_every_field() -> None:
    props = json_schema(CONTROL)["properties"]
    assert set(props) >= {"t", "phase", "bar", "vehicles", "setpoints", "u", "xi", "tensions"}
    bar = props["bar"]["properties"]
    assert bar["p"]["prefixItems"][2]["anyOf"] == [{"type": "number"}, {"type": "null"}]
    assert set(props["phase"]["enum"]) == {p.value for p in Phase}
    with pytest.raises(jsonschema.ValidationError):  # the schema does check
        jsonschema.validate({"t": 1.0, "phase": "flying"}, json_schema(CONTROL))


def test_the_writer_refuses_unknown_channels_and_wrong_types(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "f.mcap")
    with pytest.raises(ValueError, match="'/mocap' is not a flight-log channel"):
        w.write("/mocap", 0.0, EVENT)
    with pytest.raises(TypeError, match="/control takes a ControlRecord, not a EventRecord"):
        w.write("/control", 0.0, EVENT)
    w.close()


def test_a_crashed_writer_loses_less_than_the_flush_interval(tmp_path: Path) -> None:
    """A writer process killed mid-flight (os._exit: no close, no finalizer): everything up to the last
    periodic flush is readable."""
    path = tmp_path / "crash.mcap"
    code = (
        "import os, sys\n"
        "from flightapp.log.flightlog import FlightLogWriter\n"
        "from flightapp.log.records import EventRecord\n"
        "from flightapp.runtime.events import EventKind\n"
        f"w = FlightLogWriter(__import__('pathlib').Path({str(path)!r}), flush_interval=0.5)\n"
        "for k in range(1000):\n"
        "    w.write('/event', k * 0.01, EventRecord(t=k * 0.01, kind=EventKind.INFO, text=str(k)))\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    recs = [r.data for r in read_log(path)]
    assert len(recs) >= 1000 - 51  # at most 0.5 s of 100 Hz messages missing
    assert len(recs) < 1000  # the tail really was lost: the test exercises a crash
    assert [int(r.text) for r in recs if isinstance(r, EventRecord)] == list(range(len(recs)))


def test_a_v1_log_of_the_previous_release_reads() -> None:
    """v1: one open schema for every channel, /mocap/gate as {body: {reason: n}}."""
    with open(V1_LOG, "rb") as fh:
        assert make_reader(fh).get_header().library == "flightapp-log/1"
    recs = list(read_log(V1_LOG))
    topics = [r.topic for r in recs]
    assert topics[0] == "/flight"
    assert topics.count("/control") == 55
    ctrl = [c for _, c in read_channel(V1_LOG, CONTROL)]
    assert len(ctrl) == 55
    assert ctrl[0].ref is None
    assert ctrl[0].u is None
    plan = [c for c in ctrl if c.phase.value == "plan"]
    assert plan
    assert all(c.tensions is not None and c.err is not None for c in plan)
    gate = next(r.data for r in recs if r.topic == "/mocap/gate")
    assert isinstance(gate, GateRecord)
    assert [b.body for b in gate.bodies] == ["bar", "astec", "tarot"]
    summary = recs[-1].data
    assert isinstance(summary, SummaryRecord)
    assert summary.completed


def _mcap_with_library(path: Path, library: str, data: bytes = b"{}") -> None:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library=library)
        sid = w.register_schema("flightapp.Record", "jsonschema", b'{"type":"object"}')
        ch = w.register_channel("/event", "json", sid)
        w.add_message(ch, log_time=0, data=data, publish_time=0)
        w.finish()  # type: ignore[no-untyped-call]


def test_a_v2_log_of_the_previous_release_reads() -> None:
    recs = list(read_log(V2_LOG))
    with open(V2_LOG, "rb") as fh:
        assert make_reader(fh).get_header().library == "flightapp-log/2"
    by_topic = {r.topic: r.data for r in recs}
    assert by_topic["/flight"] == FLIGHT
    assert by_topic["/event"] == EVENT
    assert by_topic["/mocap/gate"] == GATE
    s = by_topic["/summary"]
    assert isinstance(s, SummaryRecord)
    assert s.end is None
    assert s == SummaryRecord(**{**_fields(SUMMARY), "bar_pos_err_rms_m": None})
    assert [c for _, c in read_channel(V2_LOG, CONTROL)] == _control_records(20)
    assert "/monitor" not in by_topic


def test_other_versions_and_other_files_are_refused_by_name(tmp_path: Path) -> None:
    newer = tmp_path / "newer.mcap"
    _mcap_with_library(newer, "flightapp-log/9")
    with pytest.raises(LogVersionError, match=rf"{newer}: flight-log schema version 9; .* 1, 2"):
        list(read_log(newer))
    other = tmp_path / "other.mcap"
    _mcap_with_library(other, "ros2bag")
    with pytest.raises(LogFormatError, match=rf"{other}: not a flightapp flight log"):
        list(read_log(other))
    for k, content in enumerate((b"not an mcap file", b"x", b"")):
        junk = tmp_path / f"junk{k}.mcap"
        junk.write_bytes(content)
        with pytest.raises(LogFormatError, match=rf"{junk}: not an MCAP file"):
            list(read_log(junk))
    bad = tmp_path / "bad.mcap"
    _mcap_with_library(bad, "flightapp-log/1", b'{"t": 0.0, "kind": "phase", "text": 3}')
    with pytest.raises(LogFormatError, match=r"/event record at t=0.000 s \(schema v1\).*\$\.text"):
        list(read_log(bad))


def test_a_log_cut_anywhere_reads_up_to_the_cut(tmp_path: Path) -> None:
    """A crashed writer's file ends anywhere, even inside a record: what is complete is read."""
    whole = tmp_path / "f.mcap"
    _write_flight(whole)
    data = whole.read_bytes()
    n_whole = len(list(read_log(whole)))
    counts = []
    header_end = 8 + 1 + 8 + 4 + 4 + len(f"flightapp-log/{SCHEMA_VERSION}")  # magic, header record
    for cut in range(header_end, len(data), max(1, len(data) // 97)):
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        counts.append(len(list(read_log(part))))
    assert counts == sorted(counts)  # more file, never fewer records
    assert 0 < counts[-1] <= n_whole


def test_to_jsonable_handles_nested_numpy() -> None:
    import numpy as np

    assert to_jsonable({"a": (np.float64(1.5), np.array([[1, 2]]))}) == {"a": [1.5, [[1, 2]]]}


def test_tlog_is_readable_by_pymavlink(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "link.tlog"
    tl = TlogWriter(path)
    for k in range(5):
        msg = mavlink2.MAVLink_heartbeat_message(2, 12, 0, k, 4, 3)
        tl.write(1_700_000_000.0 + k, msg.pack(mav))
    tl.close()
    log = mavutil.mavlink_connection(str(path))
    got = []
    try:
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            got.append((m.custom_mode, round(m._timestamp)))
    finally:
        log.close()
    assert got == [(k, 1_700_000_000 + k) for k in range(5)]


def test_the_summary_record_keeps_the_mocap_summary() -> None:
    """The log's /summary says which mocap system and adapter received the frames, as the
    --summary file does (and a summary without one decodes with mocap None)."""
    from flightapp.log.records import SUMMARY, encode_record, summary_record
    from flightapp.mocap.receiver import MocapSummary
    from flightapp.runtime.events import FlightSummary

    mocap = MocapSummary(
        "qualisys", "flightapp QtmClient", 4102, 3, 1, 0, {"short": 2}, {"bar": 1}, {"tarot": 10}, 0
    )
    base = FlightSummary(
        True, False, None, 59.0, 0.05, 0.001, 0.1, {"a": 1.0}, {"a": 9.0}, (), None, mocap=mocap
    )
    rec = SUMMARY.decoder().decode(encode_record(summary_record(base)))
    assert rec.mocap is not None
    assert (rec.mocap.system, rec.mocap.adapter) == ("qualisys", "flightapp QtmClient")
    assert rec.mocap.dropouts == {"tarot": 10}
    assert rec.mocap.rejected == {"short": 2}
    bare = replace(base, mocap=None)
    assert SUMMARY.decoder().decode(encode_record(summary_record(bare))).mocap is None
