"""`fly --busy-poll` refused where it has no meaning: on virtual time (before anything opens) and
with a window that is not positive. Flown at real time: tests/sitl/test_fly.py
(test_hover_with_one_vehicle_on_each_backend, its busy-poll case); the selector itself:
tests/runtime/test_polling.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.runtime.launch import LaunchError
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]


@pytest.mark.timeout(30)
def test_refused_on_virtual_time(tmp_path: Path) -> None:
    with pytest.raises(LaunchError, match="--busy-poll is for flights at real time"):
        fly_sitl("hover.yaml", tmp_path, BOTH_PYMAVLINK, busy_poll_s=0.5e-3)


@pytest.mark.timeout(30)
def test_the_cli_refuses_a_window_that_is_not_positive(capsys: pytest.CaptureFixture[str]) -> None:
    from flightapp.cli import main

    hover = Path(__file__).resolve().parents[2] / "missions" / "hover.yaml"
    assert main(["fly", str(hover), "--busy-poll", "0"]) == 2
    assert "--busy-poll must be > 0 ms" in capsys.readouterr().err
