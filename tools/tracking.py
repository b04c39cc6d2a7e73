"""How the bar tracks the take-off and landing references (issue 13, section 5), measured.

    PYTHONPATH=. .venv/bin/python tools/tracking.py [--missions hover.yaml paper_experiment.yaml]
        [--no-unknown] [--set PATH=VALUE ...]

Flies each mission in lockstep SITL (both vehicles on pymavlink: lockstep time needs it), in
process, once with the config's m_hat and once with `m_hat=unknown` (m_hat = 0), and prints from the
log's /control records: the max tracking error |bar - reference| during ASCEND and during LOWER,
the overshoot of the bar past the first plan pose (along the ascent), and the plan time after which
the error stays within 1 cm until the plan's reference next moves.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.sitl.flights import fly_sitl, tracking_figures  # noqa: E402

BOTH_PYMAVLINK = ["vehicles[0].link.backend=pymavlink", "vehicles[1].link.backend=pymavlink"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", default=["hover.yaml", "paper_experiment.yaml"])
    ap.add_argument("--no-unknown", action="store_true", help="skip the m_hat=unknown flights")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")
    a = ap.parse_args(argv)
    variants: list[tuple[str, list[str]]] = [("m_hat as configured", [])]
    if not a.no_unknown:
        variants.append(("m_hat=unknown", ["m_hat=unknown"]))
    for mission in a.missions:
        for name, extra in variants:
            with tempfile.TemporaryDirectory(prefix="tracking-") as tmp:
                t0 = time.monotonic()
                s = fly_sitl(mission, Path(tmp), [*BOTH_PYMAVLINK, *a.set, *extra])
                wall = time.monotonic() - t0
                ok = "completed" if s.completed else f"NOT completed ({s.abort_reason})"
                print(f"{mission:24s} {name:20s} {ok}, {wall:.0f} s wall")
                print(f"    {tracking_figures(s.log).row()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
