"""Replay: a flight log's /control and /event records as FlightSnapshots, played through the
dashboard. One recorded SITL flight (the hover mission, plan shortened, lockstep time) and one small
synthetic log with the operator's commands in it."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightapp.flight.profile import Phase
from flightapp.log.flightlog import FlightLogWriter, read_log
from flightapp.log.records import (
    BarState,
    ControlRecord,
    ErrorState,
    EventRecord,
    ReferenceState,
    SaturationState,
    SetpointState,
    SummaryRecord,
    VehicleState,
)
from flightapp.runtime.events import EventKind
from flightapp.tui.app import DashboardApp
from flightapp.tui.replay import ReplayLog, ReplaySource
from tests.tui.served import screen_text


def _setpoint(thrust: float, thrust_n: float, tilt: float, tilt_limited: bool) -> SetpointState:
    q = (1.0, 0.0, 0.0, 0.0)
    return SetpointState(
        q=q,
        thrust=thrust,
        thrust_n=thrust_n,
        tilt=tilt,
        tilt_limited=tilt_limited,
        thrust_saturated=False,
    )


def _control(t: float, phase: Phase, *, plan_t: float | None = None, sat: bool = False) -> Any:
    """A /control record as the runtime writes it (flightapp.log.records.ControlRecord)."""
    zero = (0.0, 0.0, 0.0)
    no_sat = SaturationState(x=False, y=False, z=False, i=False)
    return ControlRecord(
        t=1000.0 + t,
        phase=phase,
        frame=int(100 * t),
        latency_s=0.002 if t < 5 else 0.004,
        bar=BarState(p=(0.1, 0.0, 1.0), v=zero, n=(1.0, 0.0, 0.0), w=zero),
        vehicles=(
            VehicleState(p=(1.0, 0.0, 2.3), v=zero, r=(0.0, 0.0, 1.0)),
            VehicleState(p=(-1.0, 0.0, 2.3), v=zero, r=(0.0, 0.0, 1.0)),
        ),
        setpoints=(_setpoint(0.5, 29.0, 0.05, sat), _setpoint(0.6, 41.0, 0.02, False)),
        ref=ReferenceState(p=(0.0, 0.0, 1.0), yaw=0.0, load=1.0),
        u=(0.0,) * 6,
        xi=(0.01, -0.02),
        tensions=(7.0, 7.5),
        err=ErrorState(p=(0.1, 0.0, 0.0), yaw=0.0),
        saturation=(no_sat, no_sat),
        plan_t=plan_t,
    )


@pytest.fixture
def synthetic_log(tmp_path: Path) -> Path:
    path = tmp_path / "20260101-120000-synthetic.mcap"
    w = FlightLogWriter(path, metadata={"mission": "synthetic", "sim": "True"})
    events = [
        (0.0, "phase", "connect"),
        (1.0, "info", "preflight passed: waiting for the operator's confirmation"),
        (3.0, "command", "confirm (from ipc operator)"),
        (3.0, "command", "take-off confirmed by the operator"),
        (4.0, "safe", "both vehicles armed"),
        (6.0, "command", "hold (from ipc operator)"),
        (8.0, "command", "resume (from ipc operator)"),
        (10.0, "command", "abort (from ipc operator)"),
        (10.0, "fault", "abort: operator abort (from ipc operator)"),
        (12.0, "safe", "both vehicles disarmed"),
    ]
    controls = [4.0 + 0.5 * k for k in range(13)]  # 4.0 .. 10.0
    recs: list[tuple[float, str, Any]] = [
        (t, "/event", EventRecord(t=t, kind=EventKind(k), text=x)) for t, k, x in events
    ]
    recs += [
        (t, "/control", _control(t, Phase.PLAN, plan_t=t - 4.0, sat=(t == 9.0))) for t in controls
    ]
    for t, topic, payload in sorted(recs, key=lambda r: r[0]):
        w.write(topic, t, payload)
    summary = SummaryRecord(
        completed=False,
        aborted=True,
        abort_reason="operator abort (from ipc operator)",
        duration_s=12.0,
        bar_pos_err_rms_m=None,
        bar_pos_err_final_m=None,
        bar_yaw_err_final_deg=None,
        tension_min_N={"astec": 7.0, "tarot": 7.5},
        tension_max_N={"astec": 7.0, "tarot": 7.5},
        events=(),  # (empty: the /event records stand)
        log=None,
    )
    w.write("/summary", 12.0, summary)
    w.close()
    return path


def test_replay_states_follow_the_recorded_events(synthetic_log: Path) -> None:
    log = ReplayLog(synthetic_log)
    assert log.mission == "synthetic"
    assert log.vehicle_ids == ("astec", "tarot")
    s = log.snapshot_at(2.0)
    assert s.awaiting_confirmation
    assert not s.armed_any
    assert s.bar_position is None  # no control cycle yet
    assert s.phase == "connect"
    s = log.snapshot_at(5.0)
    assert not s.awaiting_confirmation
    assert s.armed_any
    assert (s.safety_state, s.phase, s.plan_t) == ("OK", "plan", 1.0)
    assert s.position_error_m == pytest.approx(0.1)
    assert s.tensions_n == (7.0, 7.5)
    assert s.vehicles[1].xi == pytest.approx(-0.02)
    assert s.vehicles[0].tilt_deg == pytest.approx(math.degrees(0.05))
    assert s.latency_ms_p50 == pytest.approx(2.0)
    assert s.mocap_rate_hz == pytest.approx(100.0)
    assert s.step == ""
    assert s.vehicles[0].heartbeat_age_s is None
    assert math.isnan(s.tension_limits_n[0])
    s = log.snapshot_at(7.0)
    assert (s.safety_state, s.safety_reason, s.holding) == ("HOLD", "operator hold", True)
    s = log.snapshot_at(9.2)
    assert s.safety_state == "WARN"
    assert s.safety_reason == "astec: tilt limited"
    assert s.latency_ms_max == pytest.approx(4.0)
    s = log.snapshot_at(11.0)
    assert (s.safety_state, s.safety_reason) == ("ABORT", "operator abort (from ipc operator)")
    assert s.armed_any
    assert s.events[0] == (10.0, "fault", "abort: operator abort (from ipc operator)")
    assert not s.done
    s = log.snapshot_at(log.t_end)
    assert s.done
    assert not s.armed_any
    assert s.events[0][2] == "both vehicles disarmed"


def test_replay_of_a_recorded_sitl_flight(sitl_log: Path) -> None:
    log = ReplayLog(sitl_log)
    assert log.mission == "hover"
    assert log.vehicle_ids == ("astec", "tarot")
    # the plan's cycles: the converter gives what the log says
    plan = [(t, d) for t, d in zip(log.times, log.control, strict=True) if d.phase is Phase.PLAN]
    assert len(plan) > 100
    t, d = plan[len(plan) // 2]
    s = log.snapshot_at(t)
    assert s.phase == "plan"
    assert s.armed_any
    assert s.safety_state in ("OK", "WARN")
    assert d.err is not None
    assert s.position_error_m == pytest.approx(float(np.linalg.norm(np.asarray(d.err.p, float))))
    assert s.bar_position == pytest.approx(d.bar.p)
    assert s.reference_position == pytest.approx((0.0, 0.0, 1.0), abs=1e-6)
    assert s.tensions_n is not None
    assert all(x > 0 for x in s.tensions_n)
    assert all(v.position is not None and v.position[2] > 1.0 for v in s.vehicles)
    assert s.vehicles[1].thrust == pytest.approx(d.setpoints[1].thrust)
    # from the log's /flight start record: what the gauges and the vehicle panels need
    assert s.bar_mass_config_kg == pytest.approx(1.48)
    lo, hi = s.tension_limits_n
    assert 0 < lo < s.tensions_n[0] < hi
    assert [v.backend for v in s.vehicles] == ["pymavlink", "pymavlink"]
    assert [v.flavour for v in s.vehicles] == ["px4", "ardupilot"]
    # from the newest /link record (1 Hz): the plan streams a setpoint per control cycle
    for v in s.vehicles:
        assert v.link is not None
        assert v.link.measured  # pymavlink counts its bytes
        assert v.link.setpoints_per_s == pytest.approx(100.0, rel=0.05)
        assert v.link.tx_bytes_per_s is not None
        assert v.link.tx_bytes_per_s > 51 * 95
        assert v.link.rx_lost == 0
    assert log.snapshot_at(0.5).vehicles[0].link is None  # before the first record
    # the events as the flight wrote them, newest first
    n_events = sum(1 for r in read_log(sitl_log, {"/event"}) if r.t <= t)
    assert len(s.events) == min(50, n_events)
    assert s.events[0][1] == "phase"
    assert s.events[0][2].startswith("plan:")
    # before take-off: nothing armed; at the end: landed, disarmed, done
    assert not log.snapshot_at(1.0).armed_any
    end = log.snapshot_at(log.t_end)
    assert end.done
    # the log's /summary gives the replayed end the live flight's outcome
    assert (end.outcome, end.end_reason) == ("COMPLETED", "plan flown to its end; both landed")
    assert log.snapshot_at(log.t_end - 1.0).outcome == ""
    assert end.safety_state == "LANDING"
    assert not end.armed_any


def test_replay_plays_through_the_dashboard(sitl_log: Path) -> None:
    async def main() -> None:
        log = ReplayLog(sitl_log)
        src = ReplaySource(log, speed=1.0)
        plan_start = next(
            t for t, d in zip(log.times, log.control, strict=True) if d.phase is Phase.PLAN
        )
        src.t = plan_start
        app = DashboardApp(src)
        async with app.run_test(size=(130, 42)) as pilot:
            await pilot.pause(0.3)
            t0 = src.t
            assert t0 > plan_start  # playing
            await pilot.press("space")
            paused_at = src.t
            await pilot.pause(0.3)
            assert src.paused
            assert src.t == paused_at
            text = screen_text(app.export_screenshot())
            assert "REPLAY" in text
            assert "replay PAUSED x1" in text
            assert "phase plan" in text
            assert "flying the plan" in text  # the event log
            await pilot.press("plus", "plus")
            assert src.speed == 4.0
            await pilot.press("minus")
            assert src.speed == 2.0
            await pilot.press("right")
            assert src.t == pytest.approx(paused_at + 10.0)
            await pilot.press("space")
            await pilot.pause(0.3)
            assert src.t > paused_at + 10.0 + 0.2  # playing again, at 2x
            await pilot.press("a", "h")  # a replay commands nothing
            assert (await src.command("abort"))["accepted"] is False
            await pilot.press("q")  # a replay always quits
            await pilot.pause(0.1)
            assert not app.is_running

    asyncio.run(main())


V1_LOG = Path(__file__).parents[1] / "log" / "data" / "v1-hover.mcap"


def test_replay_of_a_v1_log_from_the_previous_release() -> None:
    log = ReplayLog(V1_LOG)
    assert log.mission == "hover"
    assert log.vehicle_ids == ("astec", "tarot")
    plan = [t for t, d in zip(log.times, log.control, strict=True) if d.phase is Phase.PLAN]
    s = log.snapshot_at(plan[len(plan) // 2])
    assert (s.phase, s.safety_state) == ("plan", "OK")
    assert s.tensions_n is not None
    assert 0 < s.tension_limits_n[0] < s.tensions_n[0]
    assert s.reference_position == pytest.approx((0.0, 0.0, 1.0))
    assert log.snapshot_at(log.t_end).done


def test_replay_refuses_a_log_of_a_newer_schema_by_name(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from flightapp.cli import EXIT_INVALID, main
    from flightapp.log.records import SCHEMA_VERSION

    newer = SCHEMA_VERSION + 1
    path = tmp_path / "future.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library=f"flightapp-log/{newer}")
        w.finish()  # type: ignore[no-untyped-call]
    with pytest.raises(ValueError, match=rf"{path}: flight-log schema version {newer}"):
        ReplayLog(path)
    assert main(["report", str(path)]) == EXIT_INVALID


def test_the_replayed_view_of_a_cycle_is_what_the_live_snapshot_shows_of_it() -> None:
    """cycle_view(record) against the live snapshot's formulas (FlightRuntime.snapshot and
    safety_state) applied to the same cycle's estimate and output."""
    from flightapp.log.records import control_record as _control_record
    from flightapp.runtime.snapshot import cycle_view
    from tests.log.test_control_record import cycles

    ids = ("astec", "tarot")
    for args in cycles(40)[::7]:
        _t, phase, _obs, est, cmd, out, sps, _lat, plan_t = args
        v = cycle_view(_control_record(*args), ids)
        n = est.n
        assert (v.phase, v.plan_t) == (phase.value, plan_t)
        assert v.bar_position == pytest.approx(tuple(est.bar.position), abs=0)
        assert v.reference_position == pytest.approx(cmd.reference.position, abs=0)
        assert v.bar_yaw_deg == pytest.approx(math.degrees(math.atan2(n[1], n[0])), rel=1e-15)
        assert v.bar_pitch_deg == pytest.approx(math.degrees(math.asin(n[2])), rel=1e-15)
        assert v.reference_yaw_deg == pytest.approx(math.degrees(cmd.reference.yaw))
        assert v.position_error_m == pytest.approx(float(np.linalg.norm(out.position_error)))
        assert v.yaw_error_deg == pytest.approx(math.degrees(out.yaw_error))
        assert v.tensions_n == pytest.approx(tuple(out.tensions), abs=0)
        for j in (0, 1):
            vj, sp = v.vehicles[j], sps[j]
            assert vj.position == pytest.approx(tuple(est.vehicles[j].position), abs=0)
            assert (vj.thrust, vj.thrust_n) == (sp.thrust, sp.thrust_n)
            assert vj.tilt_deg == pytest.approx(math.degrees(sp.tilt))
            assert (vj.tilt_limited, vj.thrust_saturated) == (sp.tilt_limited, sp.thrust_saturated)
            assert vj.xi == out.xi[j]
        live_warnings = [
            f"{vid}: {what}"
            for vid, sp, sat in zip(ids, out.setpoints, out.saturation, strict=True)
            for what, on in (
                ("tilt limited", sp.tilt_limited),
                ("thrust saturated", sp.thrust_saturated),
                ("law saturated", sat.any),
            )
            if on
        ]
        assert list(v.warnings) == live_warnings


def test_a_sitl_flight_log_meets_the_schemas_it_declares(sitl_log: Path) -> None:
    """Every channel the runtime writes, each message valid under the JSON Schema the file declares
    for its channel (every 10th /control record: jsonschema is slow) and decoded to its type."""
    import json

    import jsonschema
    from mcap.reader import make_reader

    from flightapp.log.records import CHANNELS

    counts: dict[str, int] = {}
    with open(sitl_log, "rb") as fh:
        validators: dict[int, jsonschema.Draft202012Validator] = {}
        # the log's own channels (the Foxglove ones beside them: tests/viz/test_foxglove_log.py)
        for schema, channel, message in make_reader(fh).iter_messages(topics=list(CHANNELS)):
            assert schema is not None
            assert schema.name == CHANNELS[channel.topic].schema_name
            n = counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/control" and n % 10:
                continue
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[schema.id].validate(json.loads(message.data))
    assert set(counts) == set(CHANNELS)
    assert counts["/flight"] == counts["/summary"] == counts["/mocap/gate"] == 1
    decoded = {r.topic: type(r.data) for r in read_log(sitl_log)}
    assert decoded == {topic: ch.type for topic, ch in CHANNELS.items()}
