"""Rewrite values in a YAML config file in place, keeping everything else (comments, order, layout).

`flightapp calibrate --write` (a vehicle's `thrust:` line) and `flightapp design --write` (the
`gains.base` values) change a few scalars of a hand-written file; a YAML round trip would drop its
comments. These helpers work on the file's lines: find a block (a `- id: X` list entry, or a
`key:` mapping by its path), then replace the value on one `key: value  # comment` line of it.
They refuse, naming the file and what is missing, rather than guess.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Span:
    """Lines [start, end) of a block; `indent` is the indentation of its items."""

    start: int
    end: int


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def _content(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("#")


def list_entry(lines: Sequence[str], entry_id: str) -> Span | None:
    """The lines of the list entry `- id: ENTRY_ID` (up to the next `- id:`), or None."""
    pat = rf"^\s*-\s*id:\s*['\"]?{re.escape(entry_id)}['\"]?\s*(#.*)?$"
    start = next((k for k, ln in enumerate(lines) if re.match(pat, ln)), None)
    if start is None:
        return None
    end = next(
        (k for k in range(start + 1, len(lines)) if re.match(r"^\s*-\s*id:", lines[k])), len(lines)
    )
    return Span(start + 1, end)


def mapping(lines: Sequence[str], path: Sequence[str], within: Span | None = None) -> Span | None:
    """The lines under the block `path[0]: / path[1]: / ...` (each one indented deeper), or None."""
    span = within or Span(0, len(lines))
    for key in path:
        pat = re.compile(rf"^(\s*){re.escape(key)}:\s*(#.*)?$")
        head = next((k for k in range(span.start, span.end) if pat.match(lines[k])), None)
        if head is None:
            return None
        ind = _indent(lines[head])
        end = next(
            (
                k
                for k in range(head + 1, span.end)
                if _content(lines[k]) and _indent(lines[k]) <= ind
            ),
            span.end,
        )
        span = Span(head + 1, end)
    return span


def set_value(lines: list[str], span: Span, key: str, text: str, note: str | None = None) -> bool:
    """Replace the value on the line `key: value  # comment` inside span with `text`, keeping the
    indentation and the comment (adding `# note` unless the comment already says it). False when
    there is no such one-line value (a nested block is not a value)."""
    pat = re.compile(
        rf"^(?P<indent>\s*){re.escape(key)}:(?P<gap>\s*)(?P<value>[^#\s][^#]*?)(?P<rest>\s*(#.*)?)$"
    )
    for k in range(span.start, span.end):
        m = pat.match(lines[k].rstrip("\n"))
        if not m:
            continue
        rest = m["rest"]
        if note and note not in rest:
            rest = f"{rest}  # {note}" if rest.strip() else f"  # {note}"
        lines[k] = f"{m['indent']}{key}:{m['gap'] or ' '}{text}{rest}\n"
        return True
    return False
