from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightapp.log.flightlog import FlightLogWriter, TlogWriter, read_log, to_jsonable


@dataclass
class _Cycle:
    t: float
    u: np.ndarray
    bad: float


def test_round_trip_of_dataclasses_arrays_and_non_finite(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "f.mcap", metadata={"mission": "test"})
    for k in range(100):
        w.write("/control", k * 0.01, _Cycle(k * 0.01, np.array([1.0, 2.0, k]), math.nan))
    w.write("/event", 0.5, {"kind": "phase", "text": "hold"})
    w.close()
    recs = list(read_log(tmp_path / "f.mcap"))
    assert len(recs) == 101
    ctrl = [r for r in recs if r.topic == "/control"]
    assert ctrl[42].data["u"] == [1.0, 2.0, 42.0]
    assert ctrl[42].data["bad"] is None
    assert abs(ctrl[42].t - 0.42) < 1e-9
    assert [r.topic for r in read_log(tmp_path / "f.mcap", topics={"/event"})] == ["/event"]


def test_a_crashed_writer_loses_less_than_the_flush_interval(tmp_path: Path) -> None:
    """A writer process killed mid-flight (os._exit: no close, no finalizer): everything up to the last
    periodic flush is readable."""
    path = tmp_path / "crash.mcap"
    code = (
        "import os, sys\n"
        "from flightapp.log.flightlog import FlightLogWriter\n"
        f"w = FlightLogWriter(__import__('pathlib').Path({str(path)!r}), flush_interval=0.5)\n"
        "for k in range(1000):\n"
        "    w.write('/control', k * 0.01, {'k': k})\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    recs = list(read_log(path))
    assert len(recs) >= 1000 - 51  # at most 0.5 s of 100 Hz messages missing
    assert len(recs) < 1000  # the tail really was lost: the test exercises a crash
    assert [r.data["k"] for r in recs] == list(range(len(recs)))


def test_to_jsonable_handles_nested_numpy() -> None:
    assert to_jsonable({"a": (np.float64(1.5), np.array([[1, 2]]))}) == {"a": [1.5, [[1, 2]]]}


def test_tlog_is_readable_by_pymavlink(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "link.tlog"
    tl = TlogWriter(path)
    for k in range(5):
        msg = mavlink2.MAVLink_heartbeat_message(2, 12, 0, k, 4, 3)
        tl.write(1_700_000_000.0 + k, msg.pack(mav))
    tl.close()
    log = mavutil.mavlink_connection(str(path))
    got = []
    try:
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            got.append((m.custom_mode, round(m._timestamp)))
    finally:
        log.close()
    assert got == [(k, 1_700_000_000 + k) for k in range(5)]
