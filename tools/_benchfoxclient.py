"""A Foxglove client for tools/bench_latency.py --foxglove-client process: the tests' protocol
client (tests/viz/wsclient.py) in a process of its own at nice 19, reading every channel of the
server on PORT from before the app's take-off until its stdin closes; then prints one JSON line,
{"received": N, "error": null | "..."}.

Why a process of its own at the lowest priority: a lab's Foxglove viewer runs on another machine,
so its decoding is not the flight host's CPU; on this 2-core host a client beside the app and the
bench's peer would otherwise take a core's share from them, and the comparison would measure the
client's CPU, not the server's effect on the control loop.

    python tools/_benchfoxclient.py PORT
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.viz.wsclient import FoxgloveClient  # noqa: E402  (the repository root on sys.path first)


def main(argv: list[str]) -> int:
    os.nice(19)
    client = FoxgloveClient(int(argv[0]), None, connect_within_s=60.0)
    client.start()
    sys.stdin.read()  # until the bench closes our stdin (after the flight)
    client.stop()
    err = None if client.error is None else repr(client.error)
    print(json.dumps({"received": len(client.received), "error": err}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
