"""`flightapp plot`, `replay`, `report` and `calibrate`: what is read back from a flight log (heavy
imports inside each function)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from flightapp.cli.common import (
    EXIT_FAILED,
    EXIT_INVALID,
    EXIT_OK,
    add_mission_arguments,
    existing_log,
    load_mission_arg,
)
from flightapp.cli.foxglove import add_foxglove_arguments, foxglove_rate, start_foxglove


def add_plot(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plot",
        help="draw the panels of the paper's Fig. 5 from a flight log",
        description="Plot a flight log (.mcap): bar position and attitude, each vehicle's "
        "position and control input, the integral terms and the estimated tensions.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("-o", "--output", default=None, metavar="FIG.png", help="default: LOG with .png")
    p.set_defaults(run=_run_plot)


def _write_from_log(
    args: argparse.Namespace,
    suffix: str,
    write: Callable[[Path, Path], object],
    errors: tuple[type[Exception], ...] = (ValueError,),
) -> int:
    """`plot` and `report`: LOG -> the output file (default: LOG with `suffix`), its path printed."""
    log_path = existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    out = Path(args.output) if args.output else log_path.with_suffix(suffix)
    try:
        write(log_path, out)
    except errors as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    print(out)
    return EXIT_OK


def _run_plot(args: argparse.Namespace) -> int:
    from flightapp.report.plot import plot_flight

    return _write_from_log(args, ".png", plot_flight)


def add_replay(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="play a flight log through the dashboard (space pause, + / - speed)",
        description="Replay a recorded flight (.mcap) in the operator dashboard: its /control and "
        "/event records become the snapshots the dashboard shows. Keys: space pause, + / - speed, "
        "left / right 10 s, q quit.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument(
        "--speed", type=float, default=1.0, metavar="K", help="K x real time (default 1)"
    )
    add_foxglove_arguments(p)  # with --foxglove: served live instead of the dashboard
    p.set_defaults(run=_run_replay)


def _run_replay(args: argparse.Namespace) -> int:
    import math

    log_path = existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    if not (math.isfinite(args.speed) and args.speed > 0):
        print(f"flightapp: --speed must be a finite K > 0, got {args.speed}", file=sys.stderr)
        return EXIT_INVALID
    if args.foxglove is not None:
        return _replay_foxglove(args, log_path)
    if not sys.stdout.isatty():
        print("flightapp replay: needs a terminal (the dashboard)", file=sys.stderr)
        return EXIT_INVALID
    from flightapp.tui.app import DashboardApp
    from flightapp.tui.replay import ReplayLog, ReplaySource

    try:
        log = ReplayLog(log_path)
    except (ValueError, OSError) as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    app = DashboardApp(ReplaySource(log, speed=args.speed), title=f"replay {log_path.name}")
    code = app.run()
    return EXIT_OK if code is None else code


def _replay_foxglove(args: argparse.Namespace, log_path: Path) -> int:
    """The log served live (headless): waits for a client's subscription, plays at --speed, ends
    with the log. Exit 2 for a log it cannot serve (named reason)."""
    from flightapp.log.flightlog import LogFormatError
    from flightapp.viz.foxglove_live import FoxgloveError, log_geometry, replay_log

    try:
        rate = foxglove_rate(args)
        server = start_foxglove(args, log_geometry(log_path).vehicle_ids)
    except FoxgloveError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    try:
        print("flightapp: waiting for a client to subscribe (Ctrl-C to stop)", file=sys.stderr)
        n = replay_log(log_path, server, speed=args.speed, rate_hz=rate, wait_for_client=math.inf)
    except (FoxgloveError, LogFormatError, OSError) as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        server.close()
    print(f"flightapp: {log_path.name}: {n} records served", file=sys.stderr)
    return EXIT_OK


def add_report(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "report",
        help="write a Markdown report of a flight log (summary, events, Fig. 5 plot)",
        description="Write a short Markdown report of a flight log: the summary figures, the "
        "events, and the paper's Fig. 5 panels as a PNG beside the report.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument(
        "-o", "--output", default=None, metavar="REPORT.md", help="default: LOG with .md"
    )
    p.set_defaults(run=_run_report)


def _run_report(args: argparse.Namespace) -> int:
    from flightapp.report.markdown import write_report

    return _write_from_log(args, ".md", write_report, (ValueError, OSError))


def add_calibrate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit each vehicle's thrust model from a hover flight log (optionally write it back)",
        description="From the steady windows of a flight log, the force each vehicle produced "
        "(Newton on the vehicle, with the cable tension while the bar is carried) against the throttle "
        "sent: a least-squares fit of F = F_max ((1 - a) t + a t^2). With one load level only F_max is "
        "fitted, at the configured curve. --write rewrites the vehicles' thrust lines of the config.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    add_mission_arguments(p)
    p.add_argument(
        "--write", action="store_true", help="write the result into the mission's config file"
    )
    p.set_defaults(run=_run_calibrate)


def _run_calibrate(args: argparse.Namespace) -> int:

    from flightapp.field.calibrate import calibrate, write_back

    mission = load_mission_arg(args, with_gains=False)
    if mission is None:
        return EXIT_INVALID
    log_path = existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    tms = mission.thrust_models()
    try:
        results = calibrate(
            mission.system_params(), mission.vehicle_ids, log_path, (tms[0].curve, tms[1].curve)
        )
    except ValueError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_FAILED
    for cal, tm in zip(results, tms, strict=True):
        pts = ", ".join(
            f"{p.phase}: t {p.throttle:.3f} -> {p.force_n:.1f} N ({p.samples})" for p in cal.points
        )
        what = "F_max and curve" if cal.fitted_curve else "F_max (one load level: curve kept)"
        print(
            f"{cal.vehicle_id}: max_thrust_n {tm.max_thrust:.2f} -> {cal.max_thrust_n:.2f}, curve {tm.curve:.3f} -> "
            f"{cal.curve:.3f} ({what}; rms {cal.residual_rms_n:.2f} N; {pts})"
        )
    if args.write:
        target = mission.config_path or mission.path
        try:
            write_back(target, results)
        except ValueError as e:
            print(f"flightapp: {e}", file=sys.stderr)
            return EXIT_FAILED
        print(f"written to {target}")
    return EXIT_OK
