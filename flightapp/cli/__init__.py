"""The `flightapp` command line: argparse with one subcommand per action.

Adding a subcommand (sim, fly, plot, ...): write `add_<name>(sub)` that creates its parser with
`sub.add_parser(...)`, calls `add_mission_arguments(parser)` if it takes a mission, and sets
`parser.set_defaults(run=_run_<name>)`; put it in its command group's module (gains.py, flight.py, logs.py, mocap.py) and register it in
`_COMMANDS`. `_run_<name>(args) -> int` does
its heavy imports inside the function: `flightapp check` must start in well under a second, so this
module imports nothing beyond the standard library at import time.

Exit codes: 0 success (check: stable), 1 the check failed (not stable), 2 invalid input (bad
arguments, config or mission errors; messages on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from flightapp.cli.campaign import add_campaign
from flightapp.cli.common import EXIT_FAILED, EXIT_INVALID, EXIT_OK
from flightapp.cli.flight import add_abort, add_fly, add_monitor, add_sim
from flightapp.cli.gains import add_check, add_design
from flightapp.cli.logs import add_calibrate, add_plot, add_replay, add_report
from flightapp.cli.mocap import add_mocap

__all__ = ["EXIT_FAILED", "EXIT_INVALID", "EXIT_OK", "build_parser", "main"]

_COMMANDS: tuple[Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None], ...] = (
    add_check,
    add_fly,
    add_sim,
    add_plot,
    add_abort,
    add_monitor,
    add_replay,
    add_report,
    add_mocap,
    add_calibrate,
    add_design,
    add_campaign,
)


def build_parser() -> argparse.ArgumentParser:
    from flightapp import __version__

    parser = argparse.ArgumentParser(
        prog="flightapp",
        description="Two heterogeneous multirotors carrying a slung bar: check, simulate, fly.",
    )
    parser.add_argument("--version", action="version", version=f"flightapp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (console script `flightapp`). Returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help/--version (0) or a usage error (2)
        return int(e.code) if isinstance(e.code, int) else EXIT_INVALID
    run: Callable[[argparse.Namespace], int] = args.run
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
