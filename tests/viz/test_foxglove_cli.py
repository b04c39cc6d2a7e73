"""--foxglove on the command line: refused before anything connects (exit 2, the reason), and
`replay --foxglove` serving a log (headless) or refusing one it cannot draw."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest

from flightapp.cli import main
from flightapp.runtime.events import FlightSummary
from flightapp.viz.foxglove_live import FoxgloveAddress, LiveServer
from tests.sitl.flights import MISSIONS
from tests.viz.wsclient import FoxgloveClient

V1_LOG = Path(__file__).parents[1] / "log" / "data" / "v1-hover.mcap"


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["--foxglove", "host"], "expected \\[HOST:\\]PORT"),
        (["--foxglove", "127.0.0.1:70000"], "expected \\[HOST:\\]PORT"),
        (["--foxglove-rate", "0"], "--foxglove-rate must be a finite HZ > 0"),
    ],
)
def test_fly_refuses_a_bad_foxglove_option_before_connecting(
    args: list[str], reason: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code = main(["fly", str(MISSIONS / "hover.yaml"), "--sim", "--no-tui", "--yes",
                 "--log-dir", str(tmp_path), *args])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert re.search(reason, err), err
    assert not list(tmp_path.iterdir())  # no flight log: nothing started


def test_fly_refuses_a_taken_foxglove_port(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    holder = LiveServer(FoxgloveAddress("127.0.0.1", 0))
    port = holder.port
    try:
        code = main(["fly", str(MISSIONS / "hover.yaml"), "--sim", "--no-tui", "--yes",
                     "--log-dir", str(tmp_path), "--foxglove", f"127.0.0.1:{port}"])  # fmt: skip
    finally:
        holder.close()
    assert code == 2
    assert f"127.0.0.1:{port}: cannot serve" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_replay_foxglove_refuses_a_log_from_before(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(V1_LOG), "--foxglove", "127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert "no scene geometry" in err
    assert "without --foxglove still plays it" in err


@pytest.mark.sitl
def test_replay_foxglove_serves_the_log_headless(
    hover_flight: FlightSummary, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket() as s:  # a free port from the OS, for the command line
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert hover_flight.log is not None
    result: list[int] = []
    t = threading.Thread(
        target=lambda: result.append(
            main(
                [
                    "replay",
                    hover_flight.log or "",
                    "--speed",
                    "50",
                    "--foxglove",
                    f"127.0.0.1:{port}",
                ]
            )
        )
    )
    t.start()
    client = FoxgloveClient(port, {"/scene"})
    deadline = time.monotonic() + 10.0
    while client.server_info is None and time.monotonic() < deadline:  # the server is starting
        client = FoxgloveClient(port, {"/scene"})
        client.start()
        time.sleep(0.3)
        if client.server_info is None:
            client.stop()
    t.join(60.0)
    client.stop()
    assert result == [0]
    assert sum(1 for r in client.received if r.topic == "/scene") > 100
    assert "records served" in capsys.readouterr().err
