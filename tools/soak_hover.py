"""Soak: a long SITL hover, sampling the process's memory, to show that it stays flat.

    .venv/bin/python tools/soak_hover.py [--minutes 30] [--speed inf] [--sample-s 30]
                                         [--tracemalloc] [--threshold-mb 4]

Flies missions/hover.yaml with its hover held for --minutes (`--set plan.steps[0].goto.duration=`),
both vehicles on the pymavlink backend, the whole program (SITL world: physics, two mock autopilots,
the mocap emitter; flight runtime: links, control, vision, logger) in this one process on flightapp's
lockstep loop (speed inf: virtual time, as fast as the host allows; --speed 1 for real time). A task
on the same loop samples VmRSS (/proc/self/status) every --sample-s simulated seconds; with
--tracemalloc it also snapshots the Python heap at the middle and the end of the hover and prints the
top growers (tracemalloc slows the run several-fold). Verdict: RSS growth over the second half of the run
below --threshold-mb (and the slope in MB/hour).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import math
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

from flightapp.config import load_mission
from flightapp.runtime.app import RuntimeOptions
from flightapp.runtime.events import FlightSummary
from flightapp.runtime.launch import LaunchOptions, fly
from flightapp.sim.lockstep import LockstepEventLoop

ROOT = Path(__file__).resolve().parent.parent


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


@dataclass(frozen=True, slots=True)
class Sample:
    sim_s: float
    wall_s: float
    rss_mb: float
    py_objects: int


async def _sampler(out: list[Sample], every_s: float, wall0: float, snaps: dict[str, tracemalloc.Snapshot],
                   mid_s: float | None) -> None:
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    while True:
        out.append(Sample(loop.time() - t0, time.monotonic() - wall0, rss_mb(), len(gc.get_objects())))
        if mid_s is not None and "mid" not in snaps and loop.time() - t0 >= mid_s:
            snaps["mid"] = tracemalloc.take_snapshot()
        await asyncio.sleep(every_s)


def battery_mah(minutes: float) -> float:
    """A battery that lasts the soak's hover plus take-off and landing at up to 120 A."""
    return max(5000.0, 2000.0 * (minutes + 5.0))


async def _soak(args: argparse.Namespace, samples: list[Sample],
                snaps: dict[str, tracemalloc.Snapshot]) -> FlightSummary:
    seconds = args.minutes * 60.0
    base = load_mission(ROOT / "missions" / "hover.yaml")
    ids = [v.id for v in base.config.vehicles]
    # The mock batteries drain with the current drawn: a 5000 mAh pack lands the hover (the
    # supervisor's battery-low LAND) after about 6 minutes. The soak measures memory, not
    # endurance: each vehicle gets a pack that outlasts the hover (~2 Ah per simulated minute).
    mah = battery_mah(args.minutes)
    mission = load_mission(
        ROOT / "missions" / "hover.yaml",
        [
            f"plan.steps[0].goto.duration={seconds:g}",
            "sim.battery_capacity_mah={" + ", ".join(f"{i}: {mah:g}" for i in ids) + "}",
        ],
    )
    opts = LaunchOptions(
        sim=True,
        speed=args.speed,
        auto_ports=True,
        log_dir=Path(args.log_dir),
        runtime=RuntimeOptions(assume_yes=True),
        install_signal_handlers=False,
        backends=("pymavlink", "pymavlink"),
    )
    wall0 = time.monotonic()
    task = asyncio.create_task(
        _sampler(samples, args.sample_s, wall0, snaps, seconds / 2 if args.tracemalloc else None)
    )
    try:
        return await fly(mission, opts)
    finally:
        task.cancel()
        samples.append(Sample(asyncio.get_running_loop().time(), time.monotonic() - wall0, rss_mb(),
                              len(gc.get_objects())))
        if args.tracemalloc:
            snaps["end"] = tracemalloc.take_snapshot()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--minutes", type=float, default=30.0, help="hover duration (simulated)")
    ap.add_argument("--speed", type=float, default=math.inf, help="sim speed (inf: lockstep)")
    ap.add_argument("--sample-s", type=float, default=30.0, help="sample period (simulated s)")
    ap.add_argument("--tracemalloc", action="store_true")
    ap.add_argument("--threshold-mb", type=float, default=4.0)
    ap.add_argument("--log-dir", default=None, help="flight log directory (default: a temp dir)")
    args = ap.parse_args(argv)
    if args.log_dir is None:
        args.log_dir = tempfile.mkdtemp(prefix="soak_hover-")
    if args.tracemalloc:
        tracemalloc.start(1)
    samples: list[Sample] = []
    snaps: dict[str, tracemalloc.Snapshot] = {}
    print(f"# {time.strftime('%Y-%m-%d %H:%M')}: hover {args.minutes:g} min simulated, speed "
          f"{args.speed:g}, pymavlink x2, batteries {battery_mah(args.minutes):g} mAh, "
          f"log dir {args.log_dir}", flush=True)
    with asyncio.Runner(loop_factory=lambda: LockstepEventLoop(args.speed)) as runner:
        summary = runner.run(_soak(args, samples, snaps))
    print(f"flight: completed={summary.completed} aborted={summary.aborted} "
          f"({summary.abort_reason}); {summary.duration_s:.0f} s simulated; "
          f"bar position error rms {summary.bar_pos_err_rms_m}")
    print(f"{'sim s':>8} {'wall s':>8} {'RSS MB':>8} {'gc objects':>11}")
    step = max(1, len(samples) // 20)
    for s in samples[::step] + ([samples[-1]] if (len(samples) - 1) % step else []):
        print(f"{s.sim_s:8.0f} {s.wall_s:8.1f} {s.rss_mb:8.1f} {s.py_objects:11d}")
    if not summary.completed:  # a truncated hover says nothing about a long one
        print(f"VERDICT: INCOMPLETE: the hover did not run its {args.minutes:g} minutes")
        return 1
    hover = [s for s in samples if s.sim_s > 60.0]  # after take-off and the climb
    if len(hover) < 4:
        print("too few samples for a verdict")
        return 1
    end_t = hover[-1].sim_s
    half = [s for s in hover if s.sim_s >= end_t / 2]
    growth = half[-1].rss_mb - half[0].rss_mb
    peak = max(s.rss_mb for s in half) - half[0].rss_mb
    span_h = (half[-1].sim_s - half[0].sim_s) / 3600.0
    slope = growth / span_h if span_h > 0 else math.nan
    objs = half[-1].py_objects - half[0].py_objects
    flat = growth < args.threshold_mb
    print(f"second half ({half[0].sim_s:.0f}-{half[-1].sim_s:.0f} s sim): RSS {half[0].rss_mb:.1f} -> "
          f"{half[-1].rss_mb:.1f} MB (growth {growth:+.2f} MB, peak +{peak:.2f} MB, "
          f"{slope:+.2f} MB/h simulated), gc objects {objs:+d}; wall {samples[-1].wall_s:.0f} s")
    if "mid" in snaps and "end" in snaps:
        print("tracemalloc top growers, middle -> end of the run:")
        for st in snaps["end"].compare_to(snaps["mid"], "lineno")[:10]:
            print(f"  {st}")
    print(f"VERDICT: memory {'FLAT' if flat else 'GROWING'} (second-half growth {growth:+.2f} MB, "
          f"threshold {args.threshold_mb:g} MB)")
    return 0 if flat else 1


if __name__ == "__main__":
    sys.exit(main())
