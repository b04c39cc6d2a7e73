"""Print how many inputs each fuzz target got (the tests also assert their own minimum)."""

from __future__ import annotations

import pytest

from tests.fuzz.common import FED


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not FED:
        return
    terminalreporter.section("fuzz volume (inputs fed per target)")
    for name, n in sorted(FED.items()):
        terminalreporter.write_line(f"{name:32s} {n:8d}")
