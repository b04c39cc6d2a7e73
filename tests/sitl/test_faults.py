"""The fault-injection suite: every fault of tests/sitl/faults.py ends in a defined safe state.

Each case flies the hover mission in the SITL world (real UDP, real MAVLink, lockstep time) with
one fault, and is judged by the world's ground truth, not by what the app believes: both vehicles
disarmed on the ground, the bar on the ground and no faster than SAFE_IMPACT_MPS after the
response, the designed response, the fault detected in time, and the log complete.
`tools/dev faults` runs this file and writes the measured table into docs/faults.md.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightapp.log.flightlog import read_channel
from flightapp.log.records import EVENT
from flightapp.mavlink.udp import free_udp_port
from tests.sitl.faults import CASES, SAFE_IMPACT_MPS, FaultCase, FaultRow, Outcome, measure
from tests.sitl.faults import outcome_of as flight_outcome
from tests.sitl.flights import MISSIONS, ROOT, fly_sitl

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fault_ends_in_a_safe_state(
    case: FaultCase, tmp_path: Path, fault_rows: list[FaultRow]
) -> None:
    s = fly_sitl(case.mission, tmp_path, list(case.faults_set()))
    row = measure(case, s)
    fault_rows.append(row)
    texts = [e.text for e in s.events]
    assert flight_outcome(s) is case.expected, texts
    assert s.sim is not None
    # the truth, whatever the app could still see: nothing armed, everything on the ground
    assert s.sim.safe, (s.sim.as_json(), texts)
    assert s.sim.faults or case.onset != "injected"  # the fault was injected
    if case.impact_unbounded is None:
        assert row.bar_impact_mps < SAFE_IMPACT_MPS, row
    if case.expected is Outcome.COMPLETED:
        assert s.completed
    else:
        assert not s.completed
        assert row.detected_s is not None, texts
        assert row.detected_s <= case.detect_within_s, row
        if case.expected is not Outcome.REFUSED:
            assert row.safe_s is not None, row
            assert row.safe_s <= case.safe_within_s, row
        else:
            assert "both vehicles armed" not in texts
    # the log holds every event, in order, up to the last
    assert s.log is not None
    logged = [e.text for _, e in read_channel(Path(s.log), EVENT)]
    assert logged == texts


def test_docs_fault_table_lists_every_case() -> None:
    """docs/faults.md is written by `tools/dev faults`; it must cover the suite as it is now."""
    doc = (ROOT / "docs" / "faults.md").read_text()
    listed = re.findall(r"^\| `([a-z0-9_]+)` \|", doc, flags=re.MULTILINE)
    assert listed == [c.id for c in CASES] + ["sigkill"]


def _wait_for_line(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    assert proc.stderr is not None
    seen: list[str] = []
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        if needle in line:
            return seen
    raise AssertionError(f"{needle!r} not seen; stderr:\n{''.join(seen[-30:])}")


@pytest.mark.realtime
@pytest.mark.timeout(240)
def test_app_killed_mid_flight_leaves_the_autopilots_failsafe_to_land(
    tmp_path: Path, fault_rows: list[FaultRow]
) -> None:
    """SIGKILL: no safe end of the app runs. The autopilots' own offboard-loss failsafes (PX4
    COM_OF_LOSS_T then COM_OBL_RC_ACT = Land; ArduPilot GUID_TIMEOUT, then its GCS failsafe) must
    bring both vehicles and the bar down. World and app are separate processes, as in the lab."""
    api = (free_udp_port(), free_udp_port())
    mocap = free_udp_port()
    sets = [
        "vehicles[0].link.backend=pymavlink",
        f"vehicles[0].link.url=udpin://127.0.0.1:{api[0]}",
        f"vehicles[1].link.url=udpin://127.0.0.1:{api[1]}",
        f"mocap={{system: sim, port: {mocap}}}",
    ]
    set_args = [a for s in sets for a in ("--set", s)]
    mission = str(MISSIONS / "hover.yaml")
    outcome_file = tmp_path / "outcome.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    world = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "sim",
            mission,
            "--outcome",
            str(outcome_file),
            *set_args,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    app = None
    try:
        app = subprocess.Popen(
            [
                *(sys.executable, "-m", "flightapp.cli", "fly", mission, "--no-tui"),
                *("--log-dir", str(tmp_path), *set_args),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert app.stdin is not None
        app.stdin.write("fly\n")  # the operator's answer to the take-off prompt (real vehicles)
        app.stdin.flush()
        _wait_for_line(app, "flying the plan", timeout_s=90.0)
        time.sleep(3.0)  # carrying the bar
        t_kill = time.monotonic()
        app.send_signal(signal.SIGKILL)
        app.wait(timeout=10)
        # the slower failsafe: ArduPilot's GCS failsafe after FS_GCS_TIMEOUT, then LAND
        time.sleep(30.0)
    finally:
        if app is not None:
            if app.poll() is None:
                app.kill()
                app.wait(timeout=10)
            for pipe in (app.stdin, app.stderr):
                if pipe is not None:
                    pipe.close()
        world.send_signal(signal.SIGINT)
        try:
            world.wait(timeout=30)
        finally:
            if world.poll() is None:  # it did not stop: never leave it running after the test
                world.kill()
                world.wait(timeout=10)
    out = json.loads(outcome_file.read_text())
    kill_rel = t_kill - out["clock_start"]  # on the world's time axis (both monotonic)
    touch = [d for d in out["touchdowns"] if d["body"] == "bar" and d["t"] >= kill_rel]
    impact = max((d["speed_mps"] for d in touch), default=0.0)
    modes = [v["mode"] for v in out["vehicles"]]
    rest = out["at_rest_since"]
    safe_s = None if rest is None else out["clock_start"] + rest - t_kill  # both monotonic
    fault_rows.append(
        FaultRow(
            case="sigkill",
            fault="flightapp killed (SIGKILL) in flight",
            outcome=Outcome.FAILSAFE.value if out["safe"] else "NOT SAFE",
            detected_s=None,
            safe_s=safe_s,
            bar_impact_mps=impact,
            first_reaction=f"the autopilots' own failsafes; they end in {' and '.join(modes)}",
        )
    )
    assert out["safe"], out
    assert not any(v["armed"] for v in out["vehicles"]), out
    assert touch, out  # the bar was carried, and came down after the kill
    assert impact < SAFE_IMPACT_MPS, out
    assert safe_s is not None, out
    assert safe_s < 30.0, out
