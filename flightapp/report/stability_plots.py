"""`flightapp check --plot DIR`: the stability figures of a mission (PNG, matplotlib Agg).

    eigenvalues.png         the 24 eigenvalues in the complex plane by motion, with the margin line
    region_kpx_kr.png       stability region over (kp_x, k_r), closed-form thresholds, mission point
    region_kpy_kr.png       the same over (kp_y, k_r)
    asymmetry.png           margin over m1/m2 and l1/l2 with Remark 7's good / bad regions (Fig. 4)
    root_locus_GAIN.png     the 24 eigenvalues as one base gain sweeps its range

The numbers come from flightapp.core (analysis, maps, thresholds); this module only draws.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flightapp.config.loader import Mission
from flightapp.core.analysis import StabilityReport, conditions_and_thresholds
from flightapp.core.maps import MOTIONS, asymmetry_map, root_locus, stability_region
from flightapp.core.params import BaseGains, VehicleGains
from flightapp.core.thresholds import numeric_thresholds

COLOURS = {"longitudinal": "tab:blue", "lateral": "tab:orange", "vertical": "tab:green"}
MOTION_LABEL = {
    "longitudinal": "longitudinal (x, delta)",
    "lateral": "lateral (y, psi)",
    "vertical": "vertical (z, theta)",
}
GAIN_UNIT = {"k_r": "1/s", "ki_z": "1/s³"}
GRID = 61
DPI = 110


def _unit(gain: str) -> str:
    return GAIN_UNIT.get(gain, "1/s" if gain.startswith("kd") else "1/s²")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_check_figures(
    out: Path,
    mission: Mission,
    gains: tuple[VehicleGains, VehicleGains],
    report: StabilityReport,
    locus_gain: str = "kp_y",
) -> list[Path]:
    """Write every figure into `out` (an existing directory); returns the paths written."""
    base = mission.base_gains() or report.decoupling.base
    params, m_hat = mission.system_params(), mission.m_hat()
    name = mission.name
    paths = [
        eigenvalue_figure(out / "eigenvalues.png", name, report),
        region_figure(out / "region_kpx_kr.png", name, params, base, m_hat, "kp_x"),
        region_figure(out / "region_kpy_kr.png", name, params, base, m_hat, "kp_y"),
        asymmetry_figure(out / "asymmetry.png", name, params, base, m_hat),
        locus_figure(out / f"root_locus_{locus_gain}.png", name, params, base, m_hat, locus_gain),
    ]
    return paths


def eigenvalue_figure(path: Path, name: str, report: StabilityReport) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    me = report.eigenvalues_by_motion
    for motion in MOTIONS:
        e = np.array(getattr(me, motion))
        ax.scatter(e.real, e.imag, s=46, color=COLOURS[motion], label=MOTION_LABEL[motion],
                   edgecolor="black", linewidth=0.5, zorder=3)  # fmt: skip
    ax.axvline(0.0, color="black", linewidth=1.0)
    ax.axvline(report.margin, color="red", linestyle="--", linewidth=1.2,
               label=f"margin: slowest Re = {report.margin:.3f} 1/s")  # fmt: skip
    ax.axhline(0.0, color="grey", linewidth=0.6)
    ax.set_xlabel("Re λ [1/s]")
    ax.set_ylabel("Im λ [rad/s]")
    verdict = "stable" if report.stable else "NOT stable"
    ax.set_title(f"{name}: the 24 eigenvalues of the linearized closed loop ({verdict})")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    return _save(plt, fig, path)


def region_figure(
    path: Path, name: str, params: Any, base: BaseGains, m_hat: float, kp: str
) -> Path:
    """Stability region over (kp, k_r) with the closed-form thresholds (section VI)."""
    plt = _pyplot()
    kd = "kd_x" if kp == "kp_x" else "kd_y"
    k0, r0 = float(getattr(base, kp)), base.k_r
    xs = np.linspace(min(-0.5, -abs(k0)), max(3.0 * k0, 1.0), GRID)
    ys = np.linspace(0.05, max(3.0 * r0, 2.0), GRID)
    margin = stability_region(params, base, m_hat, kp, xs, "k_r", ys)
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    lim = float(np.nanmax(np.abs(margin)))
    levels = np.linspace(-lim, lim, 41)
    cs = ax.contourf(xs, ys, margin, levels=levels, cmap="RdYlGn_r")
    fig.colorbar(cs, ax=ax, label="margin: largest Re of the 24 eigenvalues [1/s]")
    ax.contour(xs, ys, margin, levels=[0.0], colors="black", linewidths=2.0)
    handles = [plt.Line2D([], [], color="black", linewidth=2.0,
                          label="numeric boundary (margin = 0)")]  # fmt: skip
    # closed forms: kp > -f_p p1 (a vertical line) and k_r > kp/kd (a line through the origin)
    closed = conditions_and_thresholds(params, base)[1]
    kp_min = closed.kp_x_min if kp == "kp_x" else closed.kp_y_min
    if kp_min is not None:
        ax.axvline(kp_min, color="blue", linestyle="--", linewidth=1.5)
        handles.append(plt.Line2D([], [], color="blue", linestyle="--",
                                  label=f"closed form {kp}_min = {kp_min:.3g} {_unit(kp)}"))  # fmt: skip
    else:
        num = numeric_thresholds(params, base, m_hat)
        v = num.kp_x_min if kp == "kp_x" else num.kp_y_min
        if v is not None:
            ax.axvline(v, color="blue", linestyle=":", linewidth=1.5)
            handles.append(plt.Line2D([], [], color="blue", linestyle=":",
                                      label=f"{kp}_min = {v:.3g} {_unit(kp)} (numeric; no closed form)"))  # fmt: skip
    kdv = float(getattr(base, kd))
    if kdv > 0:
        ax.plot(xs, xs / kdv, color="purple", linestyle="--", linewidth=1.5)
        handles.append(plt.Line2D([], [], color="purple", linestyle="--",
                                  label=f"closed form k_r = {kp}/{kd} ({kd} = {kdv:.3g} 1/s)"))  # fmt: skip
    ax.plot([k0], [r0], marker="*", markersize=16, color="white", markeredgecolor="black",
            linestyle="none")  # fmt: skip
    handles.append(plt.Line2D([], [], marker="*", markersize=12, color="white",
                              markeredgecolor="black", linestyle="none",
                              label=f"mission: {kp} = {k0:.3g}, k_r = {r0:.3g}"))  # fmt: skip
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_xlabel(f"base {kp} [{_unit(kp)}]")
    ax.set_ylabel("attitude gain k_r [1/s]")
    motion = "longitudinal" if kp == "kp_x" else "lateral"
    ax.set_title(f"{name}: stability region over ({kp}, k_r), {motion} thresholds\n"
                 f"(other base gains fixed; green = stable)", fontsize=11)  # fmt: skip
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    return _save(plt, fig, path)


def asymmetry_figure(path: Path, name: str, params: Any, base: BaseGains, m_hat: float) -> Path:
    """Margin over (l1/l2, m1/m2) with the exact good / bad regions of Remark 7."""
    plt = _pyplot()
    mr0, cr0 = params.m1 / params.m2, params.l1 / params.l2
    mrs = np.geomspace(min(0.25, mr0 / 2), max(4.0, 2 * mr0), 45)
    crs = np.geomspace(min(0.4, cr0 / 1.5), max(2.5, 1.5 * cr0), 45)
    amap = asymmetry_map(params, base, m_hat, mrs, crs)
    fig, ax = plt.subplots(figsize=(7.5, 5.8))
    lim = float(np.nanmax(np.abs(amap.margin)))
    cs = ax.contourf(crs, mrs, amap.margin, levels=np.linspace(-lim, lim, 41), cmap="RdYlGn_r")
    fig.colorbar(cs, ax=ax, label="margin with the designed gains [1/s]")
    ax.contour(crs, mrs, amap.margin, levels=[0.0], colors="black", linewidths=2.0)
    # bad where min(p1_x, p1_y) < 0: hatched, bounded by its (smooth) zero contour
    lo_p1 = float(np.min(amap.p1_min))
    if lo_p1 < 0:
        ax.contourf(crs, mrs, amap.p1_min, levels=[lo_p1 - 1.0, 0.0], colors="none", hatches=["//"])
    ax.contour(crs, mrs, amap.p1_min, levels=[0.0], colors="navy", linewidths=1.2)
    ax.plot([cr0], [mr0], marker="*", markersize=16, color="white", markeredgecolor="black")
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import FixedLocator, NullFormatter, StrMethodFormatter

    for axis, lo, hi in ((ax.xaxis, crs[0], crs[-1]), (ax.yaxis, mrs[0], mrs[-1])):
        ticks = [t for t in (0.25, 0.4, 0.5, 0.67, 0.8, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0)
                 if lo <= t <= hi]  # fmt: skip
        axis.set_major_locator(FixedLocator(ticks))
        axis.set_major_formatter(StrMethodFormatter("{x:g}"))
        axis.set_minor_formatter(NullFormatter())
    handles = [
        plt.Line2D([], [], color="black", linewidth=2.0, label="margin = 0"),
        plt.matplotlib.patches.Patch(
            facecolor="white",
            edgecolor="navy",
            hatch="//",
            label="bad asymmetry: some p1 < 0 (kp needs a floor > 0)",
        ),
        plt.matplotlib.patches.Patch(
            facecolor="white", edgecolor="navy", label="good asymmetry: every p1 >= 0"
        ),
        plt.Line2D(
            [],
            [],
            marker="*",
            markersize=12,
            color="white",
            markeredgecolor="black",
            linestyle="none",
            label=f"mission: l1/l2 = {cr0:.3g}, m1/m2 = {mr0:.3g}",
        ),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_xlabel("cable-length ratio l1/l2 [-] (l1 + l2 kept)")
    ax.set_ylabel("mass ratio m1/m2 [-] (m1 + m2 kept)")
    ax.set_title(f"{name}: margin over the vehicles' asymmetry, Remark 7 (Fig. 4)\n"
                 "exact: bad iff (l2 - l1)(l1 m1 - l2 m2) < 0 or (l1 - l2) N > 0", fontsize=11)  # fmt: skip
    return _save(plt, fig, path)


def locus_figure(
    path: Path, name: str, params: Any, base: BaseGains, m_hat: float, gain: str
) -> Path:
    """Root locus of the 24 eigenvalues as base `gain` sweeps 0.1x .. 3x its value (0 .. 3 if 0)."""
    plt = _pyplot()
    k0 = float(getattr(base, gain))
    top = 3.0 * k0 if k0 > 0 else 3.0
    values = np.linspace(0.1 * k0 if gain == "k_r" else 0.0, top, 80)
    eig, motion = root_locus(params, base, m_hat, gain, values)
    eig0, _ = root_locus(params, base, m_hat, gain, [k0])
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    vv = np.repeat(values[:, None], eig.shape[1], axis=1)
    sc = ax.scatter(eig.real.ravel(), eig.imag.ravel(), c=vv.ravel(), s=7, cmap="viridis")
    fig.colorbar(sc, ax=ax, label=f"base {gain} [{_unit(gain)}]")
    for k, m in enumerate(MOTIONS):
        sel = motion == k
        ax.scatter(eig0[0, sel].real, eig0[0, sel].imag, marker="x", s=60, color=COLOURS[m],
                   linewidths=2, label=f"mission ({gain} = {k0:.3g}): {MOTION_LABEL[m]}", zorder=3)  # fmt: skip
    ax.axvline(0.0, color="black", linewidth=1.0)
    ax.axhline(0.0, color="grey", linewidth=0.6)
    ax.set_xlabel("Re λ [1/s]")
    ax.set_ylabel("Im λ [rad/s]")
    ax.set_title(f"{name}: root locus of the 24 eigenvalues, base {gain} from "
                 f"{values[0]:.3g} to {values[-1]:.3g} {_unit(gain)}", fontsize=11)  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(plt, fig, path)
