"""`flightapp campaign CAMPAIGN.yaml` (fly a campaign of SITL flights) and
`flightapp campaign report RESULTS -o DIR` (docs/campaigns.md)."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from flightapp.cli.common import EXIT_FAILED, EXIT_INVALID, EXIT_OK, print_config_error

EXIT_INTERRUPTED = 130  # the shell's code for a run ended by SIGINT


def add_campaign(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "campaign",
        help="fly a campaign of SITL flights with varied parameters; or report on its results",
        description="flightapp campaign CAMPAIGN.yaml [-o RESULTS]: fly every sample of the campaign "
        "(one lockstep SITL flight each) not yet in RESULTS (.parquet, or .csv), on a local process "
        "pool or Ray. A rerun resumes. Ctrl-C stops cleanly, keeping what is done (exit 130). "
        "flightapp campaign report RESULTS -o DIR: the Markdown report and its PNGs. "
        "See docs/campaigns.md.",
    )
    p.add_argument("campaign", metavar="CAMPAIGN.yaml|report", help="a campaign file, or 'report'")
    p.add_argument(
        "results", nargs="?", default=None, metavar="RESULTS", help="report only: the results file"
    )
    p.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="PATH",
        help="campaign: the results file (default NAME.parquet, or NAME.csv without "
        "pyarrow); report: the output directory",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="flights at a time (default: the cores of this machine)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run on a Ray cluster at ADDRESS (without one: a local Ray instance); "
        "needs flightapp[ray]",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=None,
        metavar="N",
        help="fly only samples 0..N-1 of the campaign (they are the same samples)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=_run_campaign)


def _run_campaign(args: argparse.Namespace) -> int:
    if args.campaign == "report":
        return _run_report(args)
    if args.results is not None:
        print(
            f"flightapp: campaign: unexpected argument {args.results!r} (results go to -o)",
            file=sys.stderr,
        )
        return EXIT_INVALID
    for name in ("workers", "samples"):
        v = getattr(args, name)
        if v is not None and v < 1:
            print(f"flightapp: campaign: --{name} must be at least 1, got {v}", file=sys.stderr)
            return EXIT_INVALID

    from flightapp.campaign.results import (
        default_results_path,
        done_ids,
        parquet_available,
        read_rows,
    )
    from flightapp.campaign.runner import LocalPool, Pool, RayPool, default_workers, run_campaign
    from flightapp.campaign.spec import load_campaign
    from flightapp.config import ConfigError

    try:
        campaign = load_campaign(args.campaign)
    except ConfigError as e:
        print_config_error(e)
        return EXIT_INVALID
    out = Path(args.output) if args.output else default_results_path(campaign.spec.name)
    if out.suffix == ".parquet" and not parquet_available():
        print(
            f"flightapp: {out}: Parquet needs pyarrow (pip install pyarrow), or use a .csv",
            file=sys.stderr,
        )
        return EXIT_INVALID
    try:  # a results file of another campaign is refused before any worker starts
        done_ids(out, read_rows(out), campaign.digest)
    except ConfigError as e:
        print_config_error(e)
        return EXIT_INVALID
    workers = args.workers or default_workers()
    pool: Pool
    try:
        pool = RayPool(workers, args.ray or None) if args.ray is not None else LocalPool(workers)
    except RuntimeError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    where = "Ray" if args.ray is not None else f"{workers} local workers"
    print(f"campaign {campaign.spec.name}: {out} ({where})", file=sys.stderr)
    # SIGTERM (a batch scheduler, `kill`) stops as Ctrl-C does; a job started with `&` from a
    # script has SIGINT ignored (POSIX), so SIGTERM is its only clean stop
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with _progress_bar(not args.no_progress) as progress:
            result = run_campaign(campaign, out, pool, workers, args.samples, progress)
    except ConfigError as e:  # a results file of another campaign
        print_config_error(e)
        return EXIT_INVALID
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(
        f"campaign {campaign.spec.name}: {result.flown} flown, {result.skipped} already done, "
        f"{result.total} in all -> {out}"
        + (" (interrupted: rerun to resume)" if result.interrupted else ""),
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED if result.interrupted else EXIT_OK


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


class _progress_bar:
    """A rich progress bar on stderr: done/total, flights per hour, time left."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> Any:
        if not self.enabled:
            return None
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("flights"),
            BarColumn(),
            MofNCompleteColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
        )
        self._bar.start()
        self._task = None
        return self._update

    def _update(self, done: int, total: int) -> None:
        if self._task is None:
            # the rate counts this run's flights only, not the resumed ones
            self._task = self._bar.add_task("flights", total=total, completed=done, rate="")
            return
        self._bar.update(self._task, completed=done)
        speed = self._bar.tasks[0].speed
        self._bar.update(self._task, rate="" if speed is None else f"{3600 * speed:.0f}/h")

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()


def _run_report(args: argparse.Namespace) -> int:
    if args.results is None or args.output is None:
        print(
            "flightapp: campaign report RESULTS -o DIR: give the results file and -o DIR",
            file=sys.stderr,
        )
        return EXIT_INVALID
    from flightapp.campaign.report import write_report
    from flightapp.campaign.results import read_rows
    from flightapp.config import ConfigError

    results = Path(args.results)
    if not results.is_file():
        print(f"flightapp: {results}: no such results file", file=sys.stderr)
        return EXIT_INVALID
    try:
        rows = read_rows(results)
    except ConfigError as e:
        print_config_error(e)
        return EXIT_INVALID
    if not rows:
        print(f"flightapp: {results}: no flights in it", file=sys.stderr)
        return EXIT_FAILED
    md = write_report(rows, Path(args.output), f"Campaign report: {results.name}")
    print(f"report: {md}", file=sys.stderr)
    return EXIT_OK
