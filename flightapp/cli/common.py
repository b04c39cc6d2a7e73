"""What every subcommand shares: the exit codes, the mission arguments, loading a mission with its
errors reported (file, field, reason; exit 2), and checking a flight log's path."""

from __future__ import annotations

import argparse
import sys
from typing import Any

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """The positional MISSION file and the repeatable --set PATH=VALUE, shared by mission commands."""
    parser.add_argument(
        "mission", metavar="MISSION.yaml", help="mission file (or a bare config file)"
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a config field before validation, e.g. bar.mass=2.0, vehicles[0].mass=2.5, "
        "vehicles.astec.mass=2.5 (VALUE is YAML; repeatable)",
    )


def print_config_error(err: Exception) -> None:
    print(f"flightapp: {err}", file=sys.stderr)


def load_mission_arg(args: argparse.Namespace, with_gains: bool = True) -> Any:
    """The mission of a command, or None after printing why it is invalid (the caller exits 2).
    with_gains: also design the per-vehicle gains, which can fail on degenerate parameters."""
    from flightapp.config import ConfigError, load_mission

    try:
        mission = load_mission(args.mission, args.overrides)
        if with_gains:
            mission.gains()
    except ConfigError as e:
        print_config_error(e)
        return None
    except (ValueError, ArithmeticError) as e:
        print(f"flightapp: {args.mission}: {e}", file=sys.stderr)
        return None
    return mission


def launchable(mission: Any, *, sim: bool, auto_ports: bool, flight: bool = True) -> bool:
    """False after printing every reason `fly` refuses the mission before anything connects
    (runtime.launch.launch_issues: ports, the SITL layout, the certificate); the caller exits 2.
    flight: False for `flightapp sim` (the world alone: no link of ours to probe, no controller)."""
    from flightapp.config import ConfigError
    from flightapp.runtime.launch import launch_issues

    issues = launch_issues(mission, sim=sim, auto_ports=auto_ports, probe=flight, certify=flight)
    if issues:
        print_config_error(ConfigError(issues))
    return not issues


def existing_log(path: str) -> Any:
    """The flight log's Path, or None after saying it does not exist."""
    from pathlib import Path

    log_path = Path(path)
    if not log_path.is_file():
        print(f"flightapp: {log_path}: no such flight log", file=sys.stderr)
        return None
    return log_path
