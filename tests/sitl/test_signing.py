"""MAVLink 2 signing end to end: the key from the mission (a file or an environment variable), the
pymavlink link signing, the mock autopilots verifying and rejecting unsigned commands, MAVSDK
refused, and the key in no log, tlog or summary."""

from __future__ import annotations

import dataclasses
import json
import secrets
import subprocess
import sys
from pathlib import Path

import pytest

import flightapp.runtime.launch as launch
from flightapp.config import ConfigError, load_mission
from flightapp.runtime.events import FlightSummary
from flightapp.sim.world import SimWorld
from tests.sitl.flights import MISSIONS, fly_sitl

pytestmark = pytest.mark.sitl

PYM = "vehicles[0].link.backend=pymavlink"
SHORT = "plan={steps: [{goto: {position: [0.0, 0.0, 1.0], yaw_deg: 0.0, duration: 2.0}}, land]}"


def _key_file(tmp_path: Path) -> tuple[bytes, Path]:
    key = secrets.token_bytes(32)
    path = tmp_path / "mavlink.key"
    path.write_text(key.hex() + "\n")
    path.chmod(0o600)
    return key, path


def _signed(path: Path) -> list[str]:
    return [f"vehicles[{i}].link.signing_key_file={path}" for i in (0, 1)]


def _assert_key_absent(key: bytes, root: Path, summary: FlightSummary) -> None:
    files = [p for p in root.rglob("*") if p.is_file() and p.suffix != ".key"]
    assert any(p.suffix == ".mcap" for p in files)
    assert any(p.suffix == ".tlog" for p in files)
    for p in files:
        data = p.read_bytes()
        assert key not in data, p
        assert key.hex().encode() not in data, p
        assert key.hex().upper().encode() not in data, p
    text = json.dumps(summary.as_json())
    assert key.hex() not in text


def test_signed_flight_completes_and_the_key_is_in_no_log(tmp_path: Path) -> None:
    key, path = _key_file(tmp_path)
    logs = tmp_path / "logs"
    seen: list[SimWorld] = []
    real_init = SimWorld.__init__

    def spy(self: SimWorld, *a: object, **kw: object) -> None:
        real_init(self, *a, **kw)  # type: ignore[arg-type]
        seen.append(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(SimWorld, "__init__", spy)
        s = fly_sitl("hover.yaml", logs, [PYM, SHORT, *_signed(path)])
    assert s.completed, s.abort_reason
    # the autopilots really required signatures: their keys were set, and nothing unsigned got in
    (world,) = seen
    for ap in world.autopilots:
        assert ap.config.signing_key == key
        assert ap.counters.rx_bad_signature == 0
        assert ap.counters.cmd_accepted > 0
    _assert_key_absent(key, logs, s)


def test_an_unsigned_app_is_refused_by_signed_autopilots_and_nothing_arms(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, path = _key_file(tmp_path)
    real = launch.link_settings

    def unsigned(*a: object, **kw: object) -> object:
        out = real(*a, **kw)  # type: ignore[arg-type]
        return tuple(dataclasses.replace(x, signing_key=None) for x in out)

    monkeypatch.setattr(launch, "link_settings", unsigned)  # the app forgets its key; the world not
    s = fly_sitl("hover.yaml", tmp_path / "logs", [PYM, SHORT, *_signed(path)])
    assert not s.completed
    assert s.abort_reason is not None
    assert s.abort_reason.startswith("preflight failed")  # its parameter reads went unanswered
    assert "both vehicles armed" not in [e.text for e in s.events]
    assert s.sim is not None
    assert s.sim.safe


def test_signed_link_on_the_mavsdk_backend_is_refused_at_load(tmp_path: Path) -> None:
    _, path = _key_file(tmp_path)
    with pytest.raises(ConfigError) as e:
        load_mission(MISSIONS / "hover.yaml", [f"vehicles[0].link.signing_key_file={path}"])
    msg = str(e.value)
    assert "vehicles[0].link.signing_key_file" in msg
    assert "mavsdk backend cannot sign" in msg


def test_signing_key_errors_name_the_source_not_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "short.key"
    bad.write_text("ab" * 16)  # 16 bytes
    m = load_mission(MISSIONS / "hover.yaml", [PYM, f"vehicles[0].link.signing_key_file={bad}"])
    with pytest.raises(launch.LaunchError, match=r"signing_key_file .*: 16 bytes") as e:
        launch.signing_key(m, 0)
    assert "ab" * 16 not in str(e.value)
    m2 = load_mission(
        MISSIONS / "hover.yaml",
        [PYM, "vehicles[1].link.signing_key_env=FLIGHTAPP_TEST_KEY_THAT_IS_NOT_SET"],
    )
    with pytest.raises(launch.LaunchError, match=r"\$FLIGHTAPP_TEST_KEY_THAT_IS_NOT_SET: not set"):
        launch.signing_key(m2, 1)


def test_cli_refuses_a_missing_key_file_before_anything_starts(tmp_path: Path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightapp.cli",
            "fly",
            str(MISSIONS / "hover.yaml"),
            "--sim",
            "--yes",
            "--no-tui",
            "--auto-ports",
            "--log-dir",
            str(tmp_path),
            "--set",
            PYM,
            "--set",
            f"vehicles[0].link.signing_key_file={tmp_path / 'absent.key'}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0
    assert "absent.key" in r.stderr
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.mcap"))
