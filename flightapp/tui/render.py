"""Pure formatting for the dashboard: numbers with units, sparklines, gauges, the top-down sketch of
the bar and both vehicles, the safety banner. No Textual here (Rich renderables only), so each piece
is testable on its own."""

from __future__ import annotations

import math
from collections.abc import Sequence

from rich.text import Text

from flightapp.runtime.snapshot import FlightSnapshot

NONE = "—"

STATE_STYLE = {
    "OK": "bold black on green",
    "WARN": "bold black on yellow",
    "HOLD": "bold white on blue",
    "LANDING": "bold black on dark_orange",
    "ABORT": "bold white on red",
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


def clock(t: float | None) -> str:
    if t is None or not math.isfinite(t):
        return NONE
    sign = "-" if t < 0 else ""
    t = abs(t)
    return f"{sign}{int(t // 60):02d}:{t % 60:04.1f}"


def sparkline(values: Sequence[float], width: int, lo: float | None = 0.0) -> str:
    """The last `width` values as block characters, scaled from `lo` (None: the minimum) to the
    maximum of what is shown."""
    vals = [v for v in values[-width:] if math.isfinite(v)]
    if not vals:
        return ""
    bottom = min(vals) if lo is None else lo
    top = max(vals)
    span = top - bottom
    out = []
    for v in vals:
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


def safety_banner(state: str, reason: str, width: int = 22) -> Text:
    """The safety state, three lines tall on its colour, and its reason beside it."""
    style = STATE_STYLE.get(state, "bold reverse")
    pad = " " * width
    t = Text()
    t.append(pad + "\n", style=style)
    t.append(state.center(width), style=style)
    t.append("  " + (reason or ""), style="bold")
    t.append("\n")
    t.append(pad, style=style)
    return t


def sketch(snap: FlightSnapshot, width: int = 34, height: int = 13) -> Text:
    """Top-down view (world x to the right, y up): the bar 'o===' along its heading, the setpoint
    '+' with its heading as dots, vehicle 1 as '1' and vehicle 2 as '2'; the scale fits them all."""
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
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
    # a terminal cell is about twice as tall as wide: 1 row = 2 columns of the same length
    half_w = max(max(xs) - min(xs), 2.0 * (max(ys) - min(ys)), 1.0) * 0.5 * 1.25
    scale = (width - 1) / (2.0 * half_w)  # columns per metre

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
    t.append(f"x → {1.0 * (width - 1) / scale:.1f} m across", style="dim")
    return t
