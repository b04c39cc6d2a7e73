"""Campaign throughput on this machine: flights per hour with 1 and 2 workers, and Ray's overhead.

    PYTHONPATH=. python tools/bench_campaign.py [--missions hover paper] [--flights N] [--ray]

For each mission (hover: missions/hover.yaml, 20 s hold; paper: missions/paper_experiment.yaml,
the section VII flight) it runs a campaign of N flights on one worker, then 2N flights on two
(each worker flies N), all on the local process pool, lockstep SITL, both vehicles on pymavlink;
it prints flights per hour, the 2-vs-1 ratio (2.0 = perfect scaling), the mean wall time per
flight measured inside the worker, and the load average before and after (the machine is shared:
a ratio below 2 on a loaded host says as much about the host as about the campaign). With --ray
it also runs the 2-worker hover campaign on a local Ray instance. The overhead per flight of a
path = campaign wall x workers / flights - the mean wall of a flight inside its worker (dispatch,
the worker's first imports, the result's way back), start-up (pool or ray.init) excluded.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from flightapp.campaign.results import read_rows
from flightapp.campaign.runner import LocalPool, Pool, RayPool, run_campaign
from flightapp.campaign.spec import Campaign, CampaignSpec

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = {"hover": "hover.yaml", "paper": "paper_experiment.yaml"}


def campaign(mission: str, flights: int) -> Campaign:
    spec = CampaignSpec(
        format_version=1,
        name=f"bench_{mission}",
        mission=MISSIONS[mission],
        set=["vehicles[0].link.backend=pymavlink"],
        samples=flights,
        seed=1,
    )
    return Campaign(spec, ROOT / "missions" / "bench.yaml")  # paths relative to missions/


def timed(c: Campaign, workers: int, ray: bool = False) -> tuple[float, float, float]:
    """(start-up [s], campaign wall [s], mean in-worker wall per flight [s])."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "r.parquet"
        t0 = time.perf_counter()
        pool: Pool = RayPool(workers, None) if ray else LocalPool(workers)
        t1 = time.perf_counter()
        r = run_campaign(c, out, pool, workers)
        t2 = time.perf_counter()
        rows = read_rows(out)
    assert r.flown == c.spec.samples, r
    bad = [x["mode"] for x in rows if x["mode"] != "completed"]
    assert not bad, bad
    walls = [float(x["wall_s"]) for x in rows if isinstance(x["wall_s"], float)]
    return t1 - t0, t2 - t1, statistics.fmean(walls)


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", nargs="*", choices=sorted(MISSIONS), default=["hover", "paper"])
    ap.add_argument("--flights", type=int, default=2, help="flights per worker")
    ap.add_argument("--ray", action="store_true", help="also time the Ray path (hover, 2 workers)")
    a = ap.parse_args()
    print(f"cores {len(os.sched_getaffinity(0))}, load average {load()}")
    for m in a.missions:
        per_hour = {}
        for w in (1, 2):
            n = a.flights * w
            up, wall, each = timed(campaign(m, n), w)
            per_hour[w] = 3600.0 * n / wall
            print(
                f"{m:6s} {w} worker(s): {n} flights in {wall:7.1f} s = {per_hour[w]:6.1f} flights/h"
                f" (in-worker {each:6.1f} s/flight; pool start-up {up:4.1f} s; overhead "
                f"{wall * w / n - each:+.2f} s/flight); load {load()}"
            )
        print(f"{m:6s} 2 vs 1 workers: x{per_hour[2] / per_hour[1]:.2f}")
    if a.ray:
        n = 2 * a.flights
        up, wall, each = timed(campaign("hover", n), 2, ray=True)
        print(
            f"hover  Ray, 2 workers: {n} flights in {wall:7.1f} s = {3600 * n / wall:6.1f} flights/h"
            f" (in-worker {each:6.1f} s/flight; ray.init {up:4.1f} s; overhead "
            f"{wall * 2 / n - each:+.2f} s/flight); load {load()}"
        )


if __name__ == "__main__":
    main()
