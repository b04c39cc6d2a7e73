"""Per-vehicle thrust model: normalized throttle t in [0, 1] <-> thrust force [N].

PX4's THR_MDL_FAC form: F = F_max ((1 - a) t + a t^2), a in [0, 1] (a = 0 linear; real props are
close to quadratic in throttle ~ rpm, PX4 suggests a ~ 0.3-0.7 for ESCs without rpm control).
The flight runtime inverts it (force -> throttle); the simulator applies it (throttle -> force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ThrustModel:
    max_thrust: float  # F_max [N] at t = 1
    curve: float = 0.0  # a, PX4 THR_MDL_FAC

    def force(self, throttle: float) -> float:
        t = min(1.0, max(0.0, throttle))
        return self.max_thrust * ((1.0 - self.curve) * t + self.curve * t * t)

    def throttle(self, force: float) -> float:
        """Inverse of force(), clamped to [0, 1]."""
        f = min(1.0, max(0.0, force / self.max_thrust))
        a = self.curve
        if a < 1e-9:
            return f
        # a t^2 + (1 - a) t - f = 0, positive root
        b = 1.0 - a
        return min(1.0, max(0.0, (-b + math.sqrt(b * b + 4 * a * f)) / (2 * a)))

    def hover_throttle(self, weight_n: float) -> float:
        return self.throttle(weight_n)
