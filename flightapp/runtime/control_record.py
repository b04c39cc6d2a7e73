"""The /control log record (docs/runtime.md, "Flight log"): one per control cycle that sent.

Kept as one small function, apart from the runtime's wiring, so that the flight log's typed records
can replace it in one place (its output is what tests/log/test_control_record.py pins)."""

from __future__ import annotations

from typing import Any

import numpy as np

from flightapp.flight.cycle import CycleOutput, MotionCommand
from flightapp.flight.estimator import StateEstimate
from flightapp.flight.profile import Phase
from flightapp.flight.setpoints import AttitudeThrustSetpoint
from flightapp.mocap.receiver import MocapObservation


def _control_record(
    t: float,
    phase: Phase,
    obs: MocapObservation,
    est: StateEstimate,
    cmd: MotionCommand | None,
    out: CycleOutput | None,
    sps: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint],
    latency: float,
    plan_t: float | None = None,
) -> dict[str, Any]:
    """The /control record (docs/runtime.md), of plain types: arrays as lists, so that it encodes
    without a to_jsonable pass (the log's bytes are the same either way)."""
    ndarray = np.ndarray

    def _plain(a: Any) -> Any:  # a numpy array as a list of Python numbers
        return a.tolist() if type(a) is ndarray else a

    bar = est.bar
    vs = est.vehicles
    rec: dict[str, Any] = {
        "t": t,
        "phase": phase.value,
        "frame": obs.frame_number,
        "latency_s": latency,
        "bar": {
            "p": _plain(bar.position),
            "v": _plain(bar.velocity),
            "n": _plain(est.n),
            "w": _plain(est.omega),
            "age": bar.age,
        },
        "vehicles": [
            {
                "p": _plain(vs[i].position),
                "v": _plain(vs[i].velocity),
                "r": _plain(vs[i].rotation[:, 2]),
            }
            for i in (0, 1)
        ],
        "setpoints": [
            {
                "q": _plain(sp.q_ned_frd),
                "thrust": sp.thrust,
                "thrust_n": sp.thrust_n,
                "tilt": sp.tilt,
                "tilt_limited": sp.tilt_limited,
                "thrust_saturated": sp.thrust_saturated,
            }
            for sp in sps
        ],
    }
    if cmd is not None:
        rec["ref"] = {
            "p": cmd.reference.position,
            "yaw": cmd.reference.yaw,
            "load": cmd.load_fraction,
        }
    if out is not None:
        rec["u"] = _plain(out.u_world)
        rec["xi"] = out.xi
        rec["tensions"] = _plain(out.tensions)
        rec["cables"] = out.cable_length_measured
        rec["err"] = {"p": _plain(out.position_error), "yaw": out.yaw_error}
        rec["saturation"] = [
            {"x": s.x, "y": s.y, "z": s.z, "i": s.integral} for s in out.saturation
        ]
    rec["plan_t"] = plan_t
    return rec
