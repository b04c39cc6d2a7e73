"""Per-record cost of the flight log's /control record on the control loop: build it, encode it.

    PYTHONPATH=$PWD python tools/bench_log_record.py [--against REV] [--cpu]

The same controller cycles for every variant (tests/log/test_control_record.py `cycles`: the paper's
controller on a noisy hover estimate); timeit, 15 repeats of 10 passes over the cycles, the median and
the minimum per record. `--against REV` also measures the record as the code at git revision REV
built and encoded it (its `_control_record` in flightapp/runtime/app.py and its
`FlightLogWriter.encode` in flightapp/log/flightlog.py), in the same process: the v1 dict and
json.dumps is `--against 680addf`. `--cpu` times the thread's CPU time instead of the wall clock (on
a contended host the wall clock counts the time others had the core).
"""

from __future__ import annotations

import argparse
import ast
import statistics
import subprocess
import sys
import time
import timeit
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _module_at(rev: str, path: str, name: str, only: str | None = None) -> types.ModuleType:
    """Module `path` as it was at `rev`; with `only`, just that function of it (and the imports it
    needs for its annotations are postponed: `from __future__ import annotations`)."""
    src = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    if only is not None:
        fn = next(
            n for n in ast.parse(src).body if isinstance(n, ast.FunctionDef) and n.name == only
        )
        body = ast.get_source_segment(src, fn)
        assert body is not None
        src = (
            "from __future__ import annotations\nfrom typing import Any\nimport numpy as np\n"
            + body
        )
    mod = types.ModuleType(name)
    sys.modules[name] = mod  # (dataclasses look their module up there)
    exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)  # (the project's own history)
    return mod


def _measure(name: str, f: Callable[[], object], n: int, timer: Callable[[], float]) -> None:
    per = [r / (10 * n) * 1e6 for r in timeit.repeat(f, number=10, repeat=15, timer=timer)]
    print(f"{name:32s} median {statistics.median(per):7.2f} us/record   min {min(per):7.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", metavar="REV", help="also measure the code at this git revision")
    ap.add_argument("--cpu", action="store_true", help="thread CPU time instead of the wall clock")
    ap.add_argument("--cycles", type=int, default=200)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from flightapp.log.flightlog import FlightLogWriter
    from flightapp.log.records import control_record as _control_record
    from tests.log.test_control_record import cycles

    cyc = cycles(args.cycles)
    timer = time.thread_time if args.cpu else time.perf_counter
    print(f"{len(cyc)} cycles, timer {timer.__name__}")
    variants: list[tuple[str, Callable[..., Any], Callable[[Any], bytes]]] = []
    if args.against:
        old_log = _module_at(args.against, "flightapp/log/flightlog.py", "old_flightlog")
        old_app = _module_at(
            args.against, "flightapp/runtime/app.py", "old_app", only="_control_record"
        )
        variants.append((args.against, old_app._control_record, old_log.FlightLogWriter.encode))
    variants.append(("this tree", _control_record, FlightLogWriter.encode))
    for label, build, encode in variants:
        recs = [build(*a) for a in cyc]

        def build_all(b: Callable[..., Any] = build) -> object:
            return [b(*a) for a in cyc]

        def encode_all(e: Callable[[Any], bytes] = encode, rs: list[Any] = recs) -> object:
            return [e(x) for x in rs]

        def both(b: Callable[..., Any] = build, e: Callable[[Any], bytes] = encode) -> object:
            return [e(b(*a)) for a in cyc]

        _measure(f"{label}: build", build_all, len(cyc), timer)
        _measure(f"{label}: encode", encode_all, len(cyc), timer)
        _measure(f"{label}: build + encode", both, len(cyc), timer)
        size = sum(len(encode(r)) for r in recs) / len(recs)
        print(f"{label}: {size:.0f} bytes of JSON per record")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
