"""Running a campaign: the samples not yet in the results file, on a local process pool or Ray.

At most `workers` flights are in flight at a time and the next is submitted only when one ends: so
Ctrl-C has nothing queued to cancel. On Ctrl-C (SIGINT) the parent stops submitting, waits for
the running flights to end (each ends by itself: its plan, its landing, or max_duration_s on the
flight clock; their worlds shut down in their own worker), writes them, and returns interrupted.
The local pool's workers ignore SIGINT (the terminal sends it to the whole process group): a flight
is never cut in the middle, and no worker or world is left behind.

Ray (`--ray [ADDRESS]`, the optional extra flightapp[ray]): the same jobs as Ray tasks of one CPU
each, on the cluster at ADDRESS or a local Ray instance; the rows are the same as the pool's for the
same seed, because a sample's values depend only on (seed, sample id) and the flight is lockstep.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from flightapp.campaign.flights import Job, fly_job
from flightapp.campaign.results import Row, done_ids, read_rows, write_rows
from flightapp.campaign.sampling import draw
from flightapp.campaign.spec import Campaign

POLL_S = 0.5  # how often the parent wakes to notice Ctrl-C and redraw the progress bar


class Pool(Protocol):
    """Where the flights run: submit a job, wait for finished ones, shut down."""

    def submit(self, job: Job) -> object: ...
    def finished(self, handles: list[object], timeout_s: float) -> list[tuple[object, Row]]: ...
    def close(self) -> None: ...


# --auto-ports hands a flight ports it binds later; workers flying side by side must not be
# handed the same ones: each takes its own slice of this range (or of FLIGHTAPP_PORT_RANGE)
DEFAULT_PORT_RANGE = (20000, 31999)  # below Linux's ephemeral range


def worker_port_range(k: int, workers: int, parent: str | None) -> str:
    """Worker k's slice of the parent's FLIGHTAPP_PORT_RANGE (LO-HI), or of DEFAULT_PORT_RANGE."""
    lo, hi = DEFAULT_PORT_RANGE
    if parent:
        lo_s, hi_s = parent.split("-")
        lo, hi = int(lo_s), int(hi_s)
    size = (hi - lo + 1) // max(1, workers)
    return f"{lo + k * size}-{lo + (k + 1) * size - 1}"


def _init_worker(counter: Any, workers: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's clean-stop handler
    from flightapp.mavlink.udp import PORT_RANGE_ENV

    with counter.get_lock():
        k = counter.value
        counter.value += 1
    os.environ[PORT_RANGE_ENV] = worker_port_range(k, workers, os.environ.get(PORT_RANGE_ENV))


def _ready() -> bool:
    return True


class LocalPool:
    """A process pool; spawned workers (fork would copy the parent's threads and event loop)."""

    def __init__(self, workers: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        counter = ctx.Value("i", 0)  # each worker's index: its port slice (worker_port_range)
        self._ex = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init_worker, initargs=(counter, workers)
        )
        # start the workers now, with SIGINT ignored: a child started with SIGINT ignored keeps it
        # ignored from its first instruction (Python installs KeyboardInterrupt only over the
        # default), so a Ctrl-C while a worker is still importing cannot break the pool
        in_main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
        try:
            for f in [self._ex.submit(_ready) for _ in range(workers)]:
                f.result()
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)

    def submit(self, job: Job) -> object:
        return self._ex.submit(fly_job, job)

    def finished(self, handles: list[object], timeout_s: float) -> list[tuple[object, Row]]:
        futs: list[Future[Row]] = [h for h in handles if isinstance(h, Future)]
        done, _ = wait(futs, timeout=timeout_s, return_when=FIRST_COMPLETED)
        return [(f, f.result()) for f in done]

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)


class RayPool:
    """Ray tasks of one CPU each; `address` None: a local Ray instance with `workers` CPUs."""

    def __init__(self, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError(
                "--ray needs Ray: pip install 'flightapp[ray]' (or: pip install ray)"
            ) from None
        self._ray = ray
        self._own = not ray.is_initialized()
        if self._own:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                kwargs["num_cpus"] = workers
                # Ray's raylet nices its workers by 15 (RAY_worker_niceness): on a shared host the
                # flights then get a few % of a core (measured 3 % at load 10). A cluster keeps its
                # own setting; the local instance runs them at the parent's priority.
                os.environ.setdefault("RAY_worker_niceness", "0")
            else:
                kwargs["address"] = address
            # the workers import flightapp from where the parent does
            path = os.pathsep.join(p for p in (os.environ.get("PYTHONPATH"), os.getcwd()) if p)
            kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": path}}
            ray.init(**kwargs)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(fly_job)

    def submit(self, job: Job) -> object:
        return self._remote.remote(job)

    def finished(self, handles: list[object], timeout_s: float) -> list[tuple[object, Row]]:
        if not handles:
            return []
        ready, _ = self._ray.wait(handles, num_returns=1, timeout=timeout_s)
        return [(r, self._ray.get(r)) for r in ready]

    def close(self) -> None:
        if self._own:
            self._ray.shutdown()


@dataclass(frozen=True, slots=True)
class RunResult:
    flown: int  # flights finished in this run
    skipped: int  # samples already in the results file
    total: int  # samples of the campaign (this run's size)
    interrupted: bool


Progress = Callable[[int, int], None]  # (done, total) after each finished flight


def jobs(campaign: Campaign, ids: list[int]) -> Iterator[Job]:
    spec = campaign.spec
    for k in ids:
        yield Job(
            campaign.mission_path,
            tuple(spec.set),
            draw(spec, k),
            spec.max_duration_s,
            campaign.digest,
        )


def run_campaign(
    campaign: Campaign,
    results: Path,
    pool: Pool,
    workers: int,
    samples: int | None = None,
    progress: Progress | None = None,
) -> RunResult:
    """Fly the samples 0..samples-1 (default: the campaign's) not yet in `results`."""
    total = campaign.spec.samples if samples is None else min(samples, campaign.spec.samples)
    rows = read_rows(results)
    done = done_ids(results, rows, campaign.digest)
    todo = [k for k in range(total) if k not in done]
    skipped = total - len(todo)
    queue = jobs(campaign, todo)
    running: list[object] = []
    flown = 0
    interrupted = False
    if progress is not None:
        progress(skipped, total)

    def refill() -> None:
        while not interrupted and len(running) < workers:
            job = next(queue, None)
            if job is None:
                return
            running.append(pool.submit(job))

    try:
        refill()
        while running:
            try:
                finished = pool.finished(running, POLL_S)
                for handle, row in finished:
                    rows.append(row)
                    running.remove(handle)
                    flown += 1
                if finished:
                    write_rows(results, rows)
                    if progress is not None:
                        progress(skipped + flown, total)
                refill()
            except KeyboardInterrupt:
                interrupted = True  # stop submitting; the running flights end by themselves
        if interrupted:
            write_rows(results, rows)  # a Ctrl-C may have landed inside a write
    finally:
        pool.close()
    return RunResult(flown, skipped, total, interrupted)


def default_workers() -> int:
    """The cores this process may run on."""
    return max(1, len(os.sched_getaffinity(0)))
