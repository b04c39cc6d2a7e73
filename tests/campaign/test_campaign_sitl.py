"""Campaigns of real lockstep SITL flights (tests/campaign/hover_small.yaml: the hover, 2 s hold):
resume flies only what is missing, the same seed gives the same rows, Ctrl-C keeps what is done
and leaves no process behind."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightapp.campaign.results import Row, read_rows, write_rows
from flightapp.campaign.runner import LocalPool, RunResult, run_campaign
from flightapp.campaign.spec import load_campaign

pytestmark = pytest.mark.sitl

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SMALL = HERE / "hover_small.yaml"
HOST = ("wall_s",)  # depends on the host, not on the sample
# Lockstep flights repeat bit for bit (docs/campaigns.md): two flights of one sample give the same
# row, every column but the host's wall time


def same_outcome(a: Row, b: Row) -> None:
    assert set(a) == set(b)
    diff = {k: (a[k], b[k]) for k in a if k not in HOST and a[k] != b[k]}
    assert not diff


@pytest.mark.timeout(900)
def test_resume_flies_only_what_is_missing_and_repeats_the_outcomes(tmp_path: Path) -> None:
    c = load_campaign(SMALL)
    first = tmp_path / "a.parquet"
    assert run_campaign(c, first, LocalPool(2), 2, samples=2) == RunResult(2, 0, 2, False)
    rows = read_rows(first)
    assert [r["sample_id"] for r in rows] == [0, 1]
    for r in rows:
        # flown and judged by the world's truth, every outcome column filled
        assert r["safe"] is True, r
        assert r["mode"] == "completed", r
        for col in ("bar_rms_m", "tension_min_N", "tension_max_N", "bar_impact_mps", "flight_s"):
            v = r[col]
            assert isinstance(v, float), (col, v)
            assert math.isfinite(v), (col, v)
            assert v >= 0.0, (col, v)
        assert r["p:m_hat"] != rows[0]["p:m_hat"] or r is rows[0]
    # a file holding sample 0 only: the rerun flies sample 1 alone (one worker), into a CSV, and
    # gets the first run's row again
    second = tmp_path / "b.csv"
    write_rows(second, [rows[0]])
    assert run_campaign(c, second, LocalPool(1), 1, samples=2) == RunResult(1, 1, 2, False)
    again = read_rows(second)
    same_outcome(again[1], rows[1])
    same_outcome(again[0], rows[0])
    # everything done: nothing flies
    assert run_campaign(c, first, LocalPool(1), 1, samples=2) == RunResult(0, 2, 2, False)


def _group_alive(pgid: int) -> list[str]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(stat.parent.name)
    return out


def _cmdline(pid: str) -> str:
    try:
        return (Path("/proc") / pid / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "?"


@pytest.mark.timeout(900)
def test_ctrl_c_waits_for_the_running_flights_keeps_them_and_leaves_nothing(
    tmp_path: Path,
) -> None:
    results = tmp_path / "r.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "flightapp.cli", "campaign", str(SMALL), "-o", str(results)]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group: the test plays the terminal
    )
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # printed once the workers are up and the flights submitted
        assert "2 local workers" in line, line
        time.sleep(3.0)  # both flights running
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole group gets it, as from a terminal
        t0 = time.monotonic()
        err = proc.stderr.read()
        code = proc.wait(timeout=600)
        waited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
    assert code == 130, err
    assert "interrupted: rerun to resume" in err, err
    assert "Traceback" not in err, err
    rows = read_rows(results)
    # the two flights running at Ctrl-C ended and were kept; nothing else was started
    assert [r["sample_id"] for r in rows] == [0, 1], err
    assert all(r["mode"] == "completed" for r in rows), rows
    assert waited > 1.0  # it did wait for them
    # no worker, tracker or world left behind; multiprocessing's resource tracker ends when it sees
    # its pipe from the parent close, a moment after the parent: allow it a few seconds
    t_end = time.monotonic() + 10.0
    while _group_alive(proc.pid) and time.monotonic() < t_end:
        time.sleep(0.1)
    left = {pid: _cmdline(pid) for pid in _group_alive(proc.pid)}
    assert not left
