"""Write the supervisor's rule table into docs/safety.md from the code (flightapp.safety.supervisor).

.venv/bin/python tools/gen_safety_table.py        # rewrite the table
.venv/bin/python tools/gen_safety_table.py --check  # exit 1 if docs/safety.md is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

from flightapp.config import load_mission
from flightapp.config.limits import limits_from_mission
from flightapp.safety.supervisor import table_rows

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "safety.md"
MISSION = ROOT / "missions" / "paper_experiment.yaml"  # the debounces are the same for any mission
BEGIN, END = "<!-- rules:begin (tools/gen_safety_table.py) -->", "<!-- rules:end -->"


def table() -> str:
    lines = ["| rule | response | debounce | condition |", "|---|---|---|---|"]
    lim = limits_from_mission(load_mission(MISSION)).supervisor
    lines += [f"| `{r}` | {resp} | {deb} | {cond} |" for r, resp, deb, cond in table_rows(lim)]
    return "\n".join(lines)


def render(doc: str) -> str:
    head, _, rest = doc.partition(BEGIN)
    _, _, tail = rest.partition(END)
    return f"{head}{BEGIN}\n{table()}\n{END}{tail}"


def main() -> int:
    doc = DOC.read_text()
    new = render(doc)
    if "--check" in sys.argv:
        if new != doc:
            print(f"{DOC} is out of date: run tools/gen_safety_table.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
