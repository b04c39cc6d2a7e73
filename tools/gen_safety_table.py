"""Write the supervisor's rule table into docs/safety.md from the code (flightapp.safety.supervisor).

.venv/bin/python tools/gen_safety_table.py        # rewrite the table
.venv/bin/python tools/gen_safety_table.py --check  # exit 1 if docs/safety.md is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

from flightapp.safety.supervisor import table_rows

DOC = Path(__file__).resolve().parents[1] / "docs" / "safety.md"
BEGIN, END = "<!-- rules:begin (tools/gen_safety_table.py) -->", "<!-- rules:end -->"


def table() -> str:
    lines = ["| rule | response | debounce | condition |", "|---|---|---|---|"]
    lines += [f"| `{r}` | {resp} | {deb} | {cond} |" for r, resp, deb, cond in table_rows()]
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
