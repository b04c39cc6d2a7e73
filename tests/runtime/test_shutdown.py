"""A clean shutdown logs no error: a dashboard still connected to the control socket when the flight
ends used to leave 'asyncio ERROR Exception in callback ... CancelledError' in the text log (Python
3.11's start_unix_server, a connection handler cancelled by the loop's shutdown)."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

import pytest

from flightapp.runtime.ipc import PROTOCOL_VERSION, send_command
from tests.sitl.test_operator import _run, _until_phase

pytestmark = pytest.mark.sitl


def test_a_flight_ending_with_a_dashboard_connected_logs_no_error(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    snapshots: list[int] = []
    held: list[asyncio.Task[None]] = []

    async def dashboard(sock: Path) -> None:
        """Connected from the start, reading snapshots until the flight closes the connection."""
        reader, writer = await asyncio.open_unix_connection(str(sock), limit=1 << 22)
        writer.write(b'{"hello": "monitor", "version": %d}\n' % PROTOCOL_VERSION)
        await writer.drain()
        try:
            while await reader.readline():
                snapshots.append(1)
        finally:
            writer.close()

    async def client(sock: Path) -> dict[str, object]:
        held.append(asyncio.create_task(dashboard(sock)))
        await _until_phase(sock, "takeoff")
        return await send_command(sock, "abort")

    with caplog.at_level(logging.WARNING):
        s, res = _run(client, tmp=tmp_path)
    assert isinstance(res, dict)
    assert res["accepted"] is True
    assert s.aborted
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [], [r.getMessage() for r in errors]
    assert not [r for r in caplog.records if r.name == "asyncio"]
    assert held[0].done()
    assert not held[0].cancelled()  # the flight closed it: it read to the end
    assert len(snapshots) > 10
