"""The control-socket directory: what `flightapp abort` and `flightapp monitor` find."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flightapp.runtime import ipc


def test_a_socket_left_by_a_killed_flight_is_removed_and_a_live_one_is_listed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    d = ipc.socket_dir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead_pid = int(dead.stdout)  # that process has exited
    stale = d / f"hover-{dead_pid}.sock"
    stale.touch()
    live = d / f"hover-{os.getpid()}.sock"
    live.touch()
    other = d / "hand-made.sock"  # no pid in the name: kept (not ours to judge)
    other.touch()
    assert ipc.running_flights() == sorted([live, other])
    assert not stale.exists()
