"""`flightapp check` and `flightapp design`: the stability certificate, its numeric thresholds,
the robustness certificate and figures, and the gain design (heavy imports inside each function)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from flightapp.cli.common import (
    EXIT_FAILED,
    EXIT_INVALID,
    EXIT_OK,
    add_mission_arguments,
    load_mission_arg,
    print_config_error,
)


def add_check(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.add_argument(
        "--robust",
        nargs="+",
        default=None,
        metavar="NAME=SPEC",
        help="certify over a box of parameter errors, e.g. mass=10%% cable=0.05 m_hat=0..m "
        "(NAME: mass, mass.ID, cable, cable.ID, bar_mass, bar_J, m_hat; SPEC: P%%, +/-A, LO..HI)",
    )
    p.add_argument(
        "--robust-samples",
        type=int,
        default=10_000,
        metavar="N",
        help="random samples of the box (default 10000; plus its vertices and a local search)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random samples (default 0)")
    p.add_argument(
        "--plot",
        default=None,
        metavar="DIR",
        help="write the stability figures (PNG) into DIR: eigenvalues, stability regions, "
        "asymmetry map, root locus",
    )
    p.set_defaults(run=_run_check)


def _run_check(args: argparse.Namespace) -> int:
    import math

    from flightapp.config import ConfigError, load_mission

    if not math.isfinite(args.required_margin) or args.required_margin < 0:
        print(
            f"flightapp: --required-margin must be a finite rate >= 0, got {args.required_margin}",
            file=sys.stderr,
        )
        return EXIT_INVALID
    if args.plot is not None and not _plot_directory(args.plot):
        return EXIT_INVALID
    try:
        mission = load_mission(args.mission, args.overrides)
    except ConfigError as e:
        print_config_error(e)
        return EXIT_INVALID
    try:
        gains = mission.gains()
    except (ValueError, ArithmeticError) as e:
        print(
            f"flightapp: {mission.path}: gains: cannot design per-vehicle gains: {e}",
            file=sys.stderr,
        )
        return EXIT_INVALID

    from flightapp.core.analysis import analyze
    from flightapp.core.control import xi_star_saturated

    params, m_hat, sats = mission.system_params(), mission.m_hat(), mission.saturations()
    report = analyze(
        params, gains, m_hat, base=mission.base_gains(), required_margin=args.required_margin
    )
    failures: list[str] = []
    if sats.i_z is not None and xi_star_saturated(params, gains, m_hat, sats.i_z) is None:
        failures.append(
            f"no equilibrium: the integral saturation saturations.i_z = {sats.i_z:g} m s cannot "
            f"compensate the bar-mass error m - m_hat = {params.m - m_hat:g} kg (eq. 14/15)"
        )
    numeric = _numeric_thresholds(mission)
    robust = None
    if args.robust is not None:
        robust = _robust(args, mission, gains)
        if robust is None:
            return EXIT_INVALID
        if not robust.certified:
            failures.append(
                f"robustness: worst margin {robust.worst_margin:.3f} 1/s over the --robust box "
                f"(driven by {robust.driving_parameter}) is not < -{args.required_margin:g}"
            )
    stable = report.stable and not failures
    if args.json:
        import json

        from flightapp.report.check import check_json, robust_json

        obj = check_json(mission, gains, report, args.required_margin, failures, numeric)
        if robust is not None:
            obj["robust"] = robust_json(robust)
        sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    else:
        from rich.console import Console

        from flightapp.report.check import render_check

        console = Console(file=sys.stdout)
        render_check(console, mission, gains, report, args.required_margin, failures, numeric)
        if robust is not None:
            from flightapp.report.check import render_robust

            render_robust(console, robust)
    if args.plot is not None:
        from pathlib import Path

        from flightapp.report.stability_plots import write_check_figures

        for path in write_check_figures(Path(args.plot), mission, gains, report):
            print(f"wrote {path}", file=sys.stderr)
    return EXIT_OK if stable else EXIT_FAILED


def _robust(args: argparse.Namespace, mission: Any, gains: Any) -> Any:
    """The robustness certificate of --robust, or None after saying why the box is invalid."""
    from flightapp.core.robust import RobustSyntaxError, certify, parse_box

    if args.robust_samples < 0:
        print(
            f"flightapp: --robust-samples must be >= 0, got {args.robust_samples}", file=sys.stderr
        )
        return None
    params, m_hat = mission.system_params(), mission.m_hat()
    try:
        box = parse_box(args.robust, params, m_hat, mission.vehicle_ids)
    except RobustSyntaxError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return None
    return certify(params, gains, m_hat, box, args.robust_samples, args.seed, args.required_margin)


def _plot_directory(directory: str) -> bool:
    """Make the --plot directory before anything is printed; False after saying why it cannot be."""
    from pathlib import Path

    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"flightapp: --plot {directory}: cannot create the directory: {e}", file=sys.stderr)
        return False
    return True


def _numeric_thresholds(mission: Any) -> Any:
    """The thresholds by bisection on the 24 eigenvalues (None with explicit per-vehicle gains:
    there is no base gain to vary)."""
    from flightapp.core.thresholds import numeric_thresholds

    base = mission.base_gains()
    if base is None:
        return None
    return numeric_thresholds(mission.system_params(), base, mission.m_hat())


def add_design(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "design",
        help="choose the base gains for the mission's vehicles, bar and cables (docs/design.md)",
        description="Maximize the stability margin of the mission's equilibrium over the base gains "
        "(scipy differential evolution + Powell, seeded), with a damping floor, positive per-vehicle "
        "gains (eqs. 30, 33, 35), the plan moves' peak thrust and eq. 14 saturations, and the gain "
        "bounds of gains.bounds. Prints before and after. Exit 0 designed, 1 no feasible stable "
        "design found, 2 invalid input.",
    )
    add_mission_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--write",
        action="store_true",
        help="put the designed base gains into the config file's gains.base (comments kept)",
    )
    for flag, kind, default, meta, text in (
        ("--min-damping", float, 0.1, "ZETA", "damping-ratio floor of every mode (default 0.1)"),
        (
            "--max-thrust-fraction",
            float,
            1.0,
            "F",
            "peak force on the plan moves <= F x max thrust",
        ),
        ("--max-overshoot", float, 0.001, "M", "plan moves' overshoot past the target [m]"),
        ("--max-overshoot-deg", float, 0.05, "DEG", "turns' overshoot past the heading [deg]"),
        ("--seed", int, 0, "N", "seed of the global search (default 0)"),
        ("--maxiter", int, 40, "N", "generations of the global search (default 40)"),
        ("--popsize", int, 12, "N", "population per free gain (default 12)"),
        ("--local-maxfev", int, 1500, "N", "evaluations of the local refinement (default 1500)"),
    ):
        p.add_argument(flag, type=kind, default=default, metavar=meta, help=text)
    p.set_defaults(run=_run_design)


def _run_design(args: argparse.Namespace) -> int:
    import math
    import time

    if not (0.0 <= args.min_damping < 1.0):
        print(
            f"flightapp: --min-damping must be in [0, 1), got {args.min_damping}", file=sys.stderr
        )
        return EXIT_INVALID
    for flag in ("max_thrust_fraction", "max_overshoot", "max_overshoot_deg"):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v > 0):
            print(f"flightapp: --{flag.replace('_', '-')} must be > 0, got {v}", file=sys.stderr)
            return EXIT_INVALID
    if args.maxiter < 1 or args.popsize < 5 or args.local_maxfev < 1:
        print(
            "flightapp: --maxiter and --local-maxfev must be >= 1, --popsize >= 5", file=sys.stderr
        )
        return EXIT_INVALID
    mission = load_mission_arg(args)
    if mission is None:
        return EXIT_INVALID
    if args.write and mission.base_gains() is None:
        print(
            f"flightapp: {mission.config_path or mission.path}: --write puts gains.base; this config "
            "has gains.per_vehicle",
            file=sys.stderr,
        )
        return EXIT_INVALID
    from dataclasses import replace

    from flightapp.core.design import design, evaluate
    from flightapp.report.design import (
        design_json,
        design_problem,
        ok,
        render_design,
        rounded,
        write_base_gains,
    )

    problem = replace(
        design_problem(
            mission,
            args.min_damping,
            args.max_thrust_fraction,
            args.seed,
            args.maxiter,
            args.popsize,
            args.max_overshoot,
            args.max_overshoot_deg,
        ),
        local_maxfev=args.local_maxfev,
    )
    t0 = time.perf_counter()
    result = design(problem)
    # what is reported (and written) is what will be flown: the gains as written to the file
    result = replace(result, after=evaluate(problem, [rounded(result.after.base)])[0])
    seconds = time.perf_counter() - t0
    written = None
    if args.write and ok(result):
        written = mission.config_path or mission.path
        try:
            write_base_gains(written, result.after.base)
        except ValueError as e:
            print(f"flightapp: {e}", file=sys.stderr)
            return EXIT_INVALID
    if args.json:
        import json

        obj = design_json(mission, problem, result, seconds, written)
        sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    else:
        from rich.console import Console

        render_design(Console(file=sys.stdout), mission, problem, result, seconds)
        if written is not None:
            print(f"written to {written}")
        elif args.write:
            print("not written: no feasible stable design")
    return EXIT_OK if ok(result) else EXIT_FAILED
