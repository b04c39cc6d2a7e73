"""Issue 19: a link that cannot open at connect (its listen port taken by another process after the
mission was checked) ends as a clean abort through the real CLI: nothing armed, the reason in the
log and the summary, one line on stderr naming the vehicle, the url and the OS's reason, exit 1;
never a traceback."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from flightapp.cli import main
from flightapp.log.flightlog import read_channel
from flightapp.log.records import EVENT
from flightapp.mavlink.udp import free_udp_port
from flightapp.runtime import launch

ROOT = Path(__file__).resolve().parents[2]
HOVER = ROOT / "missions" / "hover.yaml"
EXIT_NOT_COMPLETED = 1


def _free_ports() -> list[str]:
    """The mocap's and the other vehicle's ports OS-chosen: parallel tests never collide."""
    return [
        f"mocap={{system: sim, port: {free_udp_port()}}}",
        f"vehicles[1].link.url=udpin://127.0.0.1:{free_udp_port()}",
    ]


def _check_clean_abort(rc: int, err: str, summary: Path, url: str, reason: str) -> None:
    assert "Traceback" not in err, err
    assert rc == EXIT_NOT_COMPLETED, err
    ends = [line for line in err.splitlines() if line.startswith("flightapp:")]
    assert len(ends) == 1, err
    assert f"astec: {url}: " in ends[0], ends[0]
    assert reason in ends[0].lower(), ends[0]
    doc = json.loads(summary.read_text())
    assert doc["aborted"]
    assert not doc["completed"]
    assert url in doc["abort_reason"]
    # it ended while connecting: no arming was ever asked for
    texts = [e["text"] for e in doc["events"]]
    assert not any("arm" in t for t in texts), texts
    log_texts = [r.text for _t, r in read_channel(Path(doc["log"]), EVENT)]
    assert any(url in t for t in log_texts), log_texts


@pytest.fixture
def tcp_held() -> Iterator[int]:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    yield int(s.getsockname()[1])
    s.close()


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("backend", "reason"),
    [("pymavlink", "address already in use"), ("mavsdk", "socket_error")],
)
def test_a_tcpin_port_held_by_another_process(
    backend: str, reason: str, tcp_held: int, tmp_path: Path
) -> None:
    """tcpin is not probed at load: the bind at connect is where it fails (the real CLI, its own
    process)."""
    url = f"tcpin://127.0.0.1:{tcp_held}"
    summary = tmp_path / "summary.json"
    cli = [sys.executable, "-c", "import sys; from flightapp.cli import main; sys.exit(main())"]
    args = ["fly", str(HOVER), "--no-tui", "--log-dir", str(tmp_path), "--summary", str(summary)]
    sets = [f"vehicles[0].link.url={url}", *_free_ports()]
    sets += [f"vehicles[{i}].link.backend={backend}" for i in (0, 1)]
    r = subprocess.run(
        [*cli, *args, *(a for s in sets for a in ("--set", s))],
        capture_output=True, text=True, timeout=50, cwd=ROOT,
    )  # fmt: skip
    _check_clean_abort(r.returncode, r.stderr, summary, url, reason)


@pytest.mark.timeout(60)
def test_a_udpin_port_taken_between_load_and_connect(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The load-time probe found the port free; another socket takes it before the link binds."""
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    held: list[socket.socket] = []
    real = launch.run_flight

    def take_the_port_then_fly(*args: Any, **kwargs: Any) -> Any:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        held.append(s)
        return real(*args, **kwargs)

    monkeypatch.setattr(launch, "run_flight", take_the_port_then_fly)
    summary = tmp_path / "summary.json"
    sets = [f"vehicles[0].link.url={url}", *_free_ports(), "vehicles[0].link.backend=pymavlink"]
    try:
        rc = main(
            ["fly", str(HOVER), "--no-tui", "--log-dir", str(tmp_path), "--summary", str(summary)]
            + [a for s in sets for a in ("--set", s)]
        )
    finally:
        for s in held:
            s.close()
    assert held  # the port was taken after the checks
    _check_clean_abort(rc, capsys.readouterr().err, summary, url, "address already in use")
