"""`flightapp fly`, `sim`, `abort` and `monitor`: a flight, the SITL world alone, and the local control
socket of a running flight (heavy imports inside each function)."""

from __future__ import annotations

import argparse
import sys

from flightapp.cli.common import (
    EXIT_FAILED,
    EXIT_INVALID,
    EXIT_OK,
    add_mission_arguments,
    launchable,
    load_mission_arg,
)
from flightapp.cli.foxglove import add_foxglove_arguments, foxglove_rate, start_foxglove


def add_fly(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.add_argument(
        "--busy-poll",
        type=float,
        default=None,
        metavar="MS",
        help="poll the sockets instead of sleeping from MS milliseconds before each mocap frame "
        "is due until it arrives (real time only): a cycle that does not start from a sleeping "
        "CPU runs faster; costs about (MS + 0.5) ms of a core per frame (docs/runtime.md)",
    )
    add_foxglove_arguments(p)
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
    if args.busy_poll is not None and not args.busy_poll > 0:
        print(f"flightapp: --busy-poll must be > 0 ms, got {args.busy_poll}", file=sys.stderr)
        return EXIT_INVALID
    if args.rt_priority is not None:
        from flightapp.runtime.realtime import RealtimeError, check_priority

        try:
            check_priority(args.rt_priority)
        except RealtimeError as e:
            print(f"flightapp: {e}", file=sys.stderr)
            return EXIT_INVALID
    mission = load_mission_arg(args)
    if mission is None:
        return EXIT_INVALID
    if mission.plan is None:
        print(f"flightapp: {mission.path}: the mission has no plan to fly", file=sys.stderr)
        return EXIT_INVALID
    if not launchable(mission, sim=args.sim, auto_ports=args.auto_ports):
        return EXIT_INVALID
    from flightapp.runtime.app import RuntimeOptions
    from flightapp.runtime.ipc import default_socket_path
    from flightapp.runtime.launch import (
        FLIGHT_SWITCH_INTERVAL_S,
        LaunchError,
        LaunchOptions,
        run_flight,
    )
    from flightapp.viz.foxglove_live import FoxgloveError

    try:  # before any link opens: a bad address, rate or a taken port is refused here
        rate = foxglove_rate(args)
        live = start_foxglove(args, mission.vehicle_ids)
    except FoxgloveError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_INVALID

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
            foxglove=live,
            foxglove_rate_hz=rate,
        ),
        rt_priority=args.rt_priority,
        busy_poll_s=args.busy_poll * 1e-3 if args.busy_poll is not None else None,
        switch_interval_s=FLIGHT_SWITCH_INTERVAL_S,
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
        if live is not None:
            live.close()
    doc = summary.as_json()
    if args.summary:
        Path(args.summary).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    state = "COMPLETED" if summary.completed else f"NOT COMPLETED: {summary.abort_reason}"
    print(f"flightapp: {mission.name}: {state}; log {summary.log}", file=sys.stderr)
    return EXIT_OK if summary.completed else EXIT_FAILED


def add_sim(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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

    mission = load_mission_arg(args)
    if mission is None or not launchable(mission, sim=True, auto_ports=False, flight=False):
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


def add_abort(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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


def add_monitor(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
                snap = msg.get("snapshot") or msg.get("ended")  # ended: the final one
                if snap is None:
                    continue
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
                if "ended" in msg:
                    print(f"flight over: {snap['outcome']}: {snap['end_reason']}", flush=True)
                    return EXIT_OK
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
