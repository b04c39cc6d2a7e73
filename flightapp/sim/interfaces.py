"""The seam between the physics and the mock autopilots (one VehiclePort per vehicle).

The physics owns truth in the world frame (ENU, z up, SI). A mock autopilot reads the vehicle's
state through its port, and writes actuator-level intent back: armed, the attitude its own attitude
controller is tracking, and the normalized collective thrust. The autopilot does the NED/FRD
conversions on its side; the physics never sees MAVLink frames.

Two implementations sit behind it (as Crazyswarm2 has a null backend beside the physics one):
- the full UAVs-bar physics (flightapp.sim.physics), vehicles tethered to the bar;
- a free point-mass vehicle with perfect attitude tracking, for autopilot tests without a bar.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating]


@dataclass(frozen=True, slots=True)
class VehicleTruth:
    """True state of one vehicle, world frame ENU / body FLU."""

    t: float  # sim time [s]
    position: FloatArray  # [m], ENU
    velocity: FloatArray  # [m/s], ENU
    attitude: FloatArray  # rotation matrix body FLU -> world ENU (3x3); body z = thrust direction
    angular_rate_body: FloatArray  # [rad/s], FLU
    on_ground: bool
    thrust_n: float  # thrust currently produced [N]


@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """What the autopilot's inner loops ask of the airframe.

    attitude: desired rotation body FLU -> world ENU; the physics tracks it with the vehicle's
    attitude loop (eq. 7 for the thrust direction, first order in yaw). throttle: normalized
    collective thrust in [0, 1], mapped to force by the vehicle's ThrustModel (with motor lag).
    """

    armed: bool
    attitude: FloatArray
    throttle: float


class VehiclePort(Protocol):
    """One vehicle as an autopilot sees its airframe and sensors."""

    def truth(self) -> VehicleTruth: ...

    def command(self, cmd: ActuatorCommand) -> None: ...
