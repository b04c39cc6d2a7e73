"""`flightapp mocap`: the live view of the mission's mocap stream (heavy imports inside)."""

from __future__ import annotations

import argparse

from flightapp.cli.common import (
    EXIT_INVALID,
    add_mission_arguments,
    load_mission_arg,
)


def add_mocap(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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

    mission = load_mission_arg(args, with_gains=False)
    if mission is None:
        return EXIT_INVALID
    return run_liveview(mission, args, sim_mocap_world)
