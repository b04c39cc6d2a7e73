"""The flight's end after the control stopped commanding (an abort, the hand-over to the autopilots'
LAND): what the bar and the vehicles did until at rest.

The control loop hands each such frame's estimate here (`EndMonitor.add`); the sequencer waits for
the rest with `fastest` (sequencer.Sequencer._until_at_rest); the summary's `end` is `finish`.
Measured from the mocap estimate (world ENU, z up), so it holds on hardware as in the SITL."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from flightapp.flight.estimator import StateEstimate
from flightapp.runtime.events import FlightEnd


def fastest(est: StateEstimate | None) -> float | None:
    """The fastest of the bar and both vehicles [m/s]; None without a valid estimate (a body lost:
    its stillness is not measured)."""
    if est is None or not est.valid:
        return None
    bodies = (est.bar, *est.vehicles)
    speed = max(float(np.linalg.norm(b.velocity)) for b in bodies)
    return speed if math.isfinite(speed) else None


# the touchdown: the bar's last TOUCHDOWN_BAND_M of height above where it came to rest. The bar
# tilts as it comes down, so one end meets the ground a few cm before its centre settles; its
# fastest descent over that band is the impact speed (SITL: within 10 % of the world's truth).
TOUCHDOWN_BAND_M = 0.15
_HISTORY = 12_000  # frames kept: 60 s at 200 Hz, more than the rest timeout after a 30 s LAND


class EndMonitor:
    """The bar's height and vertical speed after the control stopped: its touchdown speed and where
    it came to rest."""

    def __init__(self) -> None:
        self._z: deque[tuple[float, float]] = deque(maxlen=_HISTORY)  # (z, v_z) [m, m/s]
        self.bar_p: tuple[float, float, float] | None = None
        self.frames = 0

    def add(self, est: StateEstimate) -> None:
        self.frames += 1
        if not (est.valid and est.bar.seen):
            return
        p, v = est.bar.position, est.bar.velocity
        if not (np.all(np.isfinite(p)) and math.isfinite(float(v[2]))):
            return
        self.bar_p = (float(p[0]), float(p[1]), float(p[2]))
        self._z.append((float(p[2]), float(v[2])))

    def touchdown_speed(self) -> float | None:
        """The bar's fastest descent over its last TOUCHDOWN_BAND_M above its rest height [m/s];
        None when it was never that high while monitored (it was already on the ground)."""
        if not self._z:
            return None
        z_rest = self._z[-1][0]
        # back from the end: the frames since the bar was last above the band
        speeds: list[float] = []
        for z, vz in reversed(self._z):
            if z > z_rest + TOUCHDOWN_BAND_M:
                return max(0.0, *speeds) if speeds else None
            speeds.append(-vz)
        return None

    def finish(
        self, at_rest: bool, t_end: float, last_ref: tuple[float | None, ...] | None
    ) -> FlightEnd:
        err = None
        if self.bar_p is not None and last_ref is not None and None not in last_ref:
            ref = np.asarray(last_ref, dtype=float)
            err = float(np.linalg.norm(np.asarray(self.bar_p) - ref))
        return FlightEnd(
            at_rest=at_rest,
            t_end=t_end,
            bar_p=self.bar_p,
            bar_err_m=err,
            bar_touchdown_mps=self.touchdown_speed(),
        )
