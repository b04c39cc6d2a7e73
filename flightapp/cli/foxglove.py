"""--foxglove [HOST:]PORT and --foxglove-rate, shared by `fly` and `replay` (docs/foxglove.md)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

LOOPBACK = ("127.0.0.1", "::1", "localhost")


def add_foxglove_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the flight's channels live over the Foxglove WebSocket protocol (default "
        "127.0.0.1:8765; PORT 0: one the OS chooses). Loopback unless HOST is given: the protocol "
        "has no authentication (docs/foxglove.md)",
    )
    p.add_argument(
        "--foxglove-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="rate of the 3D channels (scene, transforms, poses) in the log and live, in Hz of "
        "the flight's time (default 20)",
    )


def foxglove_rate(args: argparse.Namespace) -> float:
    """The rate asked for, or the default; raises FoxgloveError for one that is not > 0."""
    from flightapp.viz.foxglove_live import FoxgloveError
    from flightapp.viz.foxglove_log import DEFAULT_RATE_HZ

    rate = DEFAULT_RATE_HZ if args.foxglove_rate is None else args.foxglove_rate
    if not (math.isfinite(rate) and rate > 0):
        raise FoxgloveError(f"--foxglove-rate must be a finite HZ > 0, got {rate}")
    return float(rate)


def start_foxglove(args: argparse.Namespace, vehicle_ids: Sequence[str]) -> Any:
    """The live server of --foxglove (a viz.foxglove_live.LiveServer) with the channels of a flight
    of `vehicle_ids` declared, or None without it. Raises FoxgloveError for an address that does
    not parse or a server that cannot start."""
    if args.foxglove is None:
        return None
    from flightapp.viz.foxglove_live import LiveServer, parse_address
    from flightapp.viz.foxglove_log import channel_specs

    server = LiveServer(parse_address(args.foxglove), channel_specs(vehicle_ids))
    print(f"flightapp: Foxglove live on {server.url}", file=sys.stderr)
    if server.host not in LOOPBACK:
        print(
            f"flightapp: warning: {server.host} is not loopback: anyone who reaches port "
            f"{server.port} sees the flight (the protocol has no authentication)",
            file=sys.stderr,
        )
    return server
