"""Pure formatting for the dashboard: numbers with units, sparklines, gauges, the top-down sketch of
the bar and both vehicles, the safety banner. No Textual here (Rich renderables only), so each piece
is testable on its own."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rich.table import Table
from rich.text import Text

from flightapp.runtime.snapshot import FlightSnapshot, LinkView

NONE = "—"

# The banner colours are 256-colour palette entries, not the terminal's 16 ANSI colours: Textual's
# theme re-maps those (ANSI blue came out purple, 256-colour 135, in a 100x30 tmux); the names
# below are what docs/dashboard.md says (green, yellow, blue, orange, red, magenta)
STATE_STYLE = {
    "OK": "bold black on green3",
    "WARN": "bold black on gold1",
    "HOLD": "bold white on dodger_blue2",
    "LANDING": "bold black on dark_orange",
    "ABORT": "bold white on red3",
}

# the flight's end, once the runtime has sent its final state (docs/dashboard.md)
OUTCOME_STYLE = {
    "COMPLETED": "bold black on green3",
    "LANDED EARLY": "bold black on dark_orange",
    "ABORTED": "bold white on red3",
    "NOT FLOWN": "bold white on magenta3",
    "LINK LOST": "bold white on red3",  # the socket closed without the final state
}

EVENT_STYLE = {
    "fault": "bold red",
    "safe": "green",
    "command": "cyan",
    "phase": "bold",
    "check": "magenta",
    "link": "blue",
    "info": "",
}

_BLOCKS = "▁▂▃▄▅▆▇█"


def num(x: float | None, spec: str = ".2f", unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return NONE
    return f"{x:{spec}}{(' ' + unit) if unit else ''}"


def vec(v: Sequence[float] | None, spec: str = "+.3f") -> str:
    if v is None:
        return NONE
    return " ".join(num(c, spec) for c in v)


def age(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return NONE
    return f"{1e3 * s:.0f} ms" if s < 1.0 else f"{s:.1f} s"


def rate(bps: float | None) -> str:
    """A byte rate: B/s under 1 kB/s, else kB/s (1 kB = 1000 B, as a radio's rate is given)."""
    if bps is None or not math.isfinite(bps):
        return NONE
    return f"{bps:.0f} B/s" if bps < 1000.0 else f"{bps / 1e3:.1f} kB/s"


def link_line(lv: LinkView | None, backend: str) -> Text:
    """One line of a vehicle panel (46 columns at 100x30): up rate and its share of the capacity,
    down rate, frames lost (the autopilot's sequence gaps + dropped at the queue bound) and what
    waits. Bold red: over the budget's share, or losing frames in the last second."""
    t = Text()
    if lv is None:
        return t.append(f"{NONE} (no sample yet)", style="dim")
    if not lv.measured:
        t.append(f"{NONE} ({backend or 'backend'}: not measured)", style="dim")
        if lv.setpoints_per_s is not None:
            t.append(f"  setpoints {lv.setpoints_per_s:.0f}/s")
        return t
    over = lv.over_budget
    t.append(f"↑{rate(lv.tx_bytes_per_s)}", style="bold red" if over else "")
    if lv.tx_share is not None:
        t.append(f" {100.0 * lv.tx_share:.0f} %", style="bold red" if over else "")
    t.append(f"  ↓{rate(lv.rx_bytes_per_s)}")
    lost = (lv.rx_lost or 0) + (lv.tx_dropped or 0)
    t.append(f"  lost {lost}", style="bold red" if lv.dropping else "")
    t.append(f"  queue {NONE if lv.queue_bytes is None else f'{lv.queue_bytes} B'}")
    return t


def clock(t: float | None) -> str:
    if t is None or not math.isfinite(t):
        return NONE
    sign = "-" if t < 0 else ""
    t = abs(t)
    return f"{sign}{int(t // 60):02d}:{t % 60:04.1f}"


def sparkline(values: Sequence[float], width: int, lo: float | None = 0.0) -> str:
    """The newest `width` values as block characters (newest on the right), scaled from `lo`
    (None: the minimum) to the maximum of what is shown; a missing value is a gap (a space), so
    that a pause in the data shows where it was."""
    shown = list(values[-width:]) if width > 0 else []
    vals = [v for v in shown if math.isfinite(v)]
    if not vals:
        return ""
    bottom = min(vals) if lo is None else lo
    top = max(vals)
    span = top - bottom
    out = []
    for v in shown:
        if not math.isfinite(v):
            out.append(" ")
            continue
        k = 0 if span <= 0 else round((v - bottom) / span * (len(_BLOCKS) - 1))
        out.append(_BLOCKS[max(0, min(len(_BLOCKS) - 1, k))])
    return "".join(out)


def gauge(value: float | None, lo: float, hi: float, width: int = 24) -> Text:
    """A horizontal gauge of a tension against its limits [lo, hi]: '|' marks the limits, the fill is
    green inside them and red outside. Unknown limits (a replayed log has none): the bar alone."""
    limits = math.isfinite(lo) and math.isfinite(hi) and hi > 0
    if value is None or not math.isfinite(value):
        return Text("·" * width + f"  {NONE}", style="dim")
    full = max(hi * 1.25 if limits else 0.0, value * 1.05, 1e-9)
    filled = max(0, min(width, round(value / full * width)))
    ok = (not limits) or lo <= value <= hi
    cells = ["█" if k < filled else "·" for k in range(width)]
    if limits:
        for mark in (lo, hi):
            k = min(width - 1, max(0, round(mark / full * width)))
            cells[k] = "|"
    t = Text()
    t.append("".join(cells), style="green" if ok else "bold red")
    t.append(f" {value:6.1f} N", style="" if ok else "bold red")
    if limits:
        t.append(f"  [{lo:.1f}, {hi:.1f}]", style="dim")
    return t


def safety_banner(state: str, reason: str, width: int = 14, style: str | None = None) -> Table:
    """The safety state (or the flight's outcome), three lines tall on its colour, and its reason
    beside it, wrapped over those three lines (never cut below them)."""
    style = style or STATE_STYLE.get(state, "bold reverse")
    pad = " " * width
    block = Text(f"{pad}\n{state.center(width)}\n{pad}", style=style, no_wrap=True)
    g = Table.grid(padding=(0, 1))
    g.add_column(width=width, no_wrap=True)
    g.add_column(ratio=1)
    g.add_row(block, Text(reason or "", style="bold", overflow="ellipsis"))
    return g


@dataclass(frozen=True, slots=True)
class View:
    """What the top view shows: its centre [m] and the world width across it [m]."""

    cx: float
    cy: float
    across: float


_SPANS = (1.0, 2.0, 2.5, 4.0, 5.0, 8.0, 10.0, 16.0, 20.0, 40.0, 50.0, 100.0)


def fit_view(
    pts: Sequence[tuple[float, float]], width: int, height: int, prev: View | None = None
) -> View:
    """A view that holds `pts` with a margin: the previous one as long as they stay well inside it
    (so that the sketch does not jitter with the mocap's noise while the bar is still), otherwise
    one with a round width across (1, 2, 2.5, 4, 5 ... m) and its centre on a quarter-metre grid."""
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    if prev is not None:
        half_x = 0.5 * prev.across * 0.9
        half_y = half_x * (height - 1) / (width - 1) * 2.0
        if all(abs(x - prev.cx) <= half_x for x in xs) and all(
            abs(y - prev.cy) <= half_y for y in ys
        ):
            return prev
    # a terminal cell is about twice as tall as wide: 1 row = 2 columns of the same length, so
    # the view shows 2 (height - 1) / (width - 1) * across metres from bottom to top
    aspect = (width - 1) / max(1, 2 * (height - 1))
    need = max(max(xs) - min(xs), aspect * (max(ys) - min(ys)), 0.8) * 1.25
    across = next((s for s in _SPANS if s >= need), need)
    grid = 0.25 if across <= 10.0 else 2.5
    cx = round(0.5 * (min(xs) + max(xs)) / grid) * grid
    cy = round(0.5 * (min(ys) + max(ys)) / grid) * grid
    return View(cx, cy, across)


def sketch(
    snap: FlightSnapshot, width: int = 34, height: int = 13, view: View | None = None
) -> Text:
    """Top-down view (world x to the right, y up): the bar 'o===' along its heading, the setpoint
    '+' with its heading as dots, vehicle 1 as '1' and vehicle 2 as '2'; the scale fits them all
    (`view`: the one fit_view chose; None: fitted here)."""
    pts: list[tuple[float, float]] = []
    bar = snap.bar_position
    ref = snap.reference_position
    vps = [v.position for v in snap.vehicles]
    for p in (bar, ref, *vps):
        if p is not None:
            pts.append((p[0], p[1]))
    grid = [[" "] * width for _ in range(height)]
    if not pts:
        return Text("\n".join("".join(r) for r in grid) + "\n(no pose yet)", style="dim")
    v = view or fit_view(pts, width, height)
    cx, cy = v.cx, v.cy
    scale = (width - 1) / v.across  # columns per metre

    def cell(x: float, y: float) -> tuple[int, int] | None:
        c = round((x - cx) * scale + (width - 1) / 2)
        r = round((height - 1) / 2 - (y - cy) * scale / 2.0)
        return (r, c) if 0 <= r < height and 0 <= c < width else None

    def put(x: float, y: float, ch: str) -> None:
        rc = cell(x, y)
        if rc is not None:
            grid[rc[0]][rc[1]] = ch

    def line(x: float, y: float, yaw_deg: float | None, length: float, ch: str) -> None:
        if yaw_deg is None:
            return
        a = math.radians(yaw_deg)
        n = max(2, int(length * scale))
        for k in range(-n, n + 1):
            s = 0.5 * length * k / n
            put(x + s * math.cos(a), y + s * math.sin(a), ch)

    span = 0.8  # drawn bar length [m] when the vehicles do not tell it
    if vps[0] is not None and vps[1] is not None:
        span = max(0.3, math.hypot(vps[0][0] - vps[1][0], vps[0][1] - vps[1][1]))
    if ref is not None:
        line(ref[0], ref[1], snap.reference_yaw_deg, span, "·")
        put(ref[0], ref[1], "+")
    if bar is not None:
        line(bar[0], bar[1], snap.bar_yaw_deg, span, "=")
        put(bar[0], bar[1], "o")
    for i, p in enumerate(vps):
        if p is not None:
            put(p[0], p[1], str(i + 1))
    t = Text()
    styles = {
        "1": "bold cyan",
        "2": "bold magenta",
        "o": "bold yellow",
        "=": "yellow",
        "+": "green",
    }
    for r in grid:
        for ch in r:
            t.append(ch, style=styles.get(ch, "green" if ch == "·" else ""))
        t.append("\n")
    t.append(f"x → {v.across:g} m across", style="dim")
    return t
