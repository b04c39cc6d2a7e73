"""Operator commands reach the flight through the control socket (local IPC): hold, resume, land,
abort; a read-only monitor may only abort; `flightapp abort` from another process."""

from __future__ import annotations

import asyncio
import math
import sys
import tempfile
from collections.abc import Awaitable, Callable
from pathlib import Path

import pytest

from flightapp.config import load_mission
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.ipc import send_command
from flightapp.runtime.launch import LaunchOptions, fly
from flightapp.sim.lockstep import LockstepEventLoop, LoopClock
from tests.sitl.flights import MISSIONS

pytestmark = pytest.mark.sitl
PYM = ["vehicles[0].link.backend=pymavlink", "plan.steps[0].goto.duration=60.0"]
AT_REST = "at rest: both disarmed, every body below 0.05 m/s for 1 s"  # the last event


def _run(
    client: Callable[[Path], Awaitable[object]],
    speed: float = math.inf,
    tmp: Path | None = None,
    confirm_via_inbox: bool = False,
) -> tuple[FlightSummary, object]:
    """Fly the hover mission on lockstep time with `client(socket_path)` running beside it."""
    # Unix socket paths are limited to ~108 bytes: pytest's tmp paths can be longer
    sock = Path(tempfile.mkdtemp(prefix="fa-")) / "ctl.sock"
    m = load_mission(MISSIONS / "hover.yaml", PYM)
    opts = LaunchOptions(
        sim=True,
        speed=speed,
        auto_ports=True,
        log_dir=tmp or Path("/tmp"),
        runtime=RuntimeOptions(
            assume_yes=not confirm_via_inbox,
            confirm_via_inbox=confirm_via_inbox,
            max_duration_s=300,
            control_socket=sock,
        ),
        install_signal_handlers=False,
    )

    async def main() -> tuple[FlightSummary, object]:
        flight = asyncio.create_task(fly(m, opts))
        for _ in range(10_000):  # the socket appears once the runtime serves it
            if sock.exists():
                break
            await asyncio.sleep(0.01)
        result = await client(sock)
        return await flight, result

    with asyncio.Runner(loop_factory=lambda: LockstepEventLoop(speed)) as r:
        return r.run(main())


async def _snapshot(sock: Path) -> dict[str, object]:
    import json

    reader, writer = await asyncio.open_unix_connection(str(sock), limit=1 << 22)
    writer.write(b'{"hello": "monitor", "version": 1}\n')
    await writer.drain()
    try:
        while True:
            msg = json.loads(await reader.readline())
            if "snapshot" in msg:
                return msg["snapshot"]  # type: ignore[no-any-return]
    finally:
        writer.close()


async def _until_phase(sock: Path, phase: str) -> dict[str, object]:
    clock = LoopClock()
    while True:
        snap = await _snapshot(sock)
        if snap["phase"] == phase:
            return snap
        await clock.sleep(0.5)


def test_operator_hold_resume_and_land(tmp_path: Path) -> None:
    async def client(sock: Path) -> dict[str, object]:
        clock = LoopClock()
        await _until_phase(sock, "plan")
        await clock.sleep(5.0)
        assert (await send_command(sock, "hold"))["accepted"]
        await clock.sleep(1.0)
        a = await _snapshot(sock)
        await clock.sleep(10.0)
        b = await _snapshot(sock)
        assert (await send_command(sock, "resume"))["accepted"]
        await clock.sleep(2.0)
        c = await _snapshot(sock)
        assert (await send_command(sock, "land"))["accepted"]
        return {"a": a, "b": b, "c": c}

    s, res = _run(client, tmp=tmp_path)
    assert isinstance(res, dict)
    a, b, c = res["a"], res["b"], res["c"]
    assert a["holding"] is True
    assert a["safety_state"] == "HOLD"
    assert a["plan_t"] == pytest.approx(b["plan_t"], abs=1e-9)  # the plan's clock stood still
    assert c["holding"] is False
    assert c["plan_t"] > b["plan_t"] + 1.0
    # landed early on request: safe, both disarmed, but not the whole plan
    assert not s.completed
    assert not s.aborted
    assert s.abort_reason == "landed before the plan's end (land requested)"
    assert [e.text for e in s.events][-2:] == ["both vehicles disarmed", AT_REST]


def test_read_only_monitor_may_abort_but_not_command(tmp_path: Path) -> None:
    async def client(sock: Path) -> dict[str, object]:
        await _until_phase(sock, "plan")
        hold = await send_command(sock, "hold", role="monitor")
        abort = await send_command(sock, "abort", role="monitor")
        return {"hold": hold, "abort": abort}

    s, res = _run(client, tmp=tmp_path)
    assert isinstance(res, dict)
    assert res["hold"]["accepted"] is False
    assert "read-only" in res["hold"]["why"]
    assert res["abort"]["accepted"] is True
    assert s.aborted
    assert s.abort_reason == "operator abort (from ipc monitor)"
    texts = [e.text for e in s.events]
    assert "both autopilots commanded to LAND" in texts
    assert texts[-2:] == ["both vehicles disarmed", AT_REST]


def test_flightapp_abort_from_another_terminal(tmp_path: Path) -> None:
    async def client(sock: Path) -> tuple[int, str]:
        await _until_phase(sock, "plan")
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "flightapp.cli",
            "abort",
            "--socket",
            str(sock),
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        out, _ = await proc.communicate()
        return proc.returncode or 0, out.decode()

    s, res = _run(client, speed=5.0, tmp=tmp_path)
    assert res == (0, "flightapp abort: accepted\n")
    assert s.aborted
    assert s.abort_reason == "operator abort (from ipc abort)"
    assert [e.text for e in s.events][-2:] == ["both vehicles disarmed", AT_REST]


def test_take_off_waits_for_the_operators_confirmation(tmp_path: Path) -> None:
    """The dashboard's two-step arm: preflight passes, nothing arms until an operator confirms."""

    async def client(sock: Path) -> dict[str, object]:
        clock = LoopClock()
        for _ in range(200):
            snap = await _snapshot(sock)
            if snap["awaiting_confirmation"]:
                break
            await clock.sleep(0.2)
        await clock.sleep(30.0)  # the operator takes their time: still nothing armed
        waiting = await _snapshot(sock)
        refused = await send_command(sock, "confirm", role="monitor")
        ok = await send_command(sock, "confirm")
        await _until_phase(sock, "plan")
        await send_command(sock, "abort")
        return {"waiting": waiting, "refused": refused, "ok": ok}

    s, res = _run(client, tmp=tmp_path, confirm_via_inbox=True)
    assert isinstance(res, dict)
    assert res["waiting"]["awaiting_confirmation"] is True
    assert res["waiting"]["armed_any"] is False
    assert res["refused"]["accepted"] is False  # a read-only monitor cannot start a flight
    assert res["ok"]["accepted"] is True
    texts = [e.text for e in s.events]
    assert texts.index("take-off confirmed by the operator") < texts.index("both vehicles armed")


def test_abort_while_waiting_for_the_confirmation_ends_the_flight(tmp_path: Path) -> None:
    async def client(sock: Path) -> dict[str, object]:
        clock = LoopClock()
        for _ in range(200):
            if (await _snapshot(sock))["awaiting_confirmation"]:
                break
            await clock.sleep(0.2)
        return await send_command(sock, "abort")

    s, ack = _run(client, tmp=tmp_path, confirm_via_inbox=True)
    assert isinstance(ack, dict)
    assert ack["accepted"] is True
    assert s.aborted
    assert "both vehicles armed" not in [e.text for e in s.events]
