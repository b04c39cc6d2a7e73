"""`flightapp campaign report`: what a results file says, as Markdown plus PNGs.

The success rate overall and against each varied parameter (numbers in quantile bins, choices by
value, faults by kind and target), the distributions of the errors, and the failure modes ranked
by count, each with the sample that reproduces it as a `flightapp fly` command line. A success is a
flight that completed the plan and ended with everything at rest (the world's truth).
"""

from __future__ import annotations

import math
import shlex
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightapp.campaign.flights import PARAM
from flightapp.campaign.results import SAMPLE_ID, Cell, Row
from flightapp.campaign.sampling import SIM_SEED

BINS = 4  # quantile bins per numeric parameter
SEED_COLUMN = PARAM + SIM_SEED
METRICS = (
    ("bar_rms_m", "bar position error, RMS [m]"),
    ("settling_s", "settling time, slowest transition [s]"),
    ("tension_min_N", "cable tension, min [N]"),
    ("tension_max_N", "cable tension, max [N]"),
    ("bar_impact_mps", "bar impact speed [m/s]"),
    ("wall_s", "wall time per flight [s]"),
)


@dataclass(frozen=True, slots=True)
class Rate:
    label: str
    n: int
    ok: int

    @property
    def rate(self) -> float:
        return self.ok / self.n if self.n else math.nan


@dataclass(frozen=True, slots=True)
class FailureMode:
    mode: str
    count: int
    example: int  # a sample id that shows it
    command: str  # the flightapp fly command line that flies that sample again


@dataclass(frozen=True, slots=True)
class Summary:
    n: int
    ok: int
    by_param: tuple[tuple[str, tuple[Rate, ...]], ...]
    modes: tuple[FailureMode, ...]
    metrics: tuple[tuple[str, str, tuple[float, ...]], ...]  # column, label, finite values


def success(r: Row) -> bool:
    return bool(r.get("completed")) and bool(r.get("safe"))


def _num(v: Cell) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def rates_by(rows: list[Row], column: str) -> tuple[Rate, ...]:
    values = [r.get(column) for r in rows]
    nums = [_num(v) for v in values]
    distinct = {v for v in values}
    if all(x is not None for x in nums) and len(distinct) > BINS:
        x = np.array(nums, dtype=float)
        edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, BINS + 1)))
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        out = []
        for b in range(len(edges) - 1):
            sel = [r for r, i in zip(rows, idx, strict=True) if i == b]
            out.append(
                Rate(f"{edges[b]:.4g} .. {edges[b + 1]:.4g}", len(sel), sum(map(success, sel)))
            )
        return tuple(out)
    groups: dict[str, list[Row]] = {}
    for r, v in zip(rows, values, strict=True):
        groups.setdefault("none" if v in (None, "") else str(v), []).append(r)
    return tuple(Rate(k, len(g), sum(map(success, g))) for k, g in sorted(groups.items()))


def _shown(path: str) -> str:
    """A path under the working directory relative to it (a command line to paste here)."""
    p = Path(path)
    try:
        return str(p.relative_to(Path.cwd())) if p.is_absolute() else path
    except ValueError:
        return path


def fly_command(r: Row) -> str:
    sets = [
        s
        for s in (*str(r.get("set") or "").split("\n"), *str(r.get("overrides") or "").split("\n"))
        if s
    ]
    words = [
        "flightapp",
        "fly",
        _shown(str(r.get("mission"))),
        "--sim",
        "--speed",
        "inf",
        "--yes",
        "--no-tui",
        "--auto-ports",
    ]
    for s in sets:
        words += ["--set", s]
    return " ".join(shlex.quote(w) for w in words)


def transition_metrics(rows: list[Row]) -> list[tuple[str, str]]:
    """Each transition's settling time and error at its window's end, labelled by what it was
    (the same transitions in every row of a campaign: the plan and the pushes are fixed)."""
    out = []
    k = 0
    while any(f"tr{k}_label" in r for r in rows):
        label = next(str(r[f"tr{k}_label"]) for r in rows if r.get(f"tr{k}_label"))
        window = [r for r in rows if r.get(f"tr{k}_err_m") is not None]
        never = sum(1 for r in window if r.get(f"tr{k}_settle_s") is None)
        out.append(
            (f"tr{k}_settle_s", f"settling after {label} [s] (never: {never} of {len(window)})")
        )
        out.append((f"tr{k}_err_m", f"error at the end of {label}'s window [m]"))
        out.append((f"tr{k}_overshoot_m", f"overshoot after {label} [m]"))
        k += 1
    return out


def summarize(rows: list[Row]) -> Summary:
    if not rows:
        raise ValueError("the results file has no rows")
    # the world's seed is drawn per sample for its noise: a success rate against it says nothing
    columns = sorted({c for r in rows for c in r if c.startswith(PARAM) and c != SEED_COLUMN})
    by_param = [(c.removeprefix(PARAM), rates_by(rows, c)) for c in columns]
    if any(r.get("faults") for r in rows):
        by_param.append(("faults", rates_by(rows, "faults")))
    counts = Counter(str(r.get("mode")) for r in rows if not success(r))
    modes = []
    for mode, count in counts.most_common():
        example = min(
            (r for r in rows if not success(r) and str(r.get("mode")) == mode),
            key=lambda r: int(r.get(SAMPLE_ID) or 0),
        )
        modes.append(
            FailureMode(mode, count, int(example.get(SAMPLE_ID) or 0), fly_command(example))
        )
    metrics = []
    for col, label in (*METRICS, *transition_metrics(rows)):
        vals = tuple(x for x in (_num(r.get(col)) for r in rows) if x is not None)
        metrics.append((col, label, vals))
    return Summary(
        len(rows), sum(map(success, rows)), tuple(by_param), tuple(modes), tuple(metrics)
    )


def _pct(ok: int, n: int) -> str:
    return f"{100.0 * ok / n:.1f} % ({ok}/{n})" if n else "-"


def render_markdown(s: Summary, title: str, images: list[str]) -> str:
    out = [
        f"# {title}",
        "",
        f"Success (plan completed, everything at rest): **{_pct(s.ok, s.n)}**.",
        "",
    ]
    out += ["## Success rate against each parameter", ""]
    for name, rates in s.by_param:
        out += [f"`{name}`", "", "| value | flights | success |", "|---|---|---|"]
        out += [f"| {r.label} | {r.n} | {_pct(r.ok, r.n)} |" for r in rates]
        out.append("")
    out += [
        "## Distributions",
        "",
        "| metric | n | min | median | p95 | max |",
        "|---|---|---|---|---|---|",
    ]
    for _, label, vals in s.metrics:
        if not vals:
            out.append(f"| {label} | 0 | - | - | - | - |")
            continue
        a = np.array(vals)
        q = [a.min(), np.median(a), np.quantile(a, 0.95), a.max()]
        out.append(f"| {label} | {a.size} | " + " | ".join(f"{v:.4g}" for v in q) + " |")
    out += ["", "## Failure modes", ""]
    if not s.modes:
        out += ["None: every flight completed and ended at rest.", ""]
    for k, m in enumerate(s.modes, 1):
        out += [
            f"{k}. **{m.mode}**: {m.count} flights; e.g. sample {m.example}:",
            "",
            "   ```",
            f"   {m.command}",
            "   ```",
            "",
        ]
    out += [f"![{Path(i).stem}]({i})" for i in images]
    return "\n".join(out) + "\n"


def plot(s: Summary, out_dir: Path) -> list[str]:
    """success_by_parameter.png and distributions.png; returns their names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    if s.by_param:
        n = len(s.by_param)
        cols = min(3, n)
        fig, axes = plt.subplots(
            math.ceil(n / cols),
            cols,
            figsize=(4.5 * cols, 3.2 * math.ceil(n / cols)),
            squeeze=False,
        )
        for ax, (name, rates) in zip(axes.flat, s.by_param, strict=False):
            ax.bar(range(len(rates)), [100 * r.rate for r in rates], color="tab:blue")
            ax.set_xticks(range(len(rates)), [r.label for r in rates], rotation=20, fontsize=7)
            ax.set_ylim(0, 105)
            ax.set_ylabel("success [%]")
            ax.set_title(name, fontsize=9)
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(out_dir / "success_by_parameter.png", dpi=110)
        plt.close(fig)
        names.append("success_by_parameter.png")
    shown = [(label, vals) for _, label, vals in s.metrics if vals]
    if shown:
        cols = min(3, len(shown))
        rows = math.ceil(len(shown) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.0 * rows), squeeze=False)
        for ax, (label, vals) in zip(axes.flat, shown, strict=False):
            ax.hist(vals, bins=min(30, max(5, len(vals) // 3)), color="tab:gray")
            ax.set_title(label, fontsize=9)
            ax.set_ylabel("flights")
        for ax in list(axes.flat)[len(shown) :]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(out_dir / "distributions.png", dpi=110)
        plt.close(fig)
        names.append("distributions.png")
    return names


def write_report(rows: list[Row], out_dir: Path, title: str) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    s = summarize(rows)
    images = plot(s, out_dir)
    md = out_dir / "report.md"
    md.write_text(render_markdown(s, title, images), encoding="utf-8")
    return md
