"""Shared fixtures of the SITL interop tests (real clients, real UDP on 127.0.0.1)."""

from __future__ import annotations

import logging

import pytest


@pytest.fixture(autouse=True)
def _quiet_autopilot_logs(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="flightapp.sim.autopilot")
