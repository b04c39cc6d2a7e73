"""`flightapp fly` when things go wrong: a clear message, a defined safe end, nothing left armed.
Faults come from the mission's sim.faults (the YAML hooks of the SITL world)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from flightapp.log.flightlog import read_channel
from flightapp.log.records import EVENT
from tests.sitl.flights import MISSIONS, fly_sitl

pytestmark = pytest.mark.sitl

PYM = ["vehicles[0].link.backend=pymavlink"]


def _texts(summary) -> list[str]:  # type: ignore[no-untyped-def]
    return [e.text for e in summary.events]


def test_autopilot_refusing_to_arm_ends_with_both_disarmed(tmp_path: Path) -> None:
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, "sim={faults: [{kind: refuse_arming, target: tarot, clock: world}]}"],
    )
    assert not s.completed
    assert s.abort_reason is not None
    assert "tarot: arming refused" in s.abort_reason
    assert "Preflight Fail" in s.abort_reason  # the autopilot's own STATUSTEXT reaches the operator
    assert _texts(s)[-1] == "both vehicles disarmed"
    # the flight log holds every event, up to the last (its tail was once lost to a cancelled write)
    assert s.log is not None
    logged = [e.text for _, e in read_channel(Path(s.log), EVENT)]
    assert logged == _texts(s)


def test_vehicle_that_does_not_answer_is_named_and_nothing_is_armed(tmp_path: Path) -> None:
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, "sim={faults: [{kind: drop_link, target: astec, clock: world}]}"],
    )
    assert not s.completed
    assert s.abort_reason is not None
    assert "astec: no HEARTBEAT from system 1" in s.abort_reason
    assert not any("armed" in t and "disarmed" not in t for t in _texts(s))


def test_mocap_body_missing_fails_preflight_by_name(tmp_path: Path) -> None:
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, "sim={faults: [{kind: mocap_drop, target: bar, clock: world}]}"],
    )
    assert not s.completed
    assert s.abort_reason is not None
    assert "mocap: no fresh pose of bar" in s.abort_reason
    assert "both vehicles armed" not in _texts(s)


def test_mocap_lost_in_flight_hands_over_to_the_autopilots_landing(tmp_path: Path) -> None:
    faults = "[{kind: mocap_drop, target: bar, at: 5.0}, {kind: mocap_drop, target: astec, at: 5.0}, {kind: mocap_drop, target: tarot, at: 5.0}]"
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, f"sim={{faults: {faults}}}"])
    assert not s.completed
    assert s.abort_reason is not None
    assert s.abort_reason.startswith("mocap lost")
    texts = _texts(s)
    assert "both autopilots commanded to LAND" in texts
    assert texts[-2] == "both vehicles disarmed"
    # no mocap, no estimate: the end is not measured (and not waited for), said so
    assert texts[-1].startswith("rest not measured: no valid mocap estimate")
    # detected within the staleness limit (0.25 s) plus one watchdog period of the plan-time fault
    plan_t = next(e.t for e in s.events if e.text.startswith("plan:"))
    fault_t = next(e.t for e in s.events if e.text.startswith("abort: mocap lost"))
    assert 5.0 + 0.2 < fault_t - plan_t < 5.0 + 0.4


def test_invalid_mission_is_refused_before_anything_connects(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        (MISSIONS / "hover.yaml")
        .read_text()
        .replace("config: ../config/", f"config: {MISSIONS.parent}/config/")
        + "\nbogus_key: 1\n"
    )
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "fly",
            str(bad),
            "--sim",
            "--yes",
            "--auto-ports",
            "--log-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "bogus_key" in r.stderr
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.mcap"))  # nothing started: no flight log


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ("{tarot: {GUID_TIMEOUT: 3.0}}", "tarot: GUID_TIMEOUT = 3 s > 1 s"),
        ("{astec: {COM_OBL_RC_ACT: 5}}", "astec: COM_OBL_RC_ACT = 5: offboard loss must Land"),
        ("{astec: {COM_OF_LOSS_T: 2.5}}", "astec: COM_OF_LOSS_T = 2.5 s > 1 s"),
        (
            "{astec: {EKF2_EV_CTRL: 3}}",
            "astec: EKF2_EV_CTRL = 3: must fuse vision position and yaw",
        ),
    ],
)
def test_unsafe_autopilot_parameters_fail_preflight_with_value_and_limit(
    tmp_path: Path, params: str, expected: str
) -> None:
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, f"sim={{autopilot_params: {params}}}"])
    assert not s.completed
    assert s.abort_reason is not None
    assert s.abort_reason.startswith("preflight failed")
    assert expected in s.abort_reason
    assert "both vehicles armed" not in _texts(s)
