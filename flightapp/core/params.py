"""Typed physical parameters and gains (paper section III, IV, VI).

All quantities in SI units. Vehicle index 0 is the paper's vehicle 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

G_STANDARD = 9.80665  # m/s^2


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """One UAV as the model sees it: a point mass on a cable of length l attached at d on the bar."""

    mass: float  # m_i [kg]
    cable_length: float  # l_i [m]
    d: float  # attachment point on the bar, signed distance from the bar's centre of mass along n [m]


@dataclass(frozen=True, slots=True)
class SystemParams:
    """Physical constants of the UAVs-bar system (section III)."""

    m: float  # bar mass [kg]
    J: float  # bar moment of inertia about its centre of mass, perpendicular to the bar [kg m^2]
    vehicles: tuple[VehicleParams, VehicleParams]
    g: float = G_STANDARD

    @property
    def m1(self) -> float:
        return self.vehicles[0].mass

    @property
    def m2(self) -> float:
        return self.vehicles[1].mass

    @property
    def l1(self) -> float:
        return self.vehicles[0].cable_length

    @property
    def l2(self) -> float:
        return self.vehicles[1].cable_length

    @property
    def d1(self) -> float:
        return self.vehicles[0].d

    @property
    def d2(self) -> float:
        return self.vehicles[1].d

    @property
    def symmetric_attachment(self) -> bool:
        """Remark 5: the closed forms of section VI assume d1 = -d2."""
        return abs(self.d1 + self.d2) <= 1e-12 * max(1.0, abs(self.d1))

    def with_bar_mass(self, m: float) -> SystemParams:
        return replace(self, m=m)


@dataclass(frozen=True, slots=True)
class VehicleGains:
    """Per-vehicle gains of the PID law, eq. 13, plus the attitude inner-loop gain of eq. 7."""

    k_r: float
    kp_x: float
    kd_x: float
    kp_y: float
    kd_y: float
    kp_psi: float
    kd_psi: float
    kp_z: float
    kd_z: float
    ki_z: float

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in self.__slots__}


@dataclass(frozen=True, slots=True)
class BaseGains:
    """The common ("base") gains from which eqs. 30, 33 and 35 derive each vehicle's gains."""

    k_r: float
    kp_x: float
    kd_x: float
    kp_y: float
    kd_y: float
    kp_psi: float
    kd_psi: float
    kp_z: float
    kd_z: float
    ki_z: float


@dataclass(frozen=True, slots=True)
class Saturations:
    """Saturation levels of eq. 14, sigma(x, s) = s x / sqrt(s^2 + x^2). None: unsaturated (eq. 13).

    Units: position [m], velocity [m/s], angular rate [rad/s], integral [m s].
    """

    p_x: float | None = None
    d_x: float | None = None
    p_y: float | None = None
    d_y: float | None = None
    omega_y: float | None = None
    p_z: float | None = None
    d_z: float | None = None
    i_z: float | None = None


@dataclass(frozen=True, slots=True)
class BarReference:
    """Desired bar pose (Remark 1): position p* (world, z-up) and heading psi* (n* horizontal)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0  # [rad], n* = (cos yaw, sin yaw, 0)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Everything the control law needs besides the state."""

    params: SystemParams
    gains: tuple[VehicleGains, VehicleGains]
    m_hat: float  # expected bar mass used in the feedforward (eq. 11 with m = m_hat)
    saturations: Saturations = field(default_factory=Saturations)
