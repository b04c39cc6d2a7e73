"""`fly --busy-poll` (runtime/polling.py) end to end: a SITL hover at real time on the busy-polling
loop flies as it does on the ordinary one (the world's mocap emitter shares the loop: a poll ends at
the loop's next timer, so the world keeps its schedule), and the summary says what polling cost.
On virtual time it is refused before anything opens."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.runtime.launch import LaunchError
from tests.sitl.flights import fly_sitl

pytestmark = pytest.mark.sitl

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]


@pytest.mark.realtime
@pytest.mark.timeout(200)
def test_a_hover_on_the_busy_polling_loop(tmp_path: Path) -> None:
    over = [*BOTH_PYMAVLINK, "plan.steps[0].goto.duration=8.0"]
    s = fly_sitl("hover.yaml", tmp_path, over, speed=1.0, busy_poll_s=0.5e-3)
    assert s.completed, s.abort_reason
    assert s.bar_pos_err_final_m is not None
    assert s.bar_pos_err_final_m < 0.03
    bp = s.busy_poll
    assert bp is not None
    assert bp.lead_s == 0.5e-3
    # about one window per mocap frame while the frames came (100 Hz over ~20 s of flight)
    assert bp.windows > 50 * s.duration_s
    assert 0.0 < bp.share_of_flight < 0.6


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
