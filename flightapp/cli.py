"""The `flightapp` command line: argparse with one subcommand per action.

Adding a subcommand (sim, fly, plot, ...): write `_add_<name>(sub)` that creates its parser with
`sub.add_parser(...)`, calls `add_mission_arguments(parser)` if it takes a mission, and sets
`parser.set_defaults(run=_run_<name>)`; register it in `_COMMANDS`. `_run_<name>(args) -> int` does
its heavy imports inside the function: `flightapp check` must start in well under a second, so this
module imports nothing beyond the standard library at import time.

Exit codes: 0 success (check: stable), 1 the check failed (not stable), 2 invalid input (bad
arguments, config or mission errors; messages on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """The positional MISSION file and the repeatable --set PATH=VALUE, shared by mission commands."""
    parser.add_argument("mission", metavar="MISSION.yaml", help="mission file (or a bare config file)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a config field before validation, e.g. bar.mass=2.0, vehicles[0].mass=2.5, "
        "vehicles.astec.mass=2.5 (VALUE is YAML; repeatable)",
    )


def _print_config_error(err: Exception) -> None:
    print(f"flightapp: {err}", file=sys.stderr)


# ------------------------------------------------------------------------------------------ check


def _add_check(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "check",
        help="certify the mission's equilibrium: gains, conditions, eigenvalues, verdict",
        description="Linearize the closed loop at the mission's equilibrium (sections V-VI) and report "
        "the stability certificate. Exit 0 stable, 1 not stable, 2 invalid input.",
    )
    add_mission_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (docs/check-json.md)")
    p.add_argument(
        "--required-margin",
        type=float,
        default=0.0,
        metavar="RATE",
        help="require every eigenvalue to have Re < -RATE [1/s] (default 0)",
    )
    p.set_defaults(run=_run_check)


def _run_check(args: argparse.Namespace) -> int:
    import math

    from flightapp.config import ConfigError, load_mission

    if not math.isfinite(args.required_margin) or args.required_margin < 0:
        print(f"flightapp: --required-margin must be a finite rate >= 0, got {args.required_margin}",
              file=sys.stderr)
        return EXIT_INVALID
    try:
        mission = load_mission(args.mission, args.overrides)
    except ConfigError as e:
        _print_config_error(e)
        return EXIT_INVALID
    try:
        gains = mission.gains()
    except (ValueError, ArithmeticError) as e:
        print(f"flightapp: {mission.path}: gains: cannot design per-vehicle gains: {e}", file=sys.stderr)
        return EXIT_INVALID

    from flightapp.core.analysis import analyze
    from flightapp.core.control import xi_star_saturated

    params, m_hat, sats = mission.system_params(), mission.m_hat(), mission.saturations()
    report = analyze(params, gains, m_hat, base=mission.base_gains(), required_margin=args.required_margin)
    failures: list[str] = []
    if sats.i_z is not None and xi_star_saturated(params, gains, m_hat, sats.i_z) is None:
        failures.append(
            f"no equilibrium: the integral saturation saturations.i_z = {sats.i_z:g} m s cannot "
            f"compensate the bar-mass error m - m_hat = {params.m - m_hat:g} kg (eq. 14/15)"
        )
    stable = report.stable and not failures
    if args.json:
        import json

        from flightapp.report.check import check_json

        obj = check_json(mission, gains, report, args.required_margin, failures)
        sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    else:
        from rich.console import Console

        from flightapp.report.check import render_check

        render_check(Console(file=sys.stdout), mission, gains, report, args.required_margin, failures)
    return EXIT_OK if stable else EXIT_FAILED


# ------------------------------------------------------------------------------------------- main

_COMMANDS: tuple[Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None], ...] = (
    _add_check,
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
