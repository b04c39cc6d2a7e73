"""The dashboard's command-line entries, and the fly command's dashboard child process."""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path

import pytest

from flightapp.cli import EXIT_INVALID, build_parser, main
from flightapp.tui.spawn import DashboardProcess


def test_replay_needs_a_log_and_a_terminal(tmp_path: Path, sitl_log: Path) -> None:
    assert main(["replay", str(tmp_path / "missing.mcap")]) == EXIT_INVALID
    assert main(["replay", str(sitl_log), "--speed", "0"]) == EXIT_INVALID
    assert not sys.stdout.isatty()  # under pytest
    assert main(["replay", str(sitl_log)]) == EXIT_INVALID


def test_monitor_and_fly_options() -> None:
    p = build_parser()
    a = p.parse_args(["monitor", "--socket", "/x.sock"])
    assert (a.operator, a.plain, a.once) == (False, False, False)  # read-only by default
    a = p.parse_args(["monitor", "--operator", "--socket", "/x.sock"])
    assert a.operator
    a = p.parse_args(["fly", "m.yaml", "--no-tui"])
    assert a.no_tui


class _QuickDashboard(DashboardProcess):
    """The real process handling, with a child that writes to its terminal and crashes."""

    def command(self) -> list[str]:
        return [
            sys.executable,
            "-c",
            "import sys, time; print('child on the terminal', flush=True); time.sleep(1.0); "
            "sys.exit(3)",
        ]


def test_dashboard_child_owns_the_terminal_and_the_flight_goes_on_headless(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    text_log = tmp_path / "flight.log"
    handlers = list(logging.getLogger().handlers)
    d = _QuickDashboard(Path("/run/flight.sock"), text_log)
    try:
        d.start()
        os.write(
            1, b"flight output while the dashboard runs\n"
        )  # fd 1, as print does outside pytest
        os.write(2, b"C library noise\n")
        assert d.proc is not None
        deadline = time.monotonic() + 20.0
        while d._watcher is not None and d._watcher.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.write(1, b"flight output after the dashboard\n")
        out, err = capfd.readouterr()
        assert "child on the terminal" in out
        assert "flight output while the dashboard runs" not in out
        assert "flight output after the dashboard" in out
        assert "C library noise" not in err
        assert "the dashboard crashed (exit 3); the flight goes on headless" in err
        assert "flightapp abort --socket /run/flight.sock" in err
        assert "flightapp monitor --operator --socket /run/flight.sock" in err
        logged = text_log.read_text()
        assert "flight output while the dashboard runs" in logged
        assert "C library noise" in logged
        assert d.finish() == 3
    finally:
        for h in logging.getLogger().handlers:
            if h not in handlers:
                logging.getLogger().removeHandler(h)
