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


def _print_config_error(err: Exception) -> None:
    print(f"flightapp: {err}", file=sys.stderr)


def _load_mission(args: argparse.Namespace, with_gains: bool = True) -> Any:
    """The mission of a command, or None after printing why it is invalid (the caller exits 2).
    with_gains: also design the per-vehicle gains, which can fail on degenerate parameters."""
    from flightapp.config import ConfigError, load_mission

    try:
        mission = load_mission(args.mission, args.overrides)
        if with_gains:
            mission.gains()
    except ConfigError as e:
        _print_config_error(e)
        return None
    except (ValueError, ArithmeticError) as e:
        print(f"flightapp: {args.mission}: {e}", file=sys.stderr)
        return None
    return mission


def _existing_log(path: str) -> Any:
    """The flight log's Path, or None after saying it does not exist."""
    from pathlib import Path

    log_path = Path(path)
    if not log_path.is_file():
        print(f"flightapp: {log_path}: no such flight log", file=sys.stderr)
        return None
    return log_path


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
        _print_config_error(e)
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


# -------------------------------------------------------------------------------------------- fly


def _add_fly(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "fly",
        help="fly the mission: connect, preflight, arm, take off with the bar, the plan, land",
        description="Fly the mission. With --sim, start the built-in SITL world (physics, mock PX4 / "
        "ArduPilot autopilots speaking MAVLink, mocap emitter) and fly in it; without it, connect to "
        "the endpoints the mission names. Exit 0 when the mission completed, 1 when it did not "
        "(aborted: see the summary), 2 on invalid input.",
    )
    add_mission_arguments(p)
    p.add_argument("--sim", action="store_true", help="fly in the built-in SITL world")
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="K",
        help="SITL only: K x real time on lockstep virtual time (default: the mission's sim.speed, 1)",
    )
    p.add_argument(
        "--no-tui",
        action="store_true",
        help="run headless (progress on stderr); the default on a terminal is the operator "
        "dashboard in its own process (docs/dashboard.md)",
    )
    p.add_argument(
        "--summary", metavar="FILE", default=None, help="write the JSON flight summary here"
    )
    p.add_argument(
        "--log-dir", metavar="DIR", default="runs", help="where the flight log goes (default runs/)"
    )
    p.add_argument(
        "--yes", action="store_true", help="SITL only: skip the operator's take-off confirmation"
    )
    p.add_argument(
        "--auto-ports",
        action="store_true",
        help="SITL only: OS-chosen free ports instead of PX4's SITL layout (parallel runs)",
    )
    p.add_argument(
        "--max-duration",
        type=float,
        default=None,
        metavar="S",
        help="abort (autopilots land) after S seconds of flight time",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="run the flight under SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE or an rtprio "
        "limit): the control loop's tail latency then does not depend on other processes "
        "(docs/runtime.md)",
    )
    p.set_defaults(run=_run_fly)


def _run_fly(args: argparse.Namespace) -> int:
    import json
    import logging
    from pathlib import Path

    if not args.sim and (args.yes or args.auto_ports or args.speed is not None):
        print("flightapp: --yes, --auto-ports and --speed are for --sim only", file=sys.stderr)
        return EXIT_INVALID
    if args.speed is not None and not args.speed > 0:
        print(f"flightapp: --speed must be > 0, got {args.speed}", file=sys.stderr)
        return EXIT_INVALID
    if args.rt_priority is not None:
        from flightapp.runtime.realtime import RealtimeError, check_priority

        try:
            check_priority(args.rt_priority)
        except RealtimeError as e:
            print(f"flightapp: {e}", file=sys.stderr)
            return EXIT_INVALID
    mission = _load_mission(args)
    if mission is None:
        return EXIT_INVALID
    if mission.plan is None:
        print(f"flightapp: {mission.path}: the mission has no plan to fly", file=sys.stderr)
        return EXIT_INVALID
    from flightapp.runtime.app import RuntimeOptions
    from flightapp.runtime.ipc import default_socket_path
    from flightapp.runtime.launch import LaunchError, LaunchOptions, run_flight

    sock = default_socket_path(mission.name)
    dashboard = None
    if not args.no_tui and sys.stdout.isatty() and sys.stdin.isatty():
        # The dashboard is a separate process on the terminal (flightapp.tui.spawn): its rendering
        # never shares the flight's event loop, and if it dies the flight goes on headless.
        import time

        from flightapp.tui.spawn import DashboardProcess

        text_log = Path(args.log_dir) / f"{time.strftime('%Y%m%d-%H%M%S')}-{mission.name}.log"
        text_log.parent.mkdir(parents=True, exist_ok=True)
        dashboard = DashboardProcess(sock, text_log)
        try:
            dashboard.start()
        except OSError as e:
            print(f"flightapp: cannot start the dashboard ({e}): headless", file=sys.stderr)
            dashboard = None
    if dashboard is not None:
        logging.basicConfig(
            level=logging.INFO,
            format="%(asctime)s %(name)s %(levelname)s %(message)s",
            filename=str(dashboard.text_log),
        )
    else:
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    for noisy in ("flightapp.sim",):
        logging.getLogger(noisy).setLevel(logging.WARNING)

    opts = LaunchOptions(
        sim=args.sim,
        speed=args.speed,
        auto_ports=args.auto_ports,
        log_dir=Path(args.log_dir),
        runtime=RuntimeOptions(
            assume_yes=args.yes,
            max_duration_s=args.max_duration,
            control_socket=sock,
            confirm_via_inbox=dashboard is not None,
        ),
        rt_priority=args.rt_priority,
    )
    try:
        summary = run_flight(mission, opts)
    except LaunchError as e:
        if dashboard is not None:
            dashboard.finish(terminate=True)
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    finally:
        if dashboard is not None:
            dashboard.finish()  # the operator reads the end on the dashboard, then quits it
    doc = summary.as_json()
    if args.summary:
        Path(args.summary).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    state = "COMPLETED" if summary.completed else f"NOT COMPLETED: {summary.abort_reason}"
    print(f"flightapp: {mission.name}: {state}; log {summary.log}", file=sys.stderr)
    return EXIT_OK if summary.completed else EXIT_FAILED


# -------------------------------------------------------------------------------------------- sim


def _add_sim(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim",
        help="run the SITL world alone (mock autopilots on MAVLink, mocap emitter) until Ctrl-C",
        description="Run the built-in SITL world for the mission and print its endpoints, so that "
        "flightapp fly (without --sim), MAVSDK, pymavlink scripts or a ground station can connect.",
    )
    add_mission_arguments(p)
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="K",
        help="K x real time on lockstep virtual time (only for clients that follow it)",
    )
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds"
    )
    p.add_argument(
        "--outcome",
        default=None,
        metavar="FILE.json",
        help="at the end, write the world's ground truth (armed, on the ground, touchdown speeds)",
    )
    p.set_defaults(run=_run_sim)


def _run_sim(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import json
    from pathlib import Path

    mission = _load_mission(args)
    if mission is None:
        return EXIT_INVALID
    simc = mission.config.sim
    speed = args.speed if args.speed is not None else simc.speed
    if not speed > 0:
        print(f"flightapp: --speed must be > 0, got {speed}", file=sys.stderr)
        return EXIT_INVALID

    from flightapp.clock import Clock, WallClock
    from flightapp.sim.world import SimWorld, mission_api_ports

    ending: list[dict[str, object]] = []

    async def main() -> None:
        clock: Clock
        if speed != 1.0:
            from flightapp.sim.lockstep import LoopClock

            clock = LoopClock(speed)
        else:
            clock = WallClock()
        world = SimWorld(mission, clock, api_ports=mission_api_ports(mission))
        task = asyncio.create_task(world.run())
        await world.ready.wait()
        flav = tuple(v.link.flavour for v in mission.config.vehicles)
        print(f"flightapp sim: {mission.name} at {speed:g}x real time; endpoints:", flush=True)
        for line in world.endpoints().describe(mission.vehicle_ids, (flav[0], flav[1])):
            print(f"  {line}", flush=True)
        try:
            if args.duration is not None:
                await clock.sleep(args.duration)
            else:
                await asyncio.Event().wait()
        finally:
            # written after the loop; times relative to the world's start, which is given on
            # its clock (monotonic at real time) so that another process can line events up
            ending.append({**world.outcome(world.t_start).as_json(), "clock_start": world.t_start})
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    try:
        if speed != 1.0:
            from flightapp.sim.lockstep import LockstepEventLoop

            with asyncio.Runner(loop_factory=lambda: LockstepEventLoop(speed)) as runner:
                runner.run(main())
        else:
            asyncio.run(main())
    except KeyboardInterrupt:
        print("flightapp sim: stopped", file=sys.stderr)
    except OSError as e:
        print(f"flightapp sim: {e}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if args.outcome and ending:
            Path(args.outcome).write_text(json.dumps(ending[0], indent=2) + "\n")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- plot


def _add_plot(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plot",
        help="draw the panels of the paper's Fig. 5 from a flight log",
        description="Plot a flight log (.mcap): bar position and attitude, each vehicle's "
        "position and control input, the integral terms and the estimated tensions.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("-o", "--output", default=None, metavar="FIG.png", help="default: LOG with .png")
    p.set_defaults(run=_run_plot)


def _run_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flightapp.report.plot import plot_flight

    log_path = _existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    out = Path(args.output) if args.output else log_path.with_suffix(".png")
    try:
        plot_flight(log_path, out)
    except ValueError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    print(out)
    return EXIT_OK


# ----------------------------------------------------------------------------- abort / monitor


def _add_abort(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "abort",
        help="abort the running flight (local IPC): both autopilots land now",
        description="Send abort to a flight running on this machine, through its control "
        "socket (no network port). Exit 0 when the flight accepted it.",
    )
    p.add_argument(
        "--socket",
        default=None,
        metavar="PATH",
        help="the flight's control socket (default: the only running flight)",
    )
    p.set_defaults(run=_run_abort)


def _find_socket(path: str | None) -> tuple[object | None, str]:
    from pathlib import Path

    from flightapp.runtime.ipc import running_flights

    if path is not None:
        return Path(path), ""
    found = running_flights()
    if not found:
        return None, "no flight is running on this machine (no control socket)"
    if len(found) > 1:
        return None, "several flights are running; choose one with --socket: " + ", ".join(
            map(str, found)
        )
    return found[0], ""


def _run_abort(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    from flightapp.runtime.ipc import send_command

    path, why = _find_socket(args.socket)
    if path is None:
        print(f"flightapp abort: {why}", file=sys.stderr)
        return EXIT_FAILED
    assert isinstance(path, Path)

    async def go() -> dict[str, object]:
        async with asyncio.timeout(5.0):
            return await send_command(path, "abort", role="abort")

    try:
        ack = asyncio.run(go())
    except (OSError, TimeoutError) as e:
        print(f"flightapp abort: {path}: {e}", file=sys.stderr)
        return EXIT_FAILED
    ok = bool(ack.get("accepted"))
    print(
        f"flightapp abort: {'accepted' if ok else 'refused: ' + str(ack.get('why') or ack.get('error'))}"
    )
    return EXIT_OK if ok else EXIT_FAILED


def _add_monitor(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "monitor",
        help="watch a running flight: the dashboard (read-only, abort allowed; --operator: all)",
        description="Attach to a flight running on this machine through its control socket. On a "
        "terminal: the dashboard (docs/dashboard.md); otherwise one line per snapshot.",
    )
    p.add_argument("--socket", default=None, metavar="PATH")
    p.add_argument("--once", action="store_true", help="print one snapshot as JSON and exit")
    p.add_argument(
        "--operator",
        action="store_true",
        help="operator role: confirm take-off, hold/resume, land, abort (default: read-only, "
        "abort only)",
    )
    p.add_argument(
        "--plain", action="store_true", help="one line per snapshot instead of the dashboard"
    )
    p.set_defaults(run=_run_monitor)


def _run_monitor(args: argparse.Namespace) -> int:
    import asyncio
    import json
    from pathlib import Path

    path, why = _find_socket(args.socket)
    if path is None:
        print(f"flightapp monitor: {why}", file=sys.stderr)
        return EXIT_FAILED
    assert isinstance(path, Path)

    if not args.once and not args.plain and sys.stdout.isatty():
        from flightapp.tui.app import DashboardApp
        from flightapp.tui.source import SocketSource

        role = "operator" if args.operator else "monitor"
        app = DashboardApp(SocketSource(path, role), title=f"flightapp monitor {path.name}")
        code = app.run()
        return EXIT_OK if code is None else code

    async def go() -> int:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 22)
        writer.write(b'{"hello": "monitor", "version": 1}\n')
        await writer.drain()
        try:
            while line := await reader.readline():
                msg = json.loads(line)
                if "snapshot" not in msg:
                    continue
                snap = msg["snapshot"]
                if args.once:
                    print(json.dumps(snap))
                    return EXIT_OK
                err = snap.get("position_error_m")
                print(
                    f"[{snap['t']:7.2f}] {snap['safety_state']:7s} phase {snap['phase']:8s} "
                    f"err {'-' if err is None else f'{100 * err:5.1f} cm'}  "
                    + "  ".join(
                        f"{v['vehicle_id']}: {v['mode']}{' ARMED' if v['armed'] else ''}"
                        for v in snap["vehicles"]
                    ),
                    flush=True,
                )
                if snap.get("done"):
                    return EXIT_OK
        finally:
            writer.close()
        return EXIT_OK

    try:
        return asyncio.run(go())
    except (OSError, ValueError) as e:
        print(f"flightapp monitor: {path}: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_OK


# ----------------------------------------------------------------------------- replay / report


def _add_replay(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.set_defaults(run=_run_replay)


def _run_replay(args: argparse.Namespace) -> int:
    import math

    log_path = _existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    if not (math.isfinite(args.speed) and args.speed > 0):
        print(f"flightapp: --speed must be a finite K > 0, got {args.speed}", file=sys.stderr)
        return EXIT_INVALID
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


def _add_report(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    from pathlib import Path

    from flightapp.report.markdown import write_report

    log_path = _existing_log(args.log)
    if log_path is None:
        return EXIT_INVALID
    out = Path(args.output) if args.output else log_path.with_suffix(".md")
    try:
        write_report(log_path, out)
    except (ValueError, OSError) as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID
    print(out)
    return EXIT_OK


# ------------------------------------------------------------------------------------------ mocap


def _add_mocap(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "mocap",
        help="live view of the mission's motion-capture stream (until Ctrl-C)",
        description="Per body: pose, rate, latency, dropouts; bar tilt and each vehicle's distance to "
        "its attachment point vs its cable. Exit 0 frames seen, 1 none, 2 invalid.",
    )
    add_mission_arguments(p)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--sim",
        action="store_true",
        help="start the SITL world as `flightapp fly --sim` does and view its stream through the "
        "configured system's emulator and adapter",
    )
    p.add_argument("--port", type=int, default=None, help="override the local UDP port")
    p.add_argument("--no-tui", action="store_true", help="plain text once a second")
    p.set_defaults(run=_run_mocap)


def _run_mocap(args: argparse.Namespace) -> int:
    from flightapp.mocap.liveview import run_liveview
    from flightapp.runtime.launch import sim_mocap_world

    mission = _load_mission(args, with_gains=False)
    if mission is None:
        return EXIT_INVALID
    return run_liveview(mission, args, sim_mocap_world)


# -------------------------------------------------------------------------------------- calibrate


def _add_calibrate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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

    mission = _load_mission(args, with_gains=False)
    if mission is None:
        return EXIT_INVALID
    log_path = _existing_log(args.log)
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


# ----------------------------------------------------------------------------------------- design


def _add_design(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    mission = _load_mission(args)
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


# ------------------------------------------------------------------------------------------- main

_COMMANDS: tuple[Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None], ...] = (
    _add_check,
    _add_fly,
    _add_sim,
    _add_plot,
    _add_abort,
    _add_monitor,
    _add_replay,
    _add_report,
    _add_mocap,
    _add_calibrate,
    _add_design,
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
