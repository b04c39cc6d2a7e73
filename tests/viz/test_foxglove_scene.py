"""The scene of one /control record, without a flight: tension colours, poses, missing values, the
fence, and the view's rate and failure handling."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from flightapp.flight.profile import Phase
from flightapp.log.records import (
    AutopilotState,
    BarState,
    ControlRecord,
    EventRecord,
    MonitorRecord,
    ReferenceState,
    SetpointState,
    VehicleState,
    encode_record,
)
from flightapp.runtime.events import EventKind
from flightapp.viz.foxglove_log import ChannelSpec, FoxgloveView
from flightapp.viz.foxglove_scene import (
    TENSION_COLORS,
    SceneGeometry,
    Tension,
    control_messages,
    event_message,
    tension_state,
)
from tests.viz.protobuf import decode

GEOMETRY = SceneGeometry(
    vehicle_ids=("a", "b"),
    bar_length_m=1.2,
    attach_m=(-0.5, 0.5),
    tension_limits_n=(2.0, 40.0),
    geofence=((-3.0, -2.0, 0.0), (3.0, 2.0, 4.0)),
)
_SP = SetpointState(
    q=(1.0, 0.0, 0.0, 0.0),
    thrust=0.5,
    thrust_n=10.0,
    tilt=0.0,
    tilt_limited=False,
    thrust_saturated=False,
)


def record(
    tensions: tuple[float | None, float | None] | None = (10.0, 10.0),
    bar_p: tuple[float | None, float | None, float | None] = (0.1, 0.2, 1.0),
    yaw: float = 0.6,
) -> ControlRecord:
    n = (math.cos(yaw), math.sin(yaw), 0.0)
    return ControlRecord(
        t=100.0,
        phase=Phase.PLAN,
        frame=7,
        latency_s=1e-3,
        bar=BarState(p=bar_p, v=(0.0, 0.0, 0.0), n=n, w=(0.0, 0.0, 0.0)),
        vehicles=(
            VehicleState(p=(-0.4, 0.0, 2.4), v=(0.0, 0.0, 0.0), r=(0.0, 0.0, 1.0)),
            VehicleState(p=(0.6, 0.4, 2.4), v=(0.0, 0.0, 0.0), r=(0.1, 0.0, 0.995)),
        ),
        setpoints=(_SP, _SP),
        ref=ReferenceState(p=(0.0, 0.0, 1.0), yaw=0.0, load=1.0),
        tensions=tensions,
    )


def decoded(rec: ControlRecord | MonitorRecord) -> dict[str, dict[str, Any]]:
    out = {}
    for topic, msg in control_messages(GEOMETRY, 1.25, rec):
        s = type(msg).get_schema()
        out[topic] = decode(s.name, bytes(s.data), msg.encode())
    return out


def entities(rec: ControlRecord | MonitorRecord) -> dict[str, dict[str, Any]]:
    return {e["id"]: e for e in decoded(rec)["/scene"]["entities"]}


@pytest.mark.parametrize(
    ("tension", "state"),
    [(1.9, Tension.SLACK), (2.0, Tension.NOMINAL), (40.0, Tension.NOMINAL), (40.1, Tension.OVER),
     (None, Tension.UNKNOWN), (math.nan, Tension.UNKNOWN)],
)  # fmt: skip
def test_tension_states_against_the_supervisors_limits(
    tension: float | None, state: Tension
) -> None:
    assert tension_state(tension, (2.0, 40.0)) is state


def test_slack_nominal_and_over_limit_cables_look_different() -> None:
    ents = entities(record(tensions=(0.5, 55.0)))
    slack, over = (ents[f"cable/{v}"]["lines"][0]["color"] for v in ("a", "b"))
    assert tuple(slack.values()) != tuple(over.values())
    assert [slack[k] for k in "rgba"] == pytest.approx(TENSION_COLORS[Tension.SLACK])
    assert [over[k] for k in "rgba"] == pytest.approx(TENSION_COLORS[Tension.OVER])
    assert ents["cable/a"]["texts"][0]["text"] == "a: slack 0.5 N"
    assert len({tuple(c) for c in TENSION_COLORS.values()}) == len(Tension)
    ground = entities(record(tensions=None))  # on the ground: no law, no tension estimate
    assert ground["cable/a"]["texts"][0]["text"] == "a: unknown"


def test_poses_and_cables() -> None:
    rec = record()
    ents = entities(rec)
    bar = ents["bar"]["cubes"][0]
    q = bar["pose"]["orientation"]
    yaw = 2 * math.atan2(q["z"], q["w"])  # a rotation about z only: the bar is level
    assert yaw == pytest.approx(0.6)
    assert bar["size"]["x"] == pytest.approx(1.2)
    end = ents["cable/b"]["lines"][0]["points"][1]
    expect = np.array([0.1, 0.2, 1.0]) + 0.5 * np.array([math.cos(0.6), math.sin(0.6), 0.0])
    assert [end[k] for k in "xyz"] == pytest.approx(expect.tolist())
    tfs = {t["child_frame_id"]: t for t in decoded(rec)["/tf"]["transforms"]}
    assert set(tfs) == {"bar", "bar_reference", "vehicle_a", "vehicle_b"}
    # vehicle b's frame: its z axis is the measured thrust direction r
    qv = tfs["vehicle_b"]["rotation"]
    x, y, z, w = (qv.get(k, 0.0) for k in "xyzw")
    z_axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert z_axis == pytest.approx(np.array([0.1, 0.0, 0.995]) / math.hypot(0.1, 0.995))


def test_after_the_control_stopped_the_scene_follows_the_bar_without_reference_or_tensions() -> None:
    """A /monitor record (after an abort or the hand-over): bar and vehicles where mocap saw them,
    no reference ghost, cables grey (no tension estimate)."""
    c = record()
    ap = AutopilotState(armed=True, mode="LAND", landed_state=4)
    rec = MonitorRecord(
        t=101.0, state="aborting", frame=8, valid=True, mocap=(c.bar.p, c.vehicles[0].p, c.vehicles[1].p),
        bar=c.bar, vehicles=c.vehicles, autopilots=(ap, ap),
    )  # fmt: skip
    ents = entities(rec)
    assert "bar_reference" not in ents
    assert {"bar", "vehicle/a", "vehicle/b", "cable/a", "cable/b"} <= set(ents)
    assert ents["cable/a"]["texts"][0]["text"] == "a: unknown"
    assert ents["bar"]["cubes"][0]["pose"] == entities(c)["bar"]["cubes"][0]["pose"]
    tfs = {t["child_frame_id"] for t in decoded(rec)["/tf"]["transforms"]}
    assert tfs == {"bar", "vehicle_a", "vehicle_b"}


def test_a_non_finite_bar_is_left_out_not_drawn_at_the_origin() -> None:
    rec = record(bar_p=(None, 0.0, 1.0))
    ents = entities(rec)
    assert "bar" not in ents
    assert "cable/a" not in ents  # no attachment point without the bar
    assert "vehicle/a" in ents
    assert "bar" not in {t["child_frame_id"] for t in decoded(rec)["/tf"]["transforms"]}
    assert "/pose/bar" not in decoded(rec)


def test_geofence_is_the_boxs_twelve_edges() -> None:
    line = entities(record())["geofence"]["lines"][0]
    pts = np.array([[p[k] for k in "xyz"] for p in line["points"]])
    idx = np.array(line["indices"]).reshape(-1, 2)
    assert idx.shape == (12, 2)
    lengths = sorted(np.linalg.norm(pts[a] - pts[b]) for a, b in idx)
    assert lengths == pytest.approx([4.0] * 4 + [4.0] * 4 + [6.0] * 4)  # y, z: 4 m; x: 6 m


def test_event_as_log() -> None:
    _, msg = event_message(3.5, EventRecord(t=3.5, kind=EventKind.FAULT, text="mocap lost"))
    s = type(msg).get_schema()
    d = decode(s.name, bytes(s.data), msg.encode())
    assert (d["name"], d["message"], d["level"]) == ("fault", "mocap lost", "WARNING")


class Collect:
    def __init__(self) -> None:
        self.got: list[tuple[str, int]] = []

    def advertise(self, specs: Sequence[ChannelSpec]) -> None:
        pass

    def publish(self, spec: ChannelSpec, data: bytes, t_ns: int) -> None:
        self.got.append((spec.topic, t_ns))


def test_view_decimates_to_its_rate_and_forwards_every_log_record() -> None:
    sink = Collect()
    view = FoxgloveView(GEOMETRY, [sink], rate_hz=20.0)
    data = encode_record(record())
    for k in range(100):  # 1 s at 100 Hz, as bytes (how the runtime hands /control records over)
        view("/control", k * 0.01, data)
    scenes = [t for topic, t in sink.got if topic == "/scene"]
    assert len(scenes) == 20
    assert np.diff(scenes).tolist() == [50_000_000] * 19
    assert sum(1 for topic, _ in sink.got if topic == "/control") == 100


def test_a_failing_view_stops_itself_and_never_raises_into_the_log(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sink = Collect()
    view = FoxgloveView(GEOMETRY, [sink])
    view("/control", 0.0, b'{"not": "a control record"}')
    assert view.failed is not None
    assert "foxglove channels stopped" in caplog.text
    n = len(sink.got)
    view("/control", 1.0, encode_record(record()))  # stopped: nothing more
    assert len(sink.got) == n
