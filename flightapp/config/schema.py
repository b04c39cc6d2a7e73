"""Typed config and mission documents (format_version 1), pydantic v2, strict: one module per section.

    fields.py     strict number/text types, the `Strict` base, FieldIssues (sub-field errors)
    vehicle.py    vehicles: thrust model, autopilot link      bar.py    bar: mass, length, inertia
    gains.py      gains, saturations, m_hat                    plan.py   plan: steps, timing rules
    mocap.py      mocap                                        safety.py safety: geofence, limits
    sim.py        sim: disturbances, faults                    documents.py  SystemConfig, MissionConfig

Units are SI except where a field name says otherwise (yaw_deg, max_tilt_deg, rate_hz). Relational
checks (d1 != d2, attachment points on the bar, ...) are made once the fields they relate are
themselves valid; they raise `FieldIssues`, which names the exact sub-field. The models convert to
the core dataclasses (flightapp.core.params); the loader wraps a validated document in
`flightapp.config.loader.Mission`. This module re-exports every section's names, so that
`from flightapp.config.schema import X` keeps working.
"""

from flightapp.config.bar import BarConfig, BarGeometry, PointMass
from flightapp.config.documents import (
    FORMAT_VERSION,
    MISSION_ONLY_KEYS,
    SYSTEM_KEYS,
    MissionConfig,
    SystemConfig,
)
from flightapp.config.fields import (
    FieldIssues,
    Fraction,
    Identifier,
    Loc,
    NonEmptyText,
    NonNegative,
    Percent,
    Positive,
    Real,
    Strict,
    Text,
    Vec3,
)
from flightapp.config.gains import GAIN_NAMES, GainsConfig, GainSet, MHat, SaturationsConfig
from flightapp.config.mocap import (
    MOCAP_TRANSPORTS,
    AxisName,
    MocapConfig,
    PortNumber,
    default_mocap,
)
from flightapp.config.plan import GotoStep, HoldStep, LandStep, Plan, PlanStep
from flightapp.config.safety import Geofence, SafetyConfig
from flightapp.config.sim import FaultKind, SimConfig, SimDisturbance, SimFault
from flightapp.config.vehicle import AutopilotLink, ThrustModelConfig, VehicleConfig, off_bar_reason
from flightapp.flight.plan import StepKind, TimedStep

__all__ = [
    "FORMAT_VERSION",
    "GAIN_NAMES",
    "MISSION_ONLY_KEYS",
    "MOCAP_TRANSPORTS",
    "SYSTEM_KEYS",
    "AutopilotLink",
    "AxisName",
    "BarConfig",
    "BarGeometry",
    "FaultKind",
    "FieldIssues",
    "Fraction",
    "GainSet",
    "GainsConfig",
    "Geofence",
    "GotoStep",
    "HoldStep",
    "Identifier",
    "LandStep",
    "Loc",
    "MHat",
    "MissionConfig",
    "MocapConfig",
    "NonEmptyText",
    "NonNegative",
    "Percent",
    "Plan",
    "PlanStep",
    "PointMass",
    "PortNumber",
    "Positive",
    "Real",
    "SafetyConfig",
    "SaturationsConfig",
    "SimConfig",
    "SimDisturbance",
    "SimFault",
    "StepKind",
    "Strict",
    "SystemConfig",
    "Text",
    "ThrustModelConfig",
    "TimedStep",
    "Vec3",
    "VehicleConfig",
    "default_mocap",
    "off_bar_reason",
]
