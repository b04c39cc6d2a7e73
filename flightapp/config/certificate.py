"""The stability certificate as a load-time check: `flightapp fly` refuses a mission whose gains
`flightapp check` would call not stable, before any link opens (the preflight checks it again).

The same computation as `check`: core.analysis.analyze on the mission's parameters, gains and
m_hat, plus the saturated integral's equilibrium (eq. 14/15). Pure: no I/O.
"""

from __future__ import annotations

import os

from flightapp.config.documents import SYSTEM_KEYS
from flightapp.config.errors import ConfigIssue
from flightapp.config.loader import Mission
from flightapp.core.analysis import Condition, StabilityReport, analyze

# the base gain each closed-form condition bounds (core.analysis.conditions_and_thresholds); the
# physical ones (x.p2, y.p2) and the C5 Routh test name no single gain
_CONDITION_GAIN = {
    "x.kp": "kp_x",
    "x.kr": "k_r",
    "delta.kp": "kp_x",
    "y.kp": "kp_y",
    "y.kr": "k_r",
    "psi.kp": "kp_y",
    "psi.kp_psi": "kp_psi",
    "z.ki": "ki_z",
    "theta.ki": "ki_z",
}


def _slowest_motion(rep: StabilityReport) -> str:
    by = rep.eigenvalues_by_motion
    motions = {"longitudinal": by.longitudinal, "lateral": by.lateral, "vertical": by.vertical}
    return max(motions, key=lambda k: max((e.real for e in motions[k]), default=-float("inf")))


def _condition_text(c: Condition) -> str:
    return f"{c.name} ({c.text}: {c.value:.4g} against the limit {c.limit:.4g})"


def certificate_issues(mission: Mission) -> list[ConfigIssue]:
    """Why the mission's controller fails the certificate, as issues naming the gains' file and
    field (empty: it holds). ValueError / ArithmeticError from designing the gains propagate."""
    from flightapp.core.control import xi_star_saturated

    cfg = mission.config
    file = os.path.normpath(str(mission.config_path or mission.path))
    via = [ov.text for ov in mission.overrides if str(ov.path[0]) in SYSTEM_KEYS]
    suffix = f" (with --set {', '.join(via)})" if via else ""
    params, gains, m_hat = mission.system_params(), mission.gains(), mission.m_hat()
    issues: list[ConfigIssue] = []
    rep = analyze(params, gains, m_hat, mission.base_gains())
    if not rep.stable:
        field = "gains.base" if cfg.gains.base is not None else "gains.per_vehicle"
        failing = [c for c in rep.conditions if not c.satisfied] if rep.decoupling.satisfied else []
        names = {_CONDITION_GAIN.get(c.name) for c in failing}
        if cfg.gains.base is not None and len(names) == 1 and None not in names:
            field += f".{names.pop()}"
        reason = (
            "fails the stability certificate (what `flightapp check` computes): the slowest "
            f"eigenvalue has Re = {rep.margin:+.3f} 1/s, not < 0 ({_slowest_motion(rep)} motion)"
        )
        if failing:
            reason += "; unsatisfied: " + "; ".join(_condition_text(c) for c in failing)
        issues.append(ConfigIssue(file, field, reason + suffix))
    sats = mission.saturations()
    if sats.i_z is not None and xi_star_saturated(params, gains, m_hat, sats.i_z) is None:
        issues.append(
            ConfigIssue(
                file,
                "saturations.i_z",
                f"no equilibrium: the integral saturation {sats.i_z:g} m s cannot compensate the "
                f"bar-mass error m - m_hat = {params.m - m_hat:g} kg (eq. 14/15){suffix}",
            )
        )
    return issues
