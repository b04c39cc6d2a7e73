"""`flightapp check`: the stability report as rich text and as the stable JSON of docs/check-json.md."""

from __future__ import annotations

import math
from typing import Any

from rich.console import Console
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from flightapp.config.loader import Mission
from flightapp.config.schema import GAIN_NAMES
from flightapp.core.analysis import StabilityReport, Thresholds
from flightapp.core.params import VehicleGains
from flightapp.core.robust import RobustResult
from flightapp.report.links import link_budget_table, links_json

JSON_VERSION = 1

_GAIN_UNITS = {"k_r": "1/s", "ki_z": "1/s^3"}

# printed after "asymmetry: <verdict>": the verdict's word is not repeated
_ASYMMETRY_TEXT = {
    "good": "(Remark 7): no proportional-gain threshold above zero",
    "bad": "(Remark 7): the proportional gains must exceed a positive threshold "
    "(see conditions x.kp and y.kp)",
    "symmetric": "(Remark 6): the closed forms reduce to the symmetric case",
}
# what a row's value is where it is not a gain (below the conditions table)
_CONDITION_LEGENDS = {
    "psi.routh": "psi.routh: the value is the smallest leading Hurwitz minor of A_psi's "
    "characteristic polynomial (mixed units: what counts is its sign; every minor > 0 iff A_psi "
    "is Hurwitz)",
}


# ------------------------------------------------------------------------------------------ JSON


def _num(x: float | None) -> float | None:
    """JSON has no inf/nan: those (and None) become null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _sorted(eigs: list[complex]) -> list[complex]:
    return sorted(eigs, key=lambda e: (-e.real, -e.imag))


def _pairs(eigs: list[complex] | None) -> list[list[float]] | None:
    if eigs is None:
        return None
    return [[float(e.real), float(e.imag)] for e in _sorted(eigs)]


def check_json(
    mission: Mission,
    gains: tuple[VehicleGains, VehicleGains],
    report: StabilityReport,
    required_margin: float = 0.0,
    failures: list[str] | None = None,
    numeric: Thresholds | None = None,
) -> dict[str, Any]:
    """The JSON object of docs/check-json.md (version 1). Vehicle 1 = first vehicle listed.

    failures: reasons beyond the eigenvalues that make the check fail (e.g. no saturated equilibrium).
    numeric: the thresholds by bisection on the 24 eigenvalues (`thresholds_numeric`).
    """
    failures = failures or []
    params = mission.system_params()
    ids = mission.vehicle_ids
    base = mission.base_gains()
    b, me, th = report.blocks, report.eigenvalues_by_motion, report.thresholds
    return {
        "version": JSON_VERSION,
        "mission": mission.name,
        "stable": bool(report.stable) and not failures,
        "margin": _num(report.margin),
        "required_margin": float(required_margin),
        "eigenvalues": _pairs(report.eigenvalues),
        "eigenvalues_by_motion": {
            "longitudinal": _pairs(me.longitudinal),
            "lateral": _pairs(me.lateral),
            "vertical": _pairs(me.vertical),
            "coupled": bool(me.coupled),
            "coupling": _num(me.coupling),
        },
        "blocks": {
            "x": _pairs(b.x),
            "delta": _pairs(b.delta),
            "y": _pairs(b.y),
            "psi": _pairs(b.psi),
            "z": _pairs(b.z),
            "theta": _pairs(b.theta),
        },
        "gains": {
            vid: {n: float(getattr(g, n)) for n in GAIN_NAMES}
            for vid, g in zip(ids, gains, strict=True)
        },
        "base_gains": None if base is None else {n: float(getattr(base, n)) for n in GAIN_NAMES},
        "thresholds": {
            "kp_x_min": _num(th.kp_x_min),
            "kp_y_min": _num(th.kp_y_min),
            "ki_z_max": _num(th.ki_z_max),
            "kr_min": _num(th.kr_min),
            "kd_x_min": _num(th.kd_x_min),
            "kd_y_min": _num(th.kd_y_min),
            "kd_z_min": _num(th.kd_z_min),
        },
        **(
            {}
            if numeric is None
            else {"thresholds_numeric": {k: _num(v) for k, v in numeric.as_pairs()}}
        ),
        "conditions": [
            {
                "name": c.name,
                "value": _num(c.value),
                "limit": _num(c.limit),
                "satisfied": bool(c.satisfied),
                "margin": _num(c.margin),
                "text": c.text,
            }
            for c in report.conditions
        ],
        "asymmetry": report.asymmetry,
        "xi_star": [float(report.xi_star[0]) + 0.0, float(report.xi_star[1]) + 0.0],  # no -0.0
        "decoupling": {
            "satisfied": bool(report.decoupling.satisfied),
            "applicable": bool(report.decoupling.applicable),
            "max_residual": _num(report.decoupling.max_residual),
        },
        "params": {
            "g": params.g,
            "m": params.m,
            "J": params.J,
            "m_hat": mission.m_hat(),
            "vehicles": {
                vid: {"mass": vp.mass, "cable_length": vp.cable_length, "d": vp.d}
                for vid, vp in zip(ids, params.vehicles, strict=True)
            },
        },
        "failures": list(failures),
        "notes": list(report.notes),
        "links": links_json(mission),  # the link budgets (flightapp.report.links)
    }


def robust_json(r: RobustResult) -> dict[str, Any]:
    """The `robust` object of docs/check-json.md (present with --robust)."""
    return {
        "certified": bool(r.certified),
        "nominal_margin": _num(r.nominal_margin),
        "worst_margin": _num(r.worst_margin),
        "worst_point": {k: float(v) for k, v in r.worst_point},
        "driving_parameter": r.driving_parameter,
        "driving_improvement": _num(r.driving_gain),
        "per_parameter": {k: _num(v) for k, v in r.per_parameter},
        "vertices": r.vertices,
        "samples": r.samples,
        "search_evaluations": r.search_evaluations,
        "unstable_fraction": float(r.unstable_fraction),
    }


# ------------------------------------------------------------------------------------------ text


def _g(x: float | None, digits: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x + 0.0:.{digits}g}"  # + 0.0: no "-0"


def format_eigenvalues(eigs: list[complex], digits: int = 3) -> str:
    """Conjugate pairs once, as a ± bj; slowest (largest real part) first."""
    out: list[str] = []
    for e in _sorted(eigs):
        if e.imag < 0 and any(abs(o - e.conjugate()) < 1e-9 * max(1.0, abs(e)) for o in eigs):
            continue
        if abs(e.imag) <= 1e-12 * max(1.0, abs(e)):
            out.append(f"{e.real:.{digits}f}")
        else:
            out.append(f"{e.real:.{digits}f} ± {abs(e.imag):.{digits}f}j")
    return ", ".join(out)


def _no_closed_form(report: StabilityReport, numeric: bool) -> str:
    """What a '-' threshold means, and what the conditions still say about it."""
    text = "-: no closed form for these gains"
    if report.thresholds.kp_y_min is None:
        y_kp = next((c for c in report.conditions if c.name == "y.kp"), None)
        text += (
            "; kp_y_min: A_psi is a general C5 here (kp_psi != k_r kd_psi), so only A_y's own "
            "bound is in closed form"
        )
        if y_kp is not None:
            text += f", kp_y > {_g(y_kp.limit)} (row y.kp)"
    if numeric:
        text += "; the numeric column below covers every block"
    return text


def threshold_table(report: StabilityReport, numeric: Thresholds) -> Table:
    """Closed form (section VI) beside the bisection on the 24 eigenvalues, with their difference."""
    tt = Table(
        title="Thresholds: closed form vs numeric (bisection)",
        title_justify="left",
        show_edge=False,
    )
    for col in ("threshold", "closed form", "numeric", "difference"):
        tt.add_column(col, justify="left" if col == "threshold" else "right")
    for name, value in numeric.as_pairs():
        closed = getattr(report.thresholds, name, None)
        if closed is None or value is None:
            diff = "-"
        else:
            rel = abs(value - closed) / max(abs(closed), 1e-12)
            diff = f"{100 * rel:.2g} %" if rel <= 1e-3 else f"[yellow]{100 * rel:.3g} %[/]"
        tt.add_row(name, _g(closed, 6), _g(value, 6), diff)
    return tt


def render_robust(console: Console, r: RobustResult) -> None:
    """The robustness certificate: per-parameter worst margins, the worst case, the verdict."""
    t = Table(
        title=f"Robustness over the box ({r.vertices} vertices, {r.samples} random samples, "
        f"{r.search_evaluations} local-search points)",
        title_justify="left",
        show_edge=False,
    )
    for col in ("parameter", "worst case", "worst margin alone [1/s]"):
        t.add_column(col, justify="left" if col == "parameter" else "right")
    alone = dict(r.per_parameter)
    for label, value in r.worst_point:
        t.add_row(label, _g(value, 5), _g(alone[label], 4))
    console.print(t)
    console.print(
        f"nominal margin {r.nominal_margin:.3f} 1/s; worst margin found {r.worst_margin:.3f} 1/s, "
        f"driven by {r.driving_parameter} (back to nominal: {r.driving_gain:+.3f} 1/s); "
        f"{100 * r.unstable_fraction:.2f} % of the samples unstable"
    )
    need = f"< -{_g(r.required_margin)}" if r.required_margin > 0 else "< 0"
    if r.certified:
        verdict = Text.assemble(("ROBUST", "bold green"), f": worst margin {need} over the box")
    else:
        verdict = Text.assemble(("NOT ROBUST", "bold red"), f": worst margin not {need}")
    console.print(Panel(verdict, border_style="green" if r.certified else "red", expand=False))


def _worst(eigs: list[complex]) -> float:
    return max(e.real for e in eigs) if eigs else math.nan


def render_check(
    console: Console,
    mission: Mission,
    gains: tuple[VehicleGains, VehicleGains],
    report: StabilityReport,
    required_margin: float = 0.0,
    failures: list[str] | None = None,
    numeric: Thresholds | None = None,
) -> None:
    """The human report: system, gains, conditions, eigenvalues by motion, asymmetry, verdict."""
    failures = failures or []
    params = mission.system_params()
    ids = mission.vehicle_ids
    src = str(mission.path) + (f" (system: {mission.config_path})" if mission.config_path else "")
    console.print(
        Text.assemble(("flightapp check ", "bold"), (mission.name, "bold cyan"), f"  {src}")
    )

    sysv = Table(title="System (SI)", title_justify="left", show_edge=False)
    sysv.add_column("")
    for k, vid in enumerate(ids):
        sysv.add_column(f"{vid} (vehicle {k + 1})", justify="right")
    sysv.add_row("mass [kg]", *(_g(v.mass) for v in params.vehicles))
    sysv.add_row("cable length [m]", *(_g(v.cable_length) for v in params.vehicles))
    sysv.add_row("attachment d [m]", *(_g(v.d) for v in params.vehicles))
    console.print(sysv)
    console.print(
        f"bar: m = {_g(params.m)} kg, J = {_g(params.J)} kg m², m_hat = {_g(mission.m_hat())} kg, "
        f"g = {_g(params.g, 6)} m/s²;  xi* = ({_g(report.xi_star[0])}, {_g(report.xi_star[1])}) m s"
    )

    base = mission.base_gains()
    gt = Table(
        title="Gains"
        + (" (per vehicle designed from base, eqs. 30/33/35)" if base else " (explicit)"),
        title_justify="left",
        show_edge=False,
    )
    gt.add_column("gain")
    gt.add_column("unit")
    if base is not None:
        gt.add_column("base", justify="right")
    for vid in ids:
        gt.add_column(vid, justify="right")
    for n in GAIN_NAMES:
        unit = _GAIN_UNITS.get(n, "1/s" if n.startswith("kd") else "1/s²")
        row = [n, unit]
        if base is not None:
            row.append(_g(getattr(base, n)))
        row += [_g(getattr(g, n)) for g in gains]
        gt.add_row(*row)
    console.print(gt)
    dec = report.decoupling
    console.print(
        ("[green]gains satisfy[/]" if dec.satisfied else "[yellow]gains miss[/]")
        + f" the decoupling relations (max relative residual {dec.max_residual:.1e})"
        + ("" if dec.applicable else "; lateral/vertical relations not applicable (d1 != -d2)")
    )

    ct = Table(
        title="Conditions (section VI, closed forms on the base gains)",
        title_justify="left",
        show_edge=False,
    )
    for col, just in (
        ("", "left"),
        ("condition", "left"),
        ("value", "right"),
        ("limit", "right"),
        ("margin", "right"),
        ("", "left"),
    ):
        ct.add_column(col, justify=just)  # type: ignore[arg-type]
    for c in report.conditions:
        mark = "[green]ok[/]" if c.satisfied else "[red]FAIL[/]"
        ct.add_row(c.name, c.text, _g(c.value), _g(c.limit), _g(c.margin), mark)
    console.print(ct)
    for c in report.conditions:
        if c.name in _CONDITION_LEGENDS:
            console.print(f"  ({_CONDITION_LEGENDS[c.name]})")
    th = report.thresholds
    console.print(
        f"thresholds: kp_x_min = {_g(th.kp_x_min)}, kp_y_min = {_g(th.kp_y_min)}, "
        f"ki_z_max = {_g(th.ki_z_max)}, kr_min = {_g(th.kr_min)}"
    )
    if any(v is None for _, v in th.as_pairs()):
        console.print(f"  ({_no_closed_form(report, numeric is not None)})")
    if numeric is not None:
        console.print(threshold_table(report, numeric))
        console.print(
            "  (numeric: bisection on the 24 eigenvalues. A closed form covers only its Gamma/C3 "
            "blocks; where it differs, a block it leaves "
            "out, e.g. A_psi as a general C5, sets the boundary: the numeric value is the one of "
            "the full linearization)"
        )

    me = report.eigenvalues_by_motion
    et = Table(
        title="Eigenvalues of the linearization (24, by motion) [1/s]",
        title_justify="left",
        show_edge=False,
    )
    et.add_column("motion")
    et.add_column("max Re", justify="right")
    et.add_column("eigenvalues (numeric)")
    for label, eigs in (
        ("longitudinal (x, delta)", me.longitudinal),
        ("lateral (y, psi)", me.lateral),
        ("vertical (z, theta)", me.vertical),
    ):
        et.add_row(label, _g(_worst(eigs), 3), format_eigenvalues(eigs))
    console.print(et)
    if me.coupled:
        console.print(
            f"[yellow]motions coupled[/] (relative coupling {me.coupling:.1e}): "
            "the by-motion lists are the diagonal blocks' spectra"
        )
    b = report.blocks
    blocks = [(n, getattr(b, n)) for n in ("x", "delta", "y", "psi", "z", "theta")]
    if any(v is not None for _, v in blocks):
        bt = Table(title="Closed-form blocks", title_justify="left", show_edge=False)
        bt.add_column("block")
        bt.add_column("max Re", justify="right")
        bt.add_column("eigenvalues")
        for n, v in blocks:
            bt.add_row(
                n,
                "-" if v is None else _g(_worst(v), 3),
                "n/a" if v is None else format_eigenvalues(v),
            )
        console.print(bt)

    console.print(link_budget_table(mission))  # the links' bandwidth budgets

    console.print(
        f"asymmetry: [bold]{report.asymmetry}[/] {_ASYMMETRY_TEXT.get(report.asymmetry, '')}"
    )
    for note in report.notes:
        console.print(f"note: {note}")

    need = f" < -{_g(required_margin)}" if required_margin > 0 else " < 0"
    if failures:
        verdict = Text.assemble(("NOT STABLE", "bold red"), ": " + "; ".join(failures))
        style = "red"
    elif report.stable:
        verdict = Text.assemble(
            ("STABLE", "bold green"),
            f": all 24 eigenvalues have Re{need}; slowest Re = {report.margin:.3f} 1/s",
        )
        style = "green"
    else:
        bad = sum(1 for e in report.eigenvalues if e.real >= -required_margin)
        word = "INSUFFICIENT MARGIN" if report.margin < 0 else "NOT STABLE"
        verdict = Text.assemble(
            (word, "bold red"),
            f": {bad} of 24 eigenvalues have Re >= {-required_margin:g}; "
            f"largest Re = {report.margin:.3f} 1/s",
        )
        style = "red"
    console.print(Panel(verdict, border_style=style, expand=False))
