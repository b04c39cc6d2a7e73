"""One sample = one lockstep SITL flight, judged by the world's ground truth, as one flat row.

Runs in a worker process (the local pool's or a Ray worker's): it loads the mission with the
campaign's fixed overrides and the sample's, flies it in-process (real UDP and MAVLink on OS-chosen
ports, lockstep virtual time), measures it from the summary, the world's truth and the flight log,
and deletes the log. A flight that raises is a row too (mode `error: ...`), never a lost sample.
"""

from __future__ import annotations

import contextlib
import io
import math
import re
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flightapp.campaign.results import DIGEST, SAMPLE_ID, Row
from flightapp.campaign.sampling import Sample
from flightapp.runtime.events import FlightSummary

PARAM = "p:"  # the column prefix of a sample's drawn values


@dataclass(frozen=True, slots=True)
class Job:
    mission: Path
    fixed: tuple[str, ...]  # the campaign's `set`
    sample: Sample
    max_duration_s: float
    digest: str

    @property
    def overrides(self) -> tuple[str, ...]:
        return (*self.fixed, *self.sample.overrides)


def failure_mode(s: FlightSummary) -> str:
    """What a flight came to, with the numbers in the reason blanked so that alike failures group:
    'completed', 'NOT SAFE: ...' when the world was not at rest at the end, else the abort reason."""
    reason = s.abort_reason or ("" if s.completed else "not completed")
    reason = re.sub(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", reason)
    if s.sim is not None and not s.sim.safe:
        return f"NOT SAFE: {reason or 'completed'}"
    return "completed" if s.completed else reason


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def measure(job: Job, s: FlightSummary, wall_s: float) -> Row:
    """The sample's row: parameters, outcome, errors, settling, tensions, impact, wall time."""
    from flightapp.config import load_mission
    from flightapp.report.step_metrics import read_trace, step_metrics, transitions_of

    row = base_row(job)
    tmin = [v for v in s.tension_min_N.values() if v is not None]
    tmax = [v for v in s.tension_max_N.values() if v is not None]
    row |= {
        "mode": failure_mode(s),
        "completed": s.completed,
        "aborted": s.aborted,
        "abort_reason": s.abort_reason,
        "safe": s.sim.safe if s.sim is not None else False,
        "bar_rms_m": s.bar_pos_err_rms_m,
        "bar_final_err_m": s.bar_pos_err_final_m,
        "tension_min_N": min(tmin, default=None),
        "tension_max_N": max(tmax, default=None),
        "bar_impact_mps": s.sim.max_touchdown_speed("bar") if s.sim is not None else None,
        "flight_s": s.duration_s,
        "wall_s": wall_s,
    }
    mission = load_mission(job.mission, list(job.overrides))
    trs = transitions_of(mission)
    trace = read_trace(Path(s.log)) if s.log is not None and trs else None
    settle: list[float | None] = []
    for k, tr in enumerate(trs):
        try:
            m = None if trace is None else step_metrics(trace, tr)
        except ValueError:  # the flight ended before this transition's window
            m = None
        settle.append(None if m is None else m.settling_s)
        row[f"tr{k}_label"] = tr.label
        row[f"tr{k}_settle_s"] = None if m is None else m.settling_s
        row[f"tr{k}_overshoot_m"] = None if m is None else m.overshoot_m
        row[f"tr{k}_err_m"] = None if m is None else _finite_or_none(m.final_err_m)
    # the campaign's settling time: the slowest transition's (None when one never settles)
    row["settling_s"] = (
        max(x for x in settle if x is not None) if settle and None not in settle else None
    )
    return row


def base_row(job: Job) -> Row:
    # the mission and the fixed overrides too: a row alone says how to fly the sample again
    row: Row = {SAMPLE_ID: job.sample.id, DIGEST: job.digest, "mission": str(job.mission)}
    row["set"] = "\n".join(job.fixed)
    for path, value in job.sample.values:
        row[PARAM + path] = value
    row["faults"] = " ".join(f.label() for f in job.sample.faults)
    row["overrides"] = "\n".join(job.sample.overrides)
    return row


def fly_job(job: Job) -> Row:
    """Fly one sample and measure it (in a worker)."""
    from flightapp.config import load_mission
    from flightapp.runtime.app import RuntimeOptions
    from flightapp.runtime.launch import LaunchOptions, run_flight

    t0 = time.perf_counter()
    logs = Path(tempfile.mkdtemp(prefix=f"campaign-{job.sample.id}-"))
    try:
        mission = load_mission(job.mission, list(job.overrides))
        opts = LaunchOptions(
            sim=True,
            speed=math.inf,  # lockstep virtual time: as fast as the core allows, repeatable
            auto_ports=True,  # each flight its own ports: many run side by side
            log_dir=logs,
            runtime=RuntimeOptions(assume_yes=True, max_duration_s=job.max_duration_s),
            install_signal_handlers=False,  # the campaign's parent owns Ctrl-C
            control_socket=False,
        )
        # the flight's own progress lines would bury the campaign's progress bar
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            summary = run_flight(mission, opts)
        return measure(job, summary, time.perf_counter() - t0)
    except Exception as e:  # a broken flight is a result of the campaign, not its end
        row = base_row(job)
        row |= {
            "mode": f"error: {type(e).__name__}",
            "completed": False,
            "safe": False,
            "abort_reason": f"{type(e).__name__}: {e}",
            "wall_s": time.perf_counter() - t0,
        }
        return row
    finally:
        shutil.rmtree(logs, ignore_errors=True)
