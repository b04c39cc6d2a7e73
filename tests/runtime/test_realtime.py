"""`flightapp fly --rt-priority N`: SCHED_FIFO for the flight, refused clearly when it cannot be had."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.runtime import launch, realtime
from flightapp.runtime.events import FlightSummary
from tests.conftest import fifo_permitted

ROOT = Path(__file__).resolve().parents[2]
HOVER = ROOT / "missions" / "hover.yaml"


@pytest.mark.parametrize("prio", [0, 100, -3])
def test_a_priority_outside_sched_fifo_range_is_refused_naming_the_range(prio: int) -> None:
    with pytest.raises(
        realtime.RealtimeError, match=rf"--rt-priority {prio}: out of range \(SCHED_FIFO: 1\.\.99\)"
    ):
        realtime.check_priority(prio)


def test_not_permitted_names_the_limit_to_raise(monkeypatch: pytest.MonkeyPatch) -> None:
    def eperm(*_a: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", eperm)
    with pytest.raises(realtime.RealtimeError) as e:
        realtime.enter_realtime(20)
    msg = str(e.value)
    assert "--rt-priority 20: not permitted" in msg
    assert "CAP_SYS_NICE" in msg
    assert "RLIMIT_RTPRIO of at least 20" in msg
    assert "ulimit -r" in msg


def test_rt_throttling_is_read_from_proc() -> None:
    thr = realtime.rt_throttling()
    assert thr is not None  # Linux
    assert thr.period_us > 0
    assert thr.runtime_us == -1 or 0 <= thr.runtime_us <= thr.period_us


def test_rt_priority_with_the_sitl_on_virtual_time_is_refused_before_anything_starts() -> None:
    mission = load_mission(HOVER)
    opts = launch.LaunchOptions(sim=True, speed=10.0, rt_priority=5, control_socket=False)
    with pytest.raises(launch.LaunchError, match=r"--rt-priority is for flights at real time"):
        launch.run_flight(mission, opts)


def test_the_flight_and_the_threads_it_starts_run_fifo_and_the_caller_gets_its_policy_back(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: dict[str, tuple[str, int]] = {}

    async def fake_fly(*_a: object) -> FlightSummary:
        # what the flight's own threads get: asyncio's executor (the log writer), MAVSDK's, ...
        seen["loop"] = realtime.current_policy()
        seen["thread"] = await asyncio.to_thread(realtime.current_policy)
        box: list[tuple[str, int]] = []
        t = threading.Thread(target=lambda: box.append(realtime.current_policy()))
        t.start()
        t.join()
        seen["raw thread"] = box[0]
        return FlightSummary(False, True, "rt test", 0.0, None, None, None, {}, {}, (), None)

    monkeypatch.setattr(launch, "fly", fake_fly)
    before = realtime.current_policy()
    opts = launch.LaunchOptions(sim=False, rt_priority=3, control_socket=False)
    mission = load_mission(HOVER)
    if not fifo_permitted():
        with pytest.raises(
            launch.LaunchError, match=r"not permitted: SCHED_FIFO needs CAP_SYS_NICE"
        ):
            launch.run_flight(mission, opts)
        assert realtime.current_policy() == before
        return
    launch.run_flight(mission, opts)
    assert seen == {
        "loop": ("SCHED_FIFO", 3),
        "thread": ("SCHED_FIFO", 3),
        "raw thread": ("SCHED_FIFO", 3),
    }
    assert realtime.current_policy() == before  # restored for a library caller


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flightapp.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        check=False,
    )


def test_cli_refuses_a_bad_priority_before_loading_anything() -> None:
    r = _cli("fly", str(HOVER), "--sim", "--no-tui", "--yes", "--rt-priority", "0")
    assert r.returncode == 2
    assert "flightapp: --rt-priority 0: out of range (SCHED_FIFO: 1..99)" in r.stderr


def test_cli_refuses_rt_priority_on_virtual_time() -> None:
    r = _cli(
        "fly",
        str(HOVER),
        "--sim",
        "--no-tui",
        "--yes",
        "--auto-ports",
        "--speed",
        "20",
        "--rt-priority",
        "5",
    )
    assert r.returncode == 2
    assert "--rt-priority is for flights at real time" in r.stderr
    assert "ARMED" not in r.stderr.upper().replace("DISARMED", "")
