"""Typed config and mission documents (format_version 1), pydantic v2, strict.

Every model forbids unknown keys and reads numbers strictly (a quoted "2.2" is not a number, nor is
true). Units are SI except where a field name says otherwise (yaw_deg, max_tilt_deg, rate_hz).
Relational checks (d1 != d2, attachment points on the bar, ...) are made once the fields they relate
are themselves valid; they raise `FieldIssues`, which names the exact sub-field, so that the loader
can report e.g. `vehicles[1].d` rather than `vehicles`.

The models convert to the core dataclasses (flightapp.core.params) with `to_core`-style methods; the
loader wraps a validated document in `flightapp.config.loader.Mission`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationInfo,
    field_validator,
    model_validator,
)

from flightapp.core.params import (
    G_STANDARD,
    BarReference,
    BaseGains,
    Saturations,
    SystemParams,
    VehicleGains,
    VehicleParams,
)
from flightapp.core.thrust import ThrustModel

FORMAT_VERSION = 1

Loc = tuple[str | int, ...]


class FieldIssues(ValueError):
    """Raised by validators to report problems at sub-paths of the validated value."""

    def __init__(self, issues: list[tuple[Loc, str]]) -> None:
        self.issues = issues
        super().__init__("; ".join(reason for _, reason in issues))


def _raise(issues: list[tuple[Loc, str]]) -> None:
    if issues:
        raise FieldIssues(issues)


Real = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
Percent = Annotated[int, Field(strict=True, ge=0, le=100)]  # [%], a whole number
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=1)]  # (0, 1]
Text = Annotated[str, Field(strict=True)]
NonEmptyText = Annotated[str, Field(strict=True, min_length=1)]
Identifier = Annotated[str, Field(strict=True, pattern=r"^[A-Za-z][A-Za-z0-9_-]*$", max_length=32)]
Vec3 = tuple[Real, Real, Real]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _fmt(x: float) -> str:
    return f"{x:.6g}"


# --------------------------------------------------------------------------------------- vehicles


class ThrustModelConfig(Strict):
    """Normalized throttle -> thrust, PX4's THR_MDL_FAC form (flightapp.core.thrust.ThrustModel)."""

    max_thrust_n: Positive = Field(description="total thrust at full throttle [N]")
    curve: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)] = Field(
        0.0, description="a in F = F_max ((1 - a) t + a t^2); 0 linear, 1 quadratic"
    )

    def to_core(self) -> ThrustModel:
        return ThrustModel(max_thrust=self.max_thrust_n, curve=self.curve)


_MAVSDK_URL = re.compile(r"^(udp|udpin|udpout|tcp|tcpin|tcpout|serial)://\S*$")


class AutopilotLink(Strict):
    """How the ground station talks to this vehicle's autopilot."""

    backend: Literal["mavsdk", "pymavlink"]
    flavour: Literal["px4", "ardupilot"]
    url: NonEmptyText = Field(
        description="udpin://HOST:PORT (listen; PX4 SITL sends to 14540+i) or udpout://HOST:PORT; "
        "mavsdk also takes tcpout://host:5760 and serial:///dev/ttyUSB0:57600"
    )
    system_id: Annotated[int, Field(strict=True, ge=1, le=255)] = 1
    component_id: Annotated[int, Field(strict=True, ge=0, le=255)] = 1
    signing_key_file: NonEmptyText | None = Field(
        None,
        description="MAVLink 2 signing: a file holding the 32-byte key as 64 hex digits (relative "
        "to the mission file); pymavlink backend only. The key itself never goes in YAML or logs",
    )
    signing_key_env: NonEmptyText | None = Field(
        None, description="MAVLink 2 signing: the environment variable holding the key (64 hex)"
    )

    @model_validator(mode="after")
    def _signing(self) -> AutopilotLink:
        if self.signing_key_file is not None and self.signing_key_env is not None:
            _raise([(("signing_key_file",), "give signing_key_file or signing_key_env, not both")])
        if self.backend == "mavsdk" and (self.signing_key_file or self.signing_key_env):
            field = "signing_key_file" if self.signing_key_file else "signing_key_env"
            _raise(
                [
                    (
                        (field,),
                        "the mavsdk backend cannot sign (MAVSDK has no MAVLink 2 signing API); "
                        "flightapp refuses rather than fly unsigned: use the pymavlink backend",
                    )
                ]
            )
        return self

    @property
    def signed(self) -> bool:
        return self.signing_key_file is not None or self.signing_key_env is not None

    @model_validator(mode="after")
    def _url_matches_backend(self) -> AutopilotLink:
        if self.backend == "mavsdk" and not _MAVSDK_URL.match(self.url):
            _raise(
                [
                    (
                        ("url",),
                        f"{self.url!r} is not a MAVSDK connection url "
                        "(e.g. udpin://0.0.0.0:14540, tcpout://127.0.0.1:5760, serial:///dev/ttyACM0:57600)",
                    )
                ]
            )
        if self.backend == "pymavlink":
            from flightapp.mavlink.url import parse_udp_url

            try:
                parse_udp_url(self.url)
            except ValueError as exc:
                _raise(
                    [
                        (
                            ("url",),
                            f"{exc} (the pymavlink backend speaks UDP: udpin://0.0.0.0:14550 or "
                            "udpout://192.168.1.10:14555)",
                        )
                    ]
                )
        return self


class VehicleConfig(Strict):
    """One multirotor: the model's point mass on a cable (section III) plus its hardware."""

    id: Identifier = Field(description="short name, used in --set paths and gains.per_vehicle")
    description: Text = ""
    mass: Positive = Field(description="m_i [kg]")
    cable_length: Positive = Field(description="l_i [m]")
    d: Real = Field(description="attachment point on the bar, signed, from its centre of mass [m]")
    thrust: ThrustModelConfig
    link: AutopilotLink

    @field_validator("d")
    @classmethod
    def _on_the_bar(cls, d: float, info: ValidationInfo) -> float:
        # The loader passes the raw bar length (when it is a valid number) in the validation context,
        # so that this check runs even when another field of the system is invalid.
        length = (info.context or {}).get("bar_length")
        if isinstance(length, float) and (reason := off_bar_reason(d, length)):
            raise ValueError(reason)
        return d


def off_bar_reason(d: float, length: float) -> str | None:
    if abs(d) > length / 2 + 1e-12:
        return f"{_fmt(d)} m is off the bar (|d| <= bar.length/2 = {_fmt(length / 2)} m)"
    return None


# -------------------------------------------------------------------------------------------- bar


class PointMass(Strict):
    mass: Positive = Field(description="[kg]")
    position: Real = Field(description="along the bar, signed, from the rod's centre [m]")


class BarGeometry(Strict):
    """A uniform rod plus point masses; J = rod_mass L^2 / 12 + sum m_k x_k^2."""

    rod_mass: NonNegative | None = Field(
        None, description="uniform rod [kg]; default: bar.mass minus the point masses"
    )
    point_masses: list[PointMass] = Field(default_factory=list)


class BarConfig(Strict):
    mass: Positive = Field(description="m [kg], everything rigidly attached to the bar")
    length: Positive = Field(description="[m]")
    inertia: Positive | None = Field(
        None, description="J about the centre of mass, perpendicular to the bar [kg m^2]"
    )
    geometry: BarGeometry | None = None

    @model_validator(mode="after")
    def _inertia_xor_geometry(self) -> BarConfig:
        if (self.inertia is None) == (self.geometry is None):
            _raise(
                [((), "give exactly one of 'inertia' (kg m^2) or 'geometry' (rod + point masses)")]
            )
        geo = self.geometry
        if geo is None:
            return self
        issues: list[tuple[Loc, str]] = []
        half = self.length / 2
        for k, pm in enumerate(geo.point_masses):
            if abs(pm.position) > half + 1e-12:
                issues.append(
                    (
                        (("geometry", "point_masses", k, "position")),
                        f"{_fmt(pm.position)} m is off the bar (|position| <= length/2 = {_fmt(half)} m)",
                    )
                )
        points = sum(pm.mass for pm in geo.point_masses)
        rod = self.mass - points if geo.rod_mass is None else geo.rod_mass
        if geo.rod_mass is None and rod < -1e-9:
            issues.append(
                (
                    ("geometry", "point_masses"),
                    f"the point masses ({_fmt(points)} kg) weigh more than the bar ({_fmt(self.mass)} kg)",
                )
            )
        if geo.rod_mass is not None and abs(rod + points - self.mass) > 1e-6 * max(1.0, self.mass):
            issues.append(
                (
                    ("geometry", "rod_mass"),
                    f"rod {_fmt(rod)} kg + point masses {_fmt(points)} kg = {_fmt(rod + points)} kg "
                    f"differs from bar.mass = {_fmt(self.mass)} kg",
                )
            )
        moment = sum(pm.mass * pm.position for pm in geo.point_masses)
        if abs(moment) > 1e-3 * self.mass:
            issues.append(
                (
                    ("geometry", "point_masses"),
                    f"the point masses move the centre of mass {_fmt(moment / self.mass)} m off the "
                    "rod's centre; positions and attachment points are measured from the centre "
                    "of mass, so the geometry must balance (within 1 mm)",
                )
            )
        _raise(issues)
        return self

    def moment_of_inertia(self) -> float:
        """J [kg m^2]: given, or from the geometry (uniform rod + point masses about the centre)."""
        if self.geometry is None:
            assert self.inertia is not None
            return self.inertia
        geo = self.geometry
        points = sum(pm.mass for pm in geo.point_masses)
        rod = self.mass - points if geo.rod_mass is None else geo.rod_mass
        return rod * self.length**2 / 12.0 + sum(
            pm.mass * pm.position**2 for pm in geo.point_masses
        )


# ------------------------------------------------------------------------------------------ gains

GAIN_NAMES = ("k_r", "kp_x", "kd_x", "kp_y", "kd_y", "kp_psi", "kd_psi", "kp_z", "kd_z", "ki_z")


class GainSet(Strict):
    """The ten gains of eq. 13 + eq. 7 (SI: k_r, kd_* [1/s], kp_* [1/s^2], ki_z [1/s^3])."""

    k_r: Positive
    kp_x: Real
    kd_x: Real
    kp_y: Real
    kd_y: Real
    kp_psi: Real
    kd_psi: Real
    kp_z: Real
    kd_z: Real
    ki_z: Real

    def to_base(self) -> BaseGains:
        return BaseGains(**self.model_dump())

    def to_vehicle(self) -> VehicleGains:
        return VehicleGains(**self.model_dump())


class GainsConfig(Strict):
    base: GainSet | None = Field(None, description="base gains: per-vehicle gains by design_gains")
    per_vehicle: dict[str, GainSet] | None = Field(None, description="vehicle id -> explicit gains")
    bounds: dict[str, tuple[Real, Real]] | None = Field(
        None, description="flightapp design: base gain name -> [lo, hi] (SI; lo = hi fixes it)"
    )

    @field_validator("bounds")
    @classmethod
    def _bounds(
        cls, b: dict[str, tuple[float, float]] | None
    ) -> dict[str, tuple[float, float]] | None:
        issues: list[tuple[Loc, str]] = []
        for name, (lo, hi) in (b or {}).items():
            if name not in GAIN_NAMES:
                issues.append(((name,), f"not a gain (one of: {', '.join(GAIN_NAMES)})"))
            elif lo > hi:
                issues.append(((name,), f"[{_fmt(lo)}, {_fmt(hi)}]: lo must not exceed hi"))
            elif name == "k_r" and lo <= 0:
                issues.append(((name,), f"k_r bounds must be > 0, got {_fmt(lo)}"))
        _raise(issues)
        return b

    @model_validator(mode="after")
    def _one_kind(self) -> GainsConfig:
        if (self.base is None) == (self.per_vehicle is None):
            _raise(
                [
                    (
                        (),
                        "give exactly one of 'base' (designed per vehicle) or 'per_vehicle' (explicit)",
                    )
                ]
            )
        return self


class SaturationsConfig(Strict):
    """Levels s of eq. 14, sigma(x, s) = s x / sqrt(s^2 + x^2); omitted: unsaturated."""

    p_x: Positive | None = Field(None, description="[m]")
    d_x: Positive | None = Field(None, description="[m/s]")
    p_y: Positive | None = Field(None, description="[m]")
    d_y: Positive | None = Field(None, description="[m/s]")
    omega_y: Positive | None = Field(None, description="[rad/s]")
    p_z: Positive | None = Field(None, description="[m]")
    d_z: Positive | None = Field(None, description="[m/s]")
    i_z: Positive | None = Field(None, description="[m s]")

    def to_core(self) -> Saturations:
        return Saturations(**self.model_dump())


def _m_hat(value: Any) -> float | str:
    if isinstance(value, str):
        if value in ("known", "unknown"):
            return value
        raise ValueError(
            f"must be a mass in kg, 'known' (= bar.mass) or 'unknown' (= 0), got {value!r}"
        )
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"must be a mass in kg, 'known' or 'unknown', got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"must be a finite mass >= 0 kg, got {value!r}")
    return float(value)


MHat = Annotated[float | Literal["known", "unknown"], PlainValidator(_m_hat)]


# ------------------------------------------------------------------------------------------- plan


class GotoStep(Strict):
    """Move the bar's reference to a pose (Remark 1): p* [m] world ENU, heading of n* [deg]."""

    position: Vec3
    yaw_deg: Real
    at: NonNegative | None = Field(None, description="start time, from the plan's start [s]")
    duration: Positive | None = Field(None, description="how long the step lasts [s]")
    transition: Literal["step", "minjerk"] = "step"
    transition_time: Positive | None = Field(
        None, description="minjerk only: time to reach the pose [s]"
    )

    @model_validator(mode="after")
    def _transition(self) -> GotoStep:
        if self.transition == "minjerk" and self.transition_time is None:
            _raise([(("transition_time",), "required with transition: minjerk")])
        if self.transition == "step" and self.transition_time is not None:
            _raise([(("transition_time",), "only meaningful with transition: minjerk")])
        return self

    def reference(self) -> BarReference:
        return BarReference(position=self.position, yaw=math.radians(self.yaw_deg))


class HoldStep(Strict):
    """Keep the previous pose."""

    at: NonNegative | None = None
    duration: Positive | None = None


class LandStep(Strict):
    """Put the bar down below the last pose and land both vehicles (last step only)."""

    at: NonNegative | None = None


StepKind = Literal["goto", "hold", "land"]


class PlanStep(Strict):
    """One step, written as a one-key mapping: {goto: {...}}, {hold: {...}} or {land: {}} (or `land`)."""

    goto: GotoStep | None = None
    hold: HoldStep | None = None
    land: LandStep | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_word(cls, data: Any) -> Any:
        if data == "land":
            return {"land": {}}
        return data

    @model_validator(mode="after")
    def _exactly_one(self) -> PlanStep:
        if sum(s is not None for s in (self.goto, self.hold, self.land)) != 1:
            _raise([((), "a step is exactly one of {goto: ...}, {hold: ...}, {land: ...}")])
        return self

    @property
    def kind(self) -> StepKind:
        return "goto" if self.goto is not None else "hold" if self.hold is not None else "land"

    @property
    def timing(self) -> GotoStep | HoldStep | LandStep:
        step = self.goto or self.hold or self.land
        assert step is not None
        return step


@dataclass(frozen=True, slots=True)
class TimedStep:
    """A plan step placed on the time axis (see Plan.timeline)."""

    index: int
    kind: StepKind
    start: float  # [s] from the plan's start
    end: float | None  # None: open-ended (last step)
    target: Vec3  # bar position reference p* [m] in force during the step (after its transition)
    yaw_deg: float
    transition: Literal["step", "minjerk"]
    transition_time: float  # [s], 0 for step

    def reference(self) -> BarReference:
        return BarReference(position=self.target, yaw=math.radians(self.yaw_deg))


class Plan(Strict):
    steps: list[PlanStep] = Field(min_length=1)

    @model_validator(mode="after")
    def _consistent(self) -> Plan:
        _raise([(("steps", *loc), reason) for loc, reason in _timeline_issues(self.steps)])
        return self

    def timeline(self) -> tuple[TimedStep, ...]:
        """Start/end time and pose of every step (docs/config.md, "Timing").

        start: `at`, else the previous step's end. end: start + duration; else the next step's `at`;
        else, for a goto, start + transition_time; None for an open-ended last step.
        """
        starts, ends = _times(self.steps)
        out: list[TimedStep] = []
        pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
        yaw = 0.0
        for k, step in enumerate(self.steps):
            s = starts[k]
            assert s is not None  # guaranteed by validation
            trans: Literal["step", "minjerk"] = "step"
            ttime = 0.0
            if step.goto is not None:
                pos, yaw = step.goto.position, step.goto.yaw_deg
                trans, ttime = step.goto.transition, step.goto.transition_time or 0.0
            out.append(
                TimedStep(
                    index=k,
                    kind=step.kind,
                    start=s,
                    end=ends[k],
                    target=pos,
                    yaw_deg=yaw,
                    transition=trans,
                    transition_time=ttime,
                )
            )
        return tuple(out)


def _times(steps: list[PlanStep]) -> tuple[list[float | None], list[float | None]]:
    """Start and end of each step (None: undefined, or open-ended for the last one)."""
    starts: list[float | None] = []
    ends: list[float | None] = []
    prev_end: float | None = 0.0
    n = len(steps)
    for k, step in enumerate(steps):
        t = step.timing
        start = t.at if t.at is not None else prev_end
        dur: float | None = getattr(t, "duration", None)
        nxt_at = steps[k + 1].timing.at if k + 1 < n else None
        end: float | None
        if start is None:
            end = None
        elif dur is not None:
            end = start + dur
        elif nxt_at is not None:
            end = nxt_at
        elif step.goto is not None and k + 1 < n:
            end = start + (step.goto.transition_time or 0.0)
        else:
            end = None
        starts.append(start)
        ends.append(end)
        prev_end = end
    return starts, ends


def _timeline_issues(steps: list[PlanStep]) -> list[tuple[Loc, str]]:
    issues: list[tuple[Loc, str]] = []
    if steps[0].kind != "goto":
        issues.append(((0,), "the first step must be a goto (it sets the initial bar pose)"))
    for k, step in enumerate(steps):
        if step.kind == "land" and k != len(steps) - 1:
            issues.append(((k, "land"), "land must be the last step"))
    starts, ends = _times(steps)
    for k, step in enumerate(steps):
        at = step.timing.at
        loc: Loc = (k, step.kind)
        if starts[k] is None:
            issues.append(
                (loc, f"start time undefined: give it 'at', or give step {k - 1} a 'duration'")
            )
            continue
        if k == 0 or at is None:
            continue
        prev_start, prev_end = starts[k - 1], ends[k - 1]
        prev_has_duration = getattr(steps[k - 1].timing, "duration", None) is not None
        if prev_start is not None and at <= prev_start:
            issues.append(
                (
                    (*loc, "at"),
                    f"{_fmt(at)} s is not after step {k - 1}'s start ({_fmt(prev_start)} s)",
                )
            )
        elif prev_has_duration and prev_end is not None and at < prev_end - 1e-9:
            issues.append(
                ((*loc, "at"), f"{_fmt(at)} s is before step {k - 1} ends ({_fmt(prev_end)} s)")
            )
    for k, step in enumerate(steps):
        g = step.goto
        s, e = starts[k], ends[k]
        if (
            g is not None
            and g.transition_time is not None
            and s is not None
            and e is not None
            and g.transition_time > e - s + 1e-9
        ):
            issues.append(
                (
                    (k, "goto", "transition_time"),
                    f"{_fmt(g.transition_time)} s is longer than the step ({_fmt(e - s)} s)",
                )
            )
    return issues


# -------------------------------------------------------------------- mocap / safety / sim (minimal)


_AXIS_NAME = r"^[+-]?[xyzXYZ]$"
AxisName = Annotated[str, Field(strict=True, pattern=_AXIS_NAME)]
PortNumber = Annotated[int, Field(strict=True, ge=1, le=65535)]
MOCAP_TRANSPORTS: dict[str, tuple[str, ...]] = {
    "qualisys": ("tcp", "udp"),
    "optitrack": ("multicast", "unicast"),
    "vicon": ("udp",),
    "sim": ("udp",),
}


class MocapConfig(Strict):
    """Motion capture source: which system, how it is reached, its frame convention (docs/mocap.md)."""

    system: Literal["qualisys", "vicon", "optitrack", "sim"]
    host: NonEmptyText | None = Field(
        None,
        description="the mocap server (QTM / Motive host); required to fly with qualisys, optitrack",
    )
    rate_hz: Positive = 100.0
    bar_body: NonEmptyText = "bar"
    vehicle_bodies: dict[str, NonEmptyText] = Field(
        default_factory=dict,
        description="vehicle id -> rigid-body name (default: the id); '#N' = NatNet rigid-body id N",
    )
    listen: NonEmptyText = Field("0.0.0.0", description="address the mocap receiver binds")
    port: PortNumber = Field(
        5005,
        description="UDP port the mocap stream arrives on (default per system: sim/qualisys-udp 5005, "
        "vicon 51001, optitrack multicast 1511)",
    )
    allow_from: list[NonEmptyText] | None = Field(
        None, description="source addresses accepted (None: any); others are dropped and counted"
    )
    transport: Literal["tcp", "udp", "multicast", "unicast"] | None = Field(
        None, description="qualisys: tcp (default) | udp; optitrack: multicast (default) | unicast"
    )
    server_port: PortNumber | None = Field(
        None, description="the server's port: QTM RT 22223, Motive command port 1510 (defaults)"
    )
    multicast_group: NonEmptyText | None = Field(
        None, description="optitrack multicast group (default 239.255.42.99)"
    )
    natnet_version: Annotated[str, Field(strict=True, pattern=r"^[34]\.[01]$")] | None = Field(
        None,
        description="NatNet version if the server info never arrives (default: from the server)",
    )
    axes: tuple[AxisName, AxisName, AxisName] | None = Field(
        None,
        description="world (E, N, U) axes from the source's: e.g. [x, -z, y] for y-up; default per "
        "system (qualisys, vicon: [x, y, z]; optitrack: [x, -z, y])",
    )
    unit: Literal["m", "mm"] | None = Field(
        None,
        description="the source's length unit (default per system: qualisys, vicon mm; optitrack m)",
    )

    @model_validator(mode="after")
    def _consistent(self) -> MocapConfig:
        issues: list[tuple[tuple[str | int, ...], str]] = []
        if self.transport is not None and self.transport not in MOCAP_TRANSPORTS[self.system]:
            issues.append(
                (
                    ("transport",),
                    f"{self.system} supports {', '.join(MOCAP_TRANSPORTS[self.system])}",
                )
            )
        if self.axes is not None:
            keys = [a.lstrip("+-").lower() for a in self.axes]
            if sorted(keys) != ["x", "y", "z"]:
                issues.append((("axes",), "each of x, y, z exactly once (optionally signed)"))
        if self.system == "sim" and (self.axes is not None or self.unit is not None):
            issues.append((("axes",), "the sim system declares its convention on the wire"))
        if issues:
            _raise(issues)
        return self


class Geofence(Strict):
    """Axis-aligned box in the world frame (ENU) [m]."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Geofence:
        bad = [a for a, lo, hi in zip("xyz", self.min, self.max, strict=True) if not lo < hi]
        if bad:
            _raise([(("max",), f"max must exceed min on every axis (not on {', '.join(bad)})")])
        return self

    def contains(self, p: tuple[float, float, float]) -> bool:
        return all(lo <= x <= hi for x, lo, hi in zip(p, self.min, self.max, strict=True))


class SafetyConfig(Strict):
    """Flight limits: the supervisor's thresholds (flightapp/safety/supervisor.py, docs/safety.md)."""

    geofence: Geofence | None = Field(
        None, description="the plan's poses, the bar and the vehicles must stay inside"
    )
    max_tilt_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, lt=90)] = Field(
        35.0, description="vehicle tilt limit of the attitude setpoints [deg]"
    )
    max_speed: Positive | None = Field(None, description="[m/s]")
    tension_min_n: Positive | None = Field(
        None, description="[N]; default 30% of the smaller static tension"
    )
    tension_max_n: Positive | None = Field(
        None, description="[N]; default 250% of the larger static tension"
    )
    max_bar_tilt_deg: Positive = Field(25.0, description="bar pitch above this: hold [deg]")
    max_position_error_m: Positive = Field(0.75, description="bar error above this: hold [m]")
    land_position_error_m: Positive = Field(1.5, description="bar error above this: land [m]")
    mocap_lost_s: Positive = Field(
        0.25, description="a body older than this: the autopilots land [s]"
    )
    link_lost_s: Positive = Field(
        1.5, description="no HEARTBEAT for this long: the autopilots land [s]"
    )
    battery_land_pct: Percent = Field(15, description="battery below this: land [%]")
    max_setpoint_loss_s: Positive = Field(
        1.0,
        description="largest accepted PX4 COM_OF_LOSS_T / ArduPilot GUID_TIMEOUT: how long an autopilot "
        "follows a stale setpoint when flightapp stops [s]",
    )
    # preflight (flightapp/safety/preflight.py): judged with the bar on the ground, cables slack
    battery_arm_pct: Percent = Field(
        40, description="battery below this: arming refused [%]; must exceed battery_land_pct"
    )
    max_hover_thrust_fraction: Fraction = Field(
        0.85,
        description="a vehicle's hover share (its weight + its static tension) above this fraction "
        "of its max thrust: arming refused",
    )
    min_mocap_rate_fraction: Fraction = Field(
        0.9,
        description="each body tracked at less than this fraction of mocap.rate_hz (measured over "
        "1 s): arming refused",
    )
    preflight_geometry_tol_m: Positive = Field(
        0.1,
        description="tolerance of the geometry checks: cable reach (|p_i - (p + d_i n)| <= l_i + "
        "this), bar level, bodies not below the floor [m]",
    )
    preflight_ground_height_m: Positive = Field(
        0.5, description="the bar's and the vehicles' origins on the ground read at most this [m]"
    )
    preflight_attitude_tol_deg: Annotated[
        float, Field(strict=True, allow_inf_nan=False, gt=0, lt=90)
    ] = Field(5.0, description="autopilot vs mocap roll and pitch must agree within this [deg]")
    preflight_heading_tol_deg: Annotated[
        float, Field(strict=True, allow_inf_nan=False, gt=0, lt=180)
    ] = Field(
        10.0,
        description="autopilot - mocap heading offset above this: arming refused (within it, the "
        "offset is applied to the setpoints) [deg]",
    )

    @model_validator(mode="after")
    def _battery_thresholds(self) -> SafetyConfig:
        if self.battery_arm_pct <= self.battery_land_pct:
            _raise(
                [
                    (
                        ("battery_arm_pct",),
                        f"{self.battery_arm_pct}% must exceed battery_land_pct = "
                        f"{self.battery_land_pct}% (else a vehicle could take off already due to land)",
                    )
                ]
            )
        return self


class SimDisturbance(Strict):
    """A push on a body during the plan (section VII pushes each vehicle sideways)."""

    at: NonNegative = Field(description="plan time [s] (from the plan's start)")
    body: NonEmptyText = Field(description="'bar' or a vehicle id")
    impulse: Vec3 | None = Field(None, description="instantaneous push [N s], world ENU")
    force: Vec3 | None = Field(None, description="constant force [N], world ENU, for `duration`")
    duration: Positive | None = Field(None, description="[s], with `force`")

    @model_validator(mode="after")
    def _one_kind(self) -> SimDisturbance:
        if (self.impulse is None) == (self.force is None):
            raise ValueError("give exactly one of `impulse` or `force`")
        if self.force is not None and self.duration is None:
            raise ValueError("`force` needs a `duration`")
        return self


FaultKind = Literal[
    "drop_link",  # autopilot: MAVLink traffic dropped (direction in/out/both)
    "refuse_arming",  # autopilot: pre-arm check fails
    "reject_offboard",  # autopilot: OFFBOARD / GUIDED_NOGPS refused
    "pilot_takeover",  # autopilot: the pilot flips the mode switch
    "reboot",  # autopilot: silent for `duration`, then disarmed in its boot mode
    "mocap_drop",  # mocap: the body is reported as not tracked
    "mocap_freeze",  # mocap: the body's pose stops changing
    "mocap_delay",  # mocap: the body's pose is `delay` seconds old
    "mocap_latency",  # mocap: every frame arrives `delay` seconds later (target 'mocap')
    "mocap_jitter",  # mocap: arrival times jitter with std `delay` seconds (target 'mocap')
    "cable_break",  # physics: the vehicle's cable breaks
]
_VEHICLE_FAULTS = (
    "drop_link",
    "refuse_arming",
    "reject_offboard",
    "pilot_takeover",
    "reboot",
    "cable_break",
)

_STREAM_FAULTS = ("mocap_latency", "mocap_jitter")


class SimFault(Strict):
    """A fault injected into the SITL world (the safety supervisor's test bench)."""

    kind: FaultKind
    target: NonEmptyText = Field(
        description="a vehicle id; for mocap body faults also 'bar'; 'mocap' for the stream-wide "
        "mocap_latency and mocap_jitter"
    )
    at: NonNegative = Field(0.0, description="when [s], on the clock named by `clock`")
    clock: Literal["plan", "world"] = Field(
        "plan", description="plan: from the plan's start; world: from the SITL world's start"
    )
    duration: Positive | None = Field(None, description="[s]; None: permanent")
    direction: Literal["in", "out", "both"] = Field("both", description="drop_link only")
    delay: Positive | None = Field(None, description="mocap_delay only [s]")

    @model_validator(mode="after")
    def _consistent(self) -> SimFault:
        delayed = ("mocap_delay", *_STREAM_FAULTS)
        if self.kind in delayed and self.delay is None:
            raise ValueError(f"{self.kind} needs `delay`")
        if self.kind not in delayed and self.delay is not None:
            raise ValueError(f"`delay` is for {', '.join(delayed)}, not {self.kind}")
        if (self.kind in _STREAM_FAULTS) != (self.target == "mocap"):
            raise ValueError(
                f"{self.kind}: target 'mocap' is for the stream-wide faults "
                f"({', '.join(_STREAM_FAULTS)}) and only for them"
            )
        if self.kind in _VEHICLE_FAULTS and self.target == "bar":
            raise ValueError(f"{self.kind} needs a vehicle id as target, not 'bar'")
        return self


class SimConfig(Strict):
    """Software-in-the-loop options (provisional: the sim issue grows this section)."""

    speed: Positive = Field(1.0, description="simulated seconds per wall second")
    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    duration: Positive | None = Field(None, description="[s]; default: the plan's length")
    mocap_noise_m: NonNegative = Field(0.0005, description="mocap position noise, std per axis [m]")
    mocap_noise_rad: NonNegative = Field(0.002, description="mocap orientation noise, std [rad]")
    mocap_latency_s: NonNegative = Field(0.002, description="capture -> send delay [s]")
    bar_mass_kg: Positive | None = Field(
        None,
        description="the simulated bar's true mass [kg] (inertia scaled with it); default: bar.mass",
    )
    disturbances: list[SimDisturbance] = Field(default_factory=list)
    faults: list[SimFault] = Field(default_factory=list)
    autopilot_params: dict[str, dict[NonEmptyText, Real]] = Field(
        default_factory=dict, description="vehicle id -> parameter overrides of its mock autopilot"
    )
    thrust_scale: tuple[Positive, Positive] = Field(
        (1.0, 1.0),
        description="the simulated vehicles' true max thrust / the configured one (per vehicle)",
    )
    battery_pct: dict[str, Percent] = Field(
        default_factory=dict,
        description="vehicle id -> its mock autopilot's battery charge at start [%] (default full)",
    )
    battery_capacity_mah: dict[str, Positive] = Field(
        default_factory=dict,
        description="vehicle id -> its mock autopilot's battery capacity [mAh] (default 5000)",
    )


# ----------------------------------------------------------------------------------- documents

SYSTEM_KEYS = ("g", "bar", "vehicles", "gains", "saturations", "m_hat")
MISSION_ONLY_KEYS = ("name", "plan", "mocap", "safety", "sim")


class SystemConfig(Strict):
    """The physical system and its controller: what `flightapp check` certifies."""

    format_version: Literal[1]
    description: Text = ""
    # order matters: validators of later fields see the earlier ones (info.data)
    g: Positive = Field(G_STANDARD, description="[m/s^2]")
    bar: BarConfig
    vehicles: list[VehicleConfig] = Field(min_length=2, max_length=2)
    gains: GainsConfig
    saturations: SaturationsConfig = Field(default_factory=SaturationsConfig)
    m_hat: MHat = "known"

    @field_validator("vehicles")
    @classmethod
    def _vehicles(cls, vs: list[VehicleConfig], info: ValidationInfo) -> list[VehicleConfig]:
        issues: list[tuple[Loc, str]] = []
        if vs[0].id == vs[1].id:
            issues.append(((1, "id"), f"duplicate vehicle id {vs[1].id!r}"))
        d1, d2 = vs[0].d, vs[1].d
        if d1 == d2:
            issues.append(
                (
                    (1, "d"),
                    f"equals vehicles[0].d = {_fmt(d1)} m: the attachment points must differ",
                )
            )
        elif d1 * d2 >= 0:
            issues.append(
                (
                    (1, "d"),
                    f"d1 = {_fmt(d1)} m and d2 = {_fmt(d2)} m: the centre of mass must lie "
                    "strictly between the attachment points (else a cable is slack at hover)",
                )
            )
        bar: BarConfig | None = info.data.get("bar")
        if bar is not None:
            for i, v in enumerate(vs):
                if reason := off_bar_reason(v.d, bar.length):
                    issues.append(((i, "d"), reason))
        g: float | None = info.data.get("g")
        if bar is not None and g is not None and d1 != d2:
            for i, v in enumerate(vs):
                dj = vs[1 - i].d
                hover = (v.mass + bar.mass * dj / (dj - v.d)) * g
                if v.thrust.max_thrust_n <= hover:
                    issues.append(
                        (
                            (i, "thrust", "max_thrust_n"),
                            f"{_fmt(v.thrust.max_thrust_n)} N does not exceed the hover thrust "
                            f"{_fmt(hover)} N (vehicle plus its share of the bar)",
                        )
                    )
        a, b = vs[0].link, vs[1].link
        if a.url == b.url and a.system_id == b.system_id:
            issues.append(
                (
                    (1, "link", "system_id"),
                    f"both vehicles are system {a.system_id} on {a.url!r}: give them distinct system ids",
                )
            )
        _raise(issues)
        return vs

    @field_validator("gains")
    @classmethod
    def _gains_ids(cls, gains: GainsConfig, info: ValidationInfo) -> GainsConfig:
        vs: list[VehicleConfig] | None = info.data.get("vehicles")
        if gains.per_vehicle is None or vs is None:
            return gains
        ids = [v.id for v in vs]
        issues: list[tuple[Loc, str]] = []
        for key in gains.per_vehicle:
            if key not in ids:
                issues.append(
                    (("per_vehicle", key), f"no vehicle with id {key!r} (ids: {', '.join(ids)})")
                )
        for vid in ids:
            if vid not in gains.per_vehicle:
                issues.append((("per_vehicle",), f"missing the gains of vehicle {vid!r}"))
        _raise(issues)
        return gains

    # ----------------------------------------------------------------- conversion to the core

    @property
    def vehicle_ids(self) -> tuple[str, str]:
        return self.vehicles[0].id, self.vehicles[1].id

    def system_params(self) -> SystemParams:
        v = tuple(
            VehicleParams(mass=x.mass, cable_length=x.cable_length, d=x.d) for x in self.vehicles
        )
        return SystemParams(
            m=self.bar.mass, J=self.bar.moment_of_inertia(), vehicles=(v[0], v[1]), g=self.g
        )

    def m_hat_value(self) -> float:
        if self.m_hat == "known":
            return self.bar.mass
        if self.m_hat == "unknown":
            return 0.0
        return float(self.m_hat)

    def base_gains(self) -> BaseGains | None:
        return None if self.gains.base is None else self.gains.base.to_base()

    def thrust_models(self) -> tuple[ThrustModel, ThrustModel]:
        return self.vehicles[0].thrust.to_core(), self.vehicles[1].thrust.to_core()


class MissionConfig(SystemConfig):
    """A mission: the system (inline or from `config:`) plus what to fly and how."""

    name: NonEmptyText
    safety: SafetyConfig | None = None  # before plan: the plan is checked against the geofence
    plan: Plan | None = None
    mocap: MocapConfig | None = None
    sim: SimConfig | None = None

    @field_validator("plan")
    @classmethod
    def _plan_in_fence(cls, plan: Plan | None, info: ValidationInfo) -> Plan | None:
        safety: SafetyConfig | None = info.data.get("safety")
        if plan is None or safety is None or safety.geofence is None:
            return plan
        issues: list[tuple[Loc, str]] = []
        vs: list[VehicleConfig] | None = info.data.get("vehicles")
        for k, step in enumerate(plan.steps):
            if step.goto is None:
                continue
            if not safety.geofence.contains(step.goto.position):
                issues.append((("steps", k, "goto", "position"), "outside safety.geofence"))
                continue
            # the vehicles hover above the attachments: they must fit inside the fence too
            px, py, pz = step.goto.position
            c, sn = (
                math.cos(math.radians(step.goto.yaw_deg)),
                math.sin(math.radians(step.goto.yaw_deg)),
            )
            for v in vs or []:
                pv = (px + v.d * c, py + v.d * sn, pz + v.cable_length)
                if not safety.geofence.contains(pv):
                    issues.append(
                        (
                            ("steps", k, "goto", "position"),
                            f"vehicle {v.id} would hover at ({pv[0]:.2f}, {pv[1]:.2f}, {pv[2]:.2f}) m, "
                            "outside safety.geofence",
                        )
                    )
        _raise(issues)
        return plan

    @field_validator("sim")
    @classmethod
    def _sim_targets(cls, sim: SimConfig | None, info: ValidationInfo) -> SimConfig | None:
        vs: list[VehicleConfig] | None = info.data.get("vehicles")
        if sim is None or vs is None:
            return sim
        ids = [v.id for v in vs]
        bad: list[tuple[Loc, str]] = []
        for k, d in enumerate(sim.disturbances):
            if d.body != "bar" and d.body not in ids:
                bad.append(
                    (("disturbances", k, "body"), f"no body {d.body!r} (bar, {', '.join(ids)})")
                )
        for k, f in enumerate(sim.faults):
            if f.target not in ("bar", "mocap") and f.target not in ids:
                bad.append(
                    (("faults", k, "target"), f"no vehicle {f.target!r} (ids: {', '.join(ids)})")
                )
        # keyed by vehicle id: a misspelt id would otherwise be ignored without a word
        for field_name, keyed in (
            ("autopilot_params", sim.autopilot_params),
            ("battery_pct", sim.battery_pct),
            ("battery_capacity_mah", sim.battery_capacity_mah),
        ):
            for key in keyed:
                if key not in ids:
                    bad.append(
                        ((field_name, key), f"no vehicle with id {key!r} (ids: {', '.join(ids)})")
                    )
        _raise(bad)
        return sim

    @field_validator("mocap")
    @classmethod
    def _mocap_ids(cls, mocap: MocapConfig | None, info: ValidationInfo) -> MocapConfig | None:
        vs: list[VehicleConfig] | None = info.data.get("vehicles")
        if mocap is None or vs is None:
            return mocap
        ids = [v.id for v in vs]
        bad: list[tuple[Loc, str]] = [
            (("vehicle_bodies", key), f"no vehicle with id {key!r} (ids: {', '.join(ids)})")
            for key in mocap.vehicle_bodies
            if key not in ids
        ]
        _raise(bad)
        return mocap
