"""A SITL flight's log in Foxglove's terms: every message of every channel decodes with the schema
the file declares, and the scene and transforms are where the flight's records and the world say."""

from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from flightapp.flight.profile import Phase
from flightapp.log.flightlog import read_channel, read_log
from flightapp.log.records import CONTROL, MONITOR, ControlRecord, MonitorRecord
from flightapp.runtime.events import FlightSummary
from flightapp.viz.foxglove_scene import SceneGeometry
from tests.viz.conftest import short_hover
from tests.viz.protobuf import decode

pytestmark = pytest.mark.sitl

FOXGLOVE_TOPICS = {
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/pose/bar": "foxglove.PoseInFrame",
    "/pose/bar_reference": "foxglove.PoseInFrame",
    "/log": "foxglove.Log",
}


def _messages(path: Path) -> list[tuple[str, str, str, int, dict[str, Any]]]:
    """(topic, schema name, schema encoding, log time ns, decoded) of every message, each decoded
    with nothing but what its channel declares."""
    out = []
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with open(path, "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            assert schema is not None, f"{channel.topic}: no schema"
            if schema.encoding == "protobuf":
                assert channel.message_encoding == "protobuf"
                body = decode(schema.name, schema.data, msg.data)
            else:
                assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
                v = validators.get(schema.id)
                if v is None:
                    doc = json.loads(schema.data)
                    assert doc != {"type": "object"}, f"{channel.topic}: an open schema"
                    v = validators[schema.id] = jsonschema.Draft202012Validator(doc)
                body = json.loads(msg.data)
                v.validate(body)
            out.append((channel.topic, schema.name, schema.encoding, msg.log_time, body))
    return out


@pytest.fixture(scope="module")
def decoded(hover_flight: FlightSummary) -> list[tuple[str, str, str, int, dict[str, Any]]]:
    assert hover_flight.log is not None
    return _messages(Path(hover_flight.log))


def _vec(d: dict[str, float]) -> np.ndarray:
    return np.array([d.get("x", 0.0), d.get("y", 0.0), d.get("z", 0.0)])


def _a(v: tuple[float | None, ...]) -> np.ndarray:
    return np.array(v, dtype=float)  # (None: NaN, which no comparison passes)


def _rot_x(q: dict[str, float]) -> np.ndarray:
    """The x axis of the rotation q (Foxglove's x, y, z, w)."""
    x, y, z, w = (q.get(k, 0.0) for k in "xyzw")
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def test_every_channel_declares_a_schema_every_message_decodes(decoded: list[Any]) -> None:
    by_topic: dict[str, set[str]] = defaultdict(set)
    for topic, name, enc, _, _ in decoded:
        by_topic[topic].add(f"{enc}:{name}")
    vids = short_hover().vehicle_ids
    expected = {t: {f"protobuf:{n}"} for t, n in FOXGLOVE_TOPICS.items()}
    expected |= {f"/pose/{v}": {"protobuf:foxglove.PoseInFrame"} for v in vids}
    for t, names in expected.items():
        assert by_topic.get(t) == names, t
    # the log's own channels, each under its record's JSON Schema
    for t in ("/control", "/event", "/flight", "/mocap/gate", "/summary"):
        (declared,) = by_topic[t]
        assert declared.startswith("jsonschema:flightapp."), t


def ents_of(scene: Any) -> dict[str, Any]:
    return {e["id"]: e for e in scene["entities"]}


def test_scene_and_transforms_are_where_the_records_and_the_world_say(
    decoded: list[Any], hover_flight: FlightSummary
) -> None:
    mission = short_hover()
    params = mission.system_params()
    length = mission.config.bar.length
    assert hover_flight.log is not None
    # a scene is drawn from the /control record of its log time, or, after the hand-over to the
    # autopilots' LAND, from the /monitor record
    records: dict[int, ControlRecord | MonitorRecord] = {
        round(t * 1e9): r for t, r in read_channel(Path(hover_flight.log), CONTROL)
    }
    records.update(
        {round(t * 1e9): r for t, r in read_channel(Path(hover_flight.log), MONITOR)}
    )
    vids = mission.vehicle_ids
    scenes = [(t, b) for tp, _, _, t, b in decoded if tp == "/scene"]
    tfs = {t: b for tp, _, _, t, b in decoded if tp == "/tf"}
    assert len(scenes) > 100
    taut_lengths: list[list[float]] = [[], []]
    after_control = 0
    for t_ns, scene in scenes:
        rec = records[t_ns]
        if isinstance(rec, MonitorRecord):
            after_control += 1
            assert "bar_reference" not in ents_of(scene)  # no reference once our control stopped
        ents = {e["id"]: e for e in scene["entities"]}
        bar = ents["bar"]["cubes"][0]
        np.testing.assert_allclose(_vec(bar["pose"]["position"]), _a(rec.bar.p), atol=1e-9)
        np.testing.assert_allclose(_rot_x(bar["pose"]["orientation"]), _a(rec.bar.n), atol=1e-6)
        assert bar["size"]["x"] == pytest.approx(length)
        tf = {x["child_frame_id"]: x for x in tfs[t_ns]["transforms"]}
        assert all(x["parent_frame_id"] == "world" for x in tf.values())
        np.testing.assert_allclose(_vec(tf["bar"]["translation"]), _a(rec.bar.p), atol=1e-9)
        if isinstance(rec, ControlRecord) and rec.ref is not None:
            ghost = ents["bar_reference"]["cubes"][0]
            np.testing.assert_allclose(_vec(ghost["pose"]["position"]), _a(rec.ref.p), atol=1e-9)
            assert ghost["color"]["a"] < 0.5  # a ghost
            np.testing.assert_allclose(
                _vec(tf["bar_reference"]["translation"]), _a(rec.ref.p), atol=1e-9
            )
        for i, vid in enumerate(vids):
            body = ents[f"vehicle/{vid}"]["spheres"][0]
            np.testing.assert_allclose(
                _vec(body["pose"]["position"]), _a(rec.vehicles[i].p), atol=1e-9
            )
            np.testing.assert_allclose(
                _vec(tf[f"vehicle_{vid}"]["translation"]), _a(rec.vehicles[i].p), atol=1e-9
            )
            assert vid in ents[f"vehicle/{vid}"]["texts"][0]["text"]
            a, b = (_vec(p) for p in ents[f"cable/{vid}"]["lines"][0]["points"])
            np.testing.assert_allclose(a, _a(rec.vehicles[i].p), atol=1e-9)
            d = params.vehicles[i].d
            np.testing.assert_allclose(b, _a(rec.bar.p) + d * _a(rec.bar.n), atol=1e-9)
            if isinstance(rec, ControlRecord) and rec.phase is Phase.PLAN:
                taut_lengths[i].append(float(np.linalg.norm(a - b)))
                assert ents[f"cable/{vid}"]["texts"][0]["text"].startswith(f"{vid}: nominal")
    assert after_control > 0  # the landing under the autopilots is in the scene too
    # the world's ground truth: carried, each cable is taut at its configured length
    for i in range(2):
        assert taut_lengths[i], "no scene in the plan"
        assert np.median(taut_lengths[i]) == pytest.approx(
            params.vehicles[i].cable_length, abs=0.02
        )
    # ... and at the end the world has the bar on the ground (z = 0 ENU)
    assert hover_flight.sim is not None
    assert hover_flight.sim.bar_on_ground
    last_bar = [b for tp, _, _, _, b in decoded if tp == "/pose/bar"][-1]
    assert last_bar["pose"]["position"]["z"] == pytest.approx(0.0, abs=0.05)


def test_scene_rate_and_times_are_the_flights_clock(
    decoded: list[Any], hover_flight: FlightSummary
) -> None:
    assert hover_flight.log is not None
    scene_t = np.array([t for tp, _, _, t, _ in decoded if tp == "/scene"]) / 1e9
    dt = np.diff(scene_t)
    assert np.median(dt) == pytest.approx(1 / 20, abs=2e-3)  # the default 20 Hz of log time
    assert dt.min() >= 1 / 20 - 0.011  # never faster than the rate (up to a 100 Hz cycle's slot)
    # log time is the flight's clock: each /control record's own time t minus its log time is the
    # flight's start, the same for every record; entity stamps are the log time
    offsets = [r.t - t for t, r in read_channel(Path(hover_flight.log), CONTROL)]
    assert max(offsets) - min(offsets) < 1e-6
    assert scene_t[-1] <= hover_flight.duration_s + 1e-6
    for tp, _, _, t, body in decoded:
        if tp == "/pose/bar":
            stamp = body["timestamp"]  # proto3 JSON: RFC 3339, UTC
            assert stamp.endswith("Z")
            assert int(np.datetime64(stamp.rstrip("Z"), "ns").astype(np.int64)) == t


def test_events_are_foxglove_logs(decoded: list[Any]) -> None:
    events = [b for tp, _, _, _, b in decoded if tp == "/event"]
    logs = [b for tp, _, _, _, b in decoded if tp == "/log"]
    assert len(logs) == len(events) > 0
    assert [(lg["name"], lg["message"]) for lg in logs] == [(e["kind"], e["text"]) for e in events]


def test_existing_consumers_read_the_new_log(hover_flight: FlightSummary, tmp_path: Path) -> None:
    from flightapp.field.calibrate import calibrate
    from flightapp.report.markdown import write_report
    from flightapp.report.plot import plot_flight
    from flightapp.tui.replay import ReplayLog

    assert hover_flight.log is not None
    log = Path(hover_flight.log)
    topics = {r.topic for r in read_log(log)}
    assert topics == {"/flight", "/control", "/monitor", "/event", "/mocap/gate", "/summary", "/link"}  # theirs only
    write_report(log, tmp_path / "r.md")
    assert "hover" in (tmp_path / "r.md").read_text()
    plot_flight(log, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 0
    rl = ReplayLog(log)
    assert rl.t_end > rl.t_start
    assert rl.snapshot_at(rl.t_end).phase is not None
    m = short_hover()
    tms = m.thrust_models()
    results = calibrate(m.system_params(), m.vehicle_ids, log, (tms[0].curve, tms[1].curve))
    assert len(results) == 2


def test_scene_geometry_is_in_the_metadata(hover_flight: FlightSummary) -> None:
    assert hover_flight.log is not None
    with open(hover_flight.log, "rb") as fh:
        md = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    g = SceneGeometry.from_metadata(md[SceneGeometry.METADATA_NAME])
    m = short_hover()
    assert g.vehicle_ids == m.vehicle_ids
    assert g.bar_length_m == m.config.bar.length
    assert all(math.isfinite(x) for x in g.tension_limits_n)


def test_replay_serves_what_the_log_has_at_the_flights_pace(hover_flight: FlightSummary) -> None:
    from flightapp.viz.foxglove_live import FoxgloveAddress, LiveServer, replay_log
    from tests.viz.wsclient import FoxgloveClient

    assert hover_flight.log is not None
    log = Path(hover_flight.log)
    with open(log, "rb") as fh:
        logged = [m.log_time for _, _, m in make_reader(fh).iter_messages(topics=["/scene"])]
    server = LiveServer(FoxgloveAddress("127.0.0.1", 0))
    client = FoxgloveClient(server.port, {"/flight", "/scene"})
    speed = 20.0
    try:
        client.start()
        t0 = time.monotonic()
        n = replay_log(log, server, speed=speed, wait_for_client=10.0)
        wall = time.monotonic() - t0
        time.sleep(0.5)
    finally:
        client.stop()
        server.close()
    assert client.error is None, client.error
    assert n == sum(1 for _ in read_log(log))
    served = [r.log_time_ns for r in client.received if r.topic == "/scene"]
    assert served == logged  # the same view, the same records: the same scenes
    span = (logged[-1] - logged[0]) / 1e9
    assert wall >= span / speed  # never faster than the asked pace


def test_replay_refuses_a_log_without_scene_geometry() -> None:
    from flightapp.viz.foxglove_live import FoxgloveAddress, FoxgloveError, LiveServer, replay_log

    v1 = Path(__file__).parents[1] / "log" / "data" / "v1-hover.mcap"
    server = LiveServer(FoxgloveAddress("127.0.0.1", 0))
    try:
        with pytest.raises(
            FoxgloveError, match=r"v1-hover.mcap: no scene geometry .* written before"
        ):
            replay_log(v1, server)
    finally:
        server.close()
