"""`flightapp fly --sim --rt-priority N` end to end: the hover mission flown under SCHED_FIFO."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import fifo_permitted

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.sitl


@pytest.mark.realtime
@pytest.mark.timeout(180)
def test_hover_under_sched_fifo_completes(tmp_path: Path) -> None:
    summary = tmp_path / "summary.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "fly",
            "missions/hover.yaml",
            "--sim",
            "--no-tui",
            "--yes",
            "--auto-ports",
            "--rt-priority",
            "10",
            "--set",
            "plan.steps[0].goto.duration=5",
            "--summary",
            str(summary),
            "--log-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=170,
        check=False,
    )
    if not fifo_permitted():  # this machine does not allow it: refused, nothing flown
        assert r.returncode == 2, r.stderr[-2000:]
        assert "not permitted: SCHED_FIFO needs CAP_SYS_NICE" in r.stderr
        assert not summary.exists()
        return
    assert r.returncode == 0, r.stderr[-3000:]
    assert "real time: SCHED_FIFO priority 10" in r.stderr
    doc = json.loads(summary.read_text())
    assert doc["completed"] is True
    assert doc["bar_pos_err_final_m"] < 0.05
    assert abs(doc["bar_yaw_err_final_deg"]) < 3.0
