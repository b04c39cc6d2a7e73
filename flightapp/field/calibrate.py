"""Thrust-model calibration from a flight log (`flightapp calibrate LOG`).

In steady windows (small vertical velocity and acceleration) the force each vehicle actually
produced follows from Newton on the vehicle: U_i r_i = m_i (v_i' + g e3) + T_i n_i (section III),
with T_i = 0 while the cable is slack (the top of the take-off, no load) and the paper's tension
while the bar is carried (the plan). Each window gives a point (throttle sent, force produced); the
model of flightapp.core.thrust, F = F_max ((1 - a) t + a t^2), is linear in (F_max (1 - a), F_max a),
so a least-squares fit gives F_max and the curve a. At least two distinct load levels are needed
(no load and the bar) for both parameters; with one, only F_max is fitted at the configured curve.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flightapp.core.params import SystemParams
from flightapp.flight.profile import Phase
from flightapp.log.flightlog import read_channel
from flightapp.log.records import CONTROL, V3, ControlRecord

G = 9.80665


@dataclass(frozen=True, slots=True)
class OperatingPoint:
    phase: str
    throttle: float  # mean normalized throttle sent
    force_n: float  # mean force produced [N]
    samples: int


@dataclass(frozen=True, slots=True)
class ThrustCalibration:
    vehicle_id: str
    max_thrust_n: float
    curve: float
    hover_throttle_loaded: (
        float | None
    )  # throttle that carries the vehicle and its share of the bar
    residual_rms_n: float
    points: tuple[OperatingPoint, ...]
    fitted_curve: bool  # False: only max_thrust_n fitted (one load level), curve kept


MIN_THROTTLE_SPREAD = 0.25
ACC_BASELINE_S = 0.25  # accelerations from velocities this far apart (one cycle is too noisy)


def _vec(v: V3) -> NDArray[np.floating]:
    return np.asarray(v, dtype=float)  # a null (not finite when written) as NaN


def _windows(params: SystemParams, log: Path) -> list[list[tuple[Phase, float, float]]]:
    """Per vehicle: (phase, throttle, force) samples in steady flight."""
    out: list[list[tuple[Phase, float, float]]] = [[], []]
    recent: deque[ControlRecord] = deque()
    d1, d2 = params.d1, params.d2
    static = (params.m * params.g * d2 / (d2 - d1), params.m * params.g * d1 / (d1 - d2))
    for _t, d in read_channel(log, CONTROL):
        if d.u is None or d.phase not in (Phase.TAKEOFF, Phase.PLAN):
            recent.clear()
            continue
        t = d.t
        recent.append(d)
        while len(recent) > 1 and t - recent[1].t >= ACC_BASELINE_S:
            recent.popleft()
        old = recent[0]
        dt = t - old.t
        if dt < 0.8 * ACC_BASELINE_S:
            continue
        for i in (0, 1):
            v = _vec(d.vehicles[i].v)
            acc = (v - _vec(old.vehicles[i].v)) / dt
            p = _vec(d.vehicles[i].p)
            thrust = d.setpoints[i].thrust
            if thrust is None or not (np.isfinite(acc).all() and np.isfinite(p).all()):
                continue  # a value that was not finite: no sample
            if abs(v[2]) > 0.05 or float(np.linalg.norm(acc)) > 0.3:
                continue
            m = params.vehicles[i].mass
            f = m * (acc + np.array([0.0, 0.0, G]))
            if d.phase is Phase.PLAN:  # the cable pulls the vehicle towards the bar with T_i
                q = p - (_vec(d.bar.p) + params.vehicles[i].d * _vec(d.bar.n))
                # the static split of the bar's weight (eq. 11), not the paper's tension formula: that
                # one uses the commanded forces, which are wrong exactly when the thrust model is
                bar_speed = float(np.linalg.norm(_vec(d.bar.v)))
                if not bar_speed <= 0.05 or not np.isfinite(q).all():
                    continue
                f = f + static[i] * q / float(np.linalg.norm(q))
            elif p[2] < 0.5 * params.vehicles[i].cable_length:
                continue  # take-off: only the hover at its top counts (on the ground, the ground pushes)
            out[i].append((d.phase, thrust, float(np.linalg.norm(f))))
    return out


def calibrate(
    params: SystemParams, vehicle_ids: tuple[str, str], log: Path, curve_prior: tuple[float, float]
) -> tuple[ThrustCalibration, ThrustCalibration]:
    samples = _windows(params, log)
    out = []
    for i in (0, 1):
        s = samples[i]
        if len(s) < 20:
            raise ValueError(
                f"{log}: {vehicle_ids[i]}: only {len(s)} steady samples; fly a hover mission (take-off, plan, land)"
            )
        pts = []
        for phase in (Phase.TAKEOFF, Phase.PLAN):
            sel = [(t, f) for ph, t, f in s if ph is phase]
            if len(sel) >= 10:
                arr = np.array(sel)
                pts.append(
                    OperatingPoint(
                        phase.value, float(arr[:, 0].mean()), float(arr[:, 1].mean()), len(sel)
                    )
                )
        t = np.array([x[1] for x in s])
        f = np.array([x[2] for x in s])
        # two load levels close in throttle make the curve ill-conditioned: fit it only when they
        # are far apart (e.g. a flight alone and one with the bar); otherwise keep the configured one
        fitted = len(pts) >= 2 and abs(pts[0].throttle - pts[1].throttle) > MIN_THROTTLE_SPREAD
        if fitted:
            A = np.column_stack([t, t * t])
            (c1, c2), *_ = np.linalg.lstsq(A, f, rcond=None)
            fmax = float(c1 + c2)
            a = float(min(1.0, max(0.0, c2 / fmax)))
        else:
            a = curve_prior[i]
            basis = (1 - a) * t + a * t * t
            fmax = float((basis @ f) / (basis @ basis))
        pred = fmax * ((1 - a) * t + a * t * t)
        rms = float(np.sqrt(np.mean((pred - f) ** 2)))
        loaded = next((p for p in pts if p.phase == "plan"), None)
        hover_t = None
        if loaded is not None:
            target = loaded.force_n / fmax
            hover_t = (
                target
                if a < 1e-9
                else (-(1 - a) + math.sqrt((1 - a) ** 2 + 4 * a * target)) / (2 * a)
            )
        out.append(ThrustCalibration(vehicle_ids[i], fmax, a, hover_t, rms, tuple(pts), fitted))
    return out[0], out[1]


def write_back(config: Path, results: tuple[ThrustCalibration, ...]) -> list[str]:
    """Replace each vehicle's one-line `thrust: {...}` mapping in the config file, keeping the rest of
    the file (comments included) as it is (flightapp.config.textedit). Refuses, naming the vehicle,
    when the line is not found."""
    from flightapp.config.textedit import list_entry, set_value

    lines = config.read_text().splitlines(keepends=True)
    changed = []
    for cal in results:
        span = list_entry(lines, cal.vehicle_id)
        if span is None:
            raise ValueError(f"{config}: no vehicle entry `- id: {cal.vehicle_id}`")
        text = f"{{max_thrust_n: {cal.max_thrust_n:.2f}, curve: {cal.curve:.3f}}}"
        if not set_value(lines, span, "thrust", text, "calibrated by flightapp calibrate"):
            raise ValueError(
                f"{config}: vehicle {cal.vehicle_id}: no one-line `thrust: {{...}}` mapping to rewrite"
            )
        changed.append(cal.vehicle_id)
    config.write_text("".join(lines))
    return changed
