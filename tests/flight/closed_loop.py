"""A world for the flight-logic tests: the core model as the plant, closed through the estimator and
the FlightController (sample-and-hold at the control rate), integrated with RK4."""

from __future__ import annotations

import numpy as np

from flightapp import frames
from flightapp.core import model as M
from flightapp.core.params import ControllerConfig
from flightapp.flight.cycle import CycleOutput, FlightController, MotionCommand
from flightapp.flight.estimator import MocapEstimator, Pose


def poses_from_state(z: np.ndarray) -> tuple[Pose, Pose, Pose]:
    n = z[M.N] / np.linalg.norm(z[M.N])
    # bar body: x along n, z as close to world up as possible
    up = np.array([0.0, 0.0, 1.0])
    y = np.cross(up, n)
    y /= np.linalg.norm(y)
    R_bar = np.column_stack([n, y, np.cross(n, y)])
    bar = Pose(z[M.P].copy(), frames.rot_to_quat(R_bar))
    vs = []
    for i in (0, 1):
        R = frames.thrust_dir_yaw_to_rot(z[M.THR[i]], 0.0)
        vs.append(Pose(z[M.POS[i]].copy(), frames.rot_to_quat(R)))
    return bar, vs[0], vs[1]


def rk4(f, z: np.ndarray, dt: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    k1 = f(z)
    k2 = f(z + 0.5 * dt * k1)
    k3 = f(z + 0.5 * dt * k2)
    k4 = f(z + dt * k3)
    return z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)  # type: ignore[no-any-return]


def simulate(
    cfg: ControllerConfig,
    ctrl: FlightController,
    z0: np.ndarray,
    cmd: MotionCommand,
    t_end: float,
    rate_hz: float = 100.0,
    substeps: int = 4,
) -> tuple[np.ndarray, list[CycleOutput]]:
    est = MocapEstimator(rate_hz=rate_hz, bandwidth_hz=10.0)
    att = M.AttitudeLoop(cfg.gains[0].k_r, cfg.gains[1].k_r)
    z = z0.copy()
    outs: list[CycleOutput] = []
    dt = 1.0 / rate_hz
    n = round(t_end * rate_hz)
    for k in range(n):
        t = k * dt
        est.update(t, *poses_from_state(z))
        out = ctrl.step(t, est.estimate(t), cmd)
        outs.append(out)
        u = out.u_world
        h = dt / substeps
        for _ in range(substeps):
            z = rk4(lambda s, u=u: M.vector_field(s, u, cfg.params, att), z, h)
        # keep the plant on the manifold (the model's own invariance, up to RK4 error)
        z[M.N] /= np.linalg.norm(z[M.N])
        for sl in M.THR:
            z[sl] /= np.linalg.norm(z[sl])
    return z, outs
