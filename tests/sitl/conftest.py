"""Shared fixtures of the SITL interop tests (real clients, real UDP on 127.0.0.1)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from tests.sitl.faults import CASES, FaultRow, write_table


@pytest.fixture(autouse=True)
def _quiet_autopilot_logs(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="flightapp.sim.autopilot")


# -- the fault table (docs/faults.md) ------------------------------------------------------------
_FAULT_ROWS: list[FaultRow] = []


@pytest.fixture
def fault_rows() -> list[FaultRow]:
    """Rows measured by tests/sitl/test_faults.py, for docs/faults.md."""
    return _FAULT_ROWS


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """With FLIGHTAPP_FAULT_TABLE=path (tools/dev faults), write the measured rows into it."""
    target = os.environ.get("FLIGHTAPP_FAULT_TABLE")
    if not target or not _FAULT_ROWS:
        return
    measured = {r.case for r in _FAULT_ROWS}
    missing = [c.id for c in CASES if c.id not in measured] + (
        [] if "sigkill" in measured else ["sigkill"]
    )
    if missing:  # a partial run does not overwrite the table of a whole one
        print(f"\nfault table not written: cases not run: {', '.join(missing)}")
        return
    write_table(Path(target), _FAULT_ROWS, passed=exitstatus == 0)
