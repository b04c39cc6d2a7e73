"""`flightapp design`: the mission's design problem, its before/after report (text, JSON), --write.

The mission gives the system, the start gains (its `gains.base`, or the per-vehicle means), the gain
bounds (`gains.bounds`, else flightapp.core.design.DEFAULT_BOUNDS), each vehicle's maximum thrust, the
saturations of eq. 14 and the plan moves (consecutive `goto` steps, in the new reference's frame).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from flightapp.config.loader import Mission
from flightapp.config.schema import GAIN_NAMES
from flightapp.config.textedit import mapping, set_value
from flightapp.core.analysis import conditions_and_thresholds
from flightapp.core.design import DesignProblem, DesignResult, Evaluation, PlanMove, bounds_for
from flightapp.core.gains import base_from_vehicle_gains, design_gains
from flightapp.core.params import BaseGains
from flightapp.core.thresholds import numeric_thresholds

WRITE_DIGITS = 4  # significant digits of the gains written to the config (and evaluated as such)


def plan_moves(mission: Mission) -> tuple[PlanMove, ...]:
    """Consecutive goto steps as reference changes in the new reference's frame (Remark 1)."""
    plan = mission.plan
    if plan is None:
        return ()
    gotos = [s.goto for s in plan.steps if s.goto is not None]
    out = []
    for k in range(1, len(gotos)):
        a, b = gotos[k - 1], gotos[k]
        yaw_a, yaw_b = math.radians(a.yaw_deg), math.radians(b.yaw_deg)
        dx, dy, dz = (float(q) - float(p) for p, q in zip(a.position, b.position, strict=True))
        c, s = math.cos(yaw_b), math.sin(yaw_b)
        dyaw = math.atan2(math.sin(yaw_b - yaw_a), math.cos(yaw_b - yaw_a))
        if max(abs(dx), abs(dy), abs(dz), abs(dyaw)) == 0.0:
            continue
        out.append(
            PlanMove(
                (c * dx + s * dy, -s * dx + c * dy, dz),
                dyaw,
                float(b.transition_time or 0.0),
                f"plan.steps goto {k}",
            )
        )
    return tuple(out)


def design_problem(
    mission: Mission,
    min_damping: float,
    max_thrust_fraction: float,
    seed: int,
    maxiter: int,
    popsize: int,
    max_overshoot_m: float = 0.001,
    max_overshoot_deg: float = 0.05,
) -> DesignProblem:
    start = mission.base_gains() or base_from_vehicle_gains(mission.gains())
    tm = mission.thrust_models()
    return DesignProblem(
        params=mission.system_params(),
        m_hat=mission.m_hat(),
        start=start,
        bounds=bounds_for(start, mission.config.gains.bounds),
        min_damping=min_damping,
        max_thrust_n=(tm[0].max_thrust, tm[1].max_thrust),
        max_thrust_fraction=max_thrust_fraction,
        max_overshoot_m=max_overshoot_m,
        max_overshoot_deg=max_overshoot_deg,
        saturations=mission.saturations(),
        moves=plan_moves(mission),
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
    )


def _text(v: float) -> str:
    """A gain as written to the config: WRITE_DIGITS significant digits, always a float literal."""
    t = f"{v:.{WRITE_DIGITS}g}"
    return t if any(c in t for c in ".en") else f"{t}.0"


def rounded(base: BaseGains) -> BaseGains:
    """The gains as they will be written (and then flown)."""
    return replace(base, **{n: float(_text(float(getattr(base, n)))) for n in GAIN_NAMES})


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def evaluation_json(mission: Mission, problem: DesignProblem, ev: Evaluation) -> dict[str, Any]:
    params = problem.params
    closed = conditions_and_thresholds(params, ev.base)[1]
    numeric = numeric_thresholds(params, ev.base, problem.m_hat)
    per = design_gains(params, ev.base)
    return {
        "base_gains": {n: float(getattr(ev.base, n)) for n in GAIN_NAMES},
        "gains": {
            vid: {n: float(getattr(g, n)) for n in GAIN_NAMES}
            for vid, g in zip(mission.vehicle_ids, per, strict=True)
        },
        "margin": _num(ev.margin),
        "min_damping": _num(ev.min_damping),
        "thresholds": {k: _num(v) for k, v in closed.as_pairs()},
        "thresholds_numeric": {k: _num(v) for k, v in numeric.as_pairs()},
        "peak_thrust_fraction": {
            vid: _num(f)
            for vid, f in zip(mission.vehicle_ids, ev.peak_thrust_fraction, strict=True)
        },
        "peak_saturation_ratio": _num(ev.peak_saturation_ratio),
        "overshoot_m": _num(ev.overshoot_m),
        "overshoot_deg": _num(ev.overshoot_deg),
        "settling_s": [_num(v) for v in ev.settling_s],
        "negative_gains": list(ev.negative_gains),
        "violation": _num(ev.violation),
        "feasible": bool(ev.feasible),
    }


def design_json(
    mission: Mission,
    problem: DesignProblem,
    result: DesignResult,
    seconds: float,
    written: Path | None,
) -> dict[str, Any]:
    return {
        "version": 1,
        "mission": mission.name,
        "ok": ok(result),
        "before": evaluation_json(mission, problem, result.before),
        "after": evaluation_json(mission, problem, result.after),
        "min_damping": problem.min_damping,
        "max_thrust_fraction": problem.max_thrust_fraction,
        "max_overshoot_m": problem.max_overshoot_m,
        "max_overshoot_deg": problem.max_overshoot_deg,
        "bounds": {n: list(b) for n, b in zip(GAIN_NAMES, problem.bounds, strict=True)},
        "plan_moves": len(problem.moves),
        "seed": problem.seed,
        "evaluations": result.evaluations,
        "global_iterations": result.global_iterations,
        "seconds": seconds,
        "written": None if written is None else str(written),
    }


def ok(result: DesignResult) -> bool:
    return bool(result.after.feasible and result.after.margin < 0)


def _g(x: float | None, digits: int = 4) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x + 0.0:.{digits}g}"


def render_design(
    console: Console, mission: Mission, problem: DesignProblem, result: DesignResult, seconds: float
) -> None:
    b, a = result.before, result.after
    console.print(
        Text.assemble(
            ("flightapp design ", "bold"),
            (mission.name, "bold cyan"),
            f"  {len(problem.moves)} plan moves, seed {problem.seed}, "
            f"{result.evaluations} evaluations in {seconds:.1f} s",
        )
    )
    t = Table(title="Before (config) and after (designed)", title_justify="left", show_edge=False)
    for col in ("", "before", "after", "bounds / limit"):
        t.add_column(col, justify="left" if not col else "right")
    t.add_row("margin: slowest Re [1/s]", _g(b.margin, 4), _g(a.margin, 4), "minimized")
    t.add_row("min damping ratio", _g(b.min_damping, 3), _g(a.min_damping, 3),
              f">= {_g(problem.min_damping)}")  # fmt: skip
    for i, vid in enumerate(mission.vehicle_ids):
        t.add_row(f"peak thrust / max, {vid}", _g(b.peak_thrust_fraction[i], 3),
                  _g(a.peak_thrust_fraction[i], 3), f"<= {_g(problem.max_thrust_fraction)}")  # fmt: skip
    t.add_row("peak eq. 14 argument / level", _g(b.peak_saturation_ratio, 3),
              _g(a.peak_saturation_ratio, 3), "< 1 (0: none set)")  # fmt: skip
    t.add_row("plan overshoot [cm]", _g(100 * b.overshoot_m, 3), _g(100 * a.overshoot_m, 3),
              f"<= {_g(100 * problem.max_overshoot_m)}")  # fmt: skip
    t.add_row("plan overshoot [deg]", _g(b.overshoot_deg, 3), _g(a.overshoot_deg, 3),
              f"<= {_g(problem.max_overshoot_deg)}")  # fmt: skip
    t.add_row("plan settling (linear) [s]", " ".join(_g(v, 3) for v in b.settling_s),
              " ".join(_g(v, 3) for v in a.settling_s), "<= before")  # fmt: skip
    t.add_row("per-vehicle gains <= 0", ", ".join(b.negative_gains) or "none",
              ", ".join(a.negative_gains) or "none", "none")  # fmt: skip
    for n, (lo, hi) in zip(GAIN_NAMES, problem.bounds, strict=True):
        t.add_row(f"base {n}", _g(getattr(b.base, n)), _g(getattr(a.base, n)),
                  "fixed" if lo == hi else f"[{_g(lo)}, {_g(hi)}]")  # fmt: skip
    console.print(t)
    per_b, per_a = design_gains(problem.params, b.base), design_gains(problem.params, a.base)
    pt = Table(title="Per-vehicle gains (eqs. 30, 33, 35)", title_justify="left",
               show_edge=False)  # fmt: skip
    pt.add_column("gain")
    for vid in mission.vehicle_ids:
        pt.add_column(vid, justify="right")
    for n in GAIN_NAMES:
        pt.add_row(n, *(f"{_g(getattr(x, n))} -> {_g(getattr(y, n))}"
                        for x, y in zip(per_b, per_a, strict=True)))  # fmt: skip
    console.print(pt)
    th = Table(title="Thresholds, numeric (bisection on the 24 eigenvalues)",
               title_justify="left", show_edge=False)  # fmt: skip
    for col in ("threshold", "before", "after"):
        th.add_column(col, justify="left" if col == "threshold" else "right")
    nb = numeric_thresholds(problem.params, b.base, problem.m_hat)
    na = numeric_thresholds(problem.params, a.base, problem.m_hat)
    for (name, vb), (_, va) in zip(nb.as_pairs(), na.as_pairs(), strict=True):
        th.add_row(name, _g(vb, 5), _g(va, 5))
    console.print(th)
    if ok(result):
        verdict = Text.assemble(
            ("DESIGNED", "bold green"),
            f": margin {a.margin:.3f} 1/s (was {b.margin:.3f}), every constraint met",
        )
    else:
        verdict = Text.assemble(
            ("NO FEASIBLE DESIGN", "bold red"),
            f": best found has margin {a.margin:.3f} 1/s, violation {a.violation:.3g}",
        )
    console.print(Panel(verdict, border_style="green" if ok(result) else "red", expand=False))


def write_base_gains(config: Path, base: BaseGains) -> None:
    """Put the base gains into the config file's `gains: base:` block, keeping its comments
    (flightapp.config.textedit, the mechanism of `flightapp calibrate --write`)."""
    lines = config.read_text().splitlines(keepends=True)
    span = mapping(lines, ["gains", "base"])
    if span is None:
        raise ValueError(f"{config}: no `gains:` / `base:` block to rewrite (gains.per_vehicle?)")
    for n in GAIN_NAMES:
        text = _text(float(getattr(base, n)))
        if not set_value(lines, span, n, text, "flightapp design"):
            raise ValueError(f"{config}: gains.base.{n}: no one-line `{n}: value` to rewrite")
    config.write_text("".join(lines))
