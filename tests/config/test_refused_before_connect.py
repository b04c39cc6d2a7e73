"""`flightapp fly` refuses, with exit 2 and the file, the field and the reason, what can only be
found beyond the document (ports bound on this machine, the SITL world's ports, the stability
certificate) before any link, socket or SITL world opens: `run_flight` is never reached."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from flightapp.cli import main
from flightapp.runtime import launch
from tests.config.helpers import ROOT, inline_mission_doc, write


@pytest.fixture
def no_flight(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Any]]:
    """Fails the test if the flight starts (links, mocap, world all open inside run_flight)."""
    started: list[Any] = []

    def run_flight(*args: Any, **kwargs: Any) -> Any:
        started.append(args)
        raise AssertionError("run_flight reached: the mission was not refused before connecting")

    monkeypatch.setattr(launch, "run_flight", run_flight)
    yield started
    assert not started


def _fly(capsys: pytest.CaptureFixture[str], path: Path, *extra: str) -> tuple[int, str]:
    rc = main(["fly", str(path), "--no-tui", *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _bound(host: str) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    return s


@pytest.mark.parametrize(
    ("held_on", "vehicle", "url_host", "extra", "probed"),
    [
        ("127.0.0.1", 1, "127.0.0.1", (), "127.0.0.1"),
        # with --sim the link listens on 127.0.0.1: a socket on 0.0.0.0 holds that port too
        ("0.0.0.0", 0, "0.0.0.0", ("--sim", "--yes"), "127.0.0.1"),
    ],
)
def test_a_listen_port_bound_by_another_socket_is_refused(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_flight: list[Any],
    held_on: str,
    vehicle: int,
    url_host: str,
    extra: tuple[str, ...],
    probed: str,
) -> None:
    doc = inline_mission_doc()
    with _bound(held_on) as other:
        port = other.getsockname()[1]
        doc["vehicles"][vehicle]["link"]["url"] = f"udpin://{url_host}:{port}"
        path = write(tmp_path, doc)
        rc, err = _fly(capsys, path, *extra)
    assert rc == 2
    assert f"{path}: vehicles[{vehicle}].link.url: udp {probed}:{port} is already bound" in err
    assert "EADDRINUSE" in err


def test_a_free_port_passes_the_probe_and_is_released() -> None:
    with _bound("127.0.0.1") as s:
        port = s.getsockname()[1]
    from flightapp.mavlink.url import UdpUrl

    assert launch._bind_reason(UdpUrl("in", "127.0.0.1", port)) is None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as again:
        again.bind(("127.0.0.1", port))  # the probe let go of it
    assert launch._bind_reason(UdpUrl("in", "192.0.2.1", port)) is not None  # not ours


@pytest.mark.parametrize(
    ("field", "url", "says"),
    [
        (0, "udpin://0.0.0.0:14550", "ground-station port"),
        (1, "udpin://127.0.0.1:5005", "mocap receiver"),
    ],
)
def test_with_sim_the_worlds_ports_do_not_clash(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_flight: list[Any],
    field: int,
    url: str,
    says: str,
) -> None:
    doc = inline_mission_doc()
    doc["mocap"] = {"system": "sim"}
    doc["vehicles"][field]["link"]["url"] = url
    rc, err = _fly(capsys, write(tmp_path, doc), "--sim", "--yes")
    assert rc == 2
    assert f"vehicles[{field}].link.url: --sim" in err
    assert says in err
    assert f"vehicles[{1 - field}].link.url" not in err


def test_with_auto_ports_the_worlds_ports_are_not_the_missions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    doc = inline_mission_doc()
    doc["vehicles"][0]["link"]["url"] = "udpin://0.0.0.0:14550"
    reached: list[bool] = []

    def run_flight(*args: Any, **kwargs: Any) -> Any:
        reached.append(True)
        raise launch.LaunchError("stopped by the test")

    monkeypatch.setattr(launch, "run_flight", run_flight)
    rc, err = _fly(capsys, write(tmp_path, doc), "--sim", "--yes", "--auto-ports")
    assert reached, err
    assert rc == 2
    assert "stopped by the test" in err


@pytest.mark.parametrize(
    ("gain", "value", "motion"),
    [("kp_x", -5.0, "longitudinal"), ("ki_z", 50.0, "vertical")],
)
def test_gains_failing_the_certificate_are_refused_before_connecting(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_flight: list[Any],
    gain: str,
    value: float,
    motion: str,
) -> None:
    doc = inline_mission_doc()
    doc["gains"]["base"][gain] = value
    path = write(tmp_path, doc)
    rc, err = _fly(capsys, path, "--sim", "--yes")
    assert rc == 2
    assert f"{path}: gains.base.{gain}: fails the stability certificate" in err
    assert f"({motion} motion)" in err
    # the same verdict as `flightapp check`
    assert main(["check", str(path), "--json"]) == 1
    capsys.readouterr()


def test_the_certificate_names_an_override(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_flight: list[Any]
) -> None:
    rc, err = _fly(capsys, write(tmp_path, inline_mission_doc()), "--set", "gains.base.kp_x=-5.0")
    assert rc == 2
    assert "(with --set gains.base.kp_x=-5.0)" in err


def test_a_udpout_host_that_does_not_resolve_is_refused(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_flight: list[Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_dns(host: str, *args: Any, **kwargs: Any) -> Any:
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_dns)  # no resolver needed
    doc = inline_mission_doc()
    doc["vehicles"][1]["link"]["url"] = "udpout://autopilot.invalid:14555"
    rc, err = _fly(capsys, write(tmp_path, doc))
    assert rc == 2
    assert "vehicles[1].link.url: host 'autopilot.invalid' does not resolve" in err


def test_fly_sim_exits_2_at_once_and_the_world_never_starts(tmp_path: Path) -> None:
    """The issue's case, as the operator runs it: two vehicles on one port, `fly --sim`."""
    doc = inline_mission_doc()
    doc["vehicles"][1]["link"]["url"] = doc["vehicles"][0]["link"]["url"]
    path = write(tmp_path, doc)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "flightapp.cli", "fly", str(path), "--sim", "--no-tui", "--yes",
         "--log-dir", str(tmp_path / "runs")],
        capture_output=True, text=True, cwd=ROOT, timeout=60, check=False,
    )
    took = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    assert f"{path}: vehicles[1].link.url: listens on udp port" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    # nothing of the flight ran: no world, no mocap, no link, no log
    for started in ("sim mocap", "phase: connect", "MAVSDK"):
        assert started not in proc.stderr
    assert not (tmp_path / "runs").exists()
    assert took < 30.0
