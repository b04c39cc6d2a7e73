"""The two documents: a config file (`SystemConfig`, the system) and a mission (`MissionConfig`)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from flightapp.config.bar import BarConfig
from flightapp.config.crosscheck import link_conflicts
from flightapp.config.fields import Loc, NonEmptyText, Positive, Strict, Text, fmt, raise_issues
from flightapp.config.gains import GainsConfig, MHat, SaturationsConfig
from flightapp.config.mocap import MocapConfig, default_mocap
from flightapp.config.plan import Plan
from flightapp.config.safety import SafetyConfig
from flightapp.config.sim import SimConfig
from flightapp.config.vehicle import VehicleConfig, off_bar_reason
from flightapp.core.params import G_STANDARD, BaseGains, SystemParams, VehicleParams
from flightapp.core.thrust import ThrustModel

FORMAT_VERSION = 1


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
                    f"equals vehicles[0].d = {fmt(d1)} m: the attachment points must differ",
                )
            )
        elif d1 * d2 >= 0:
            issues.append(
                (
                    (1, "d"),
                    f"d1 = {fmt(d1)} m and d2 = {fmt(d2)} m: the centre of mass must lie "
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
                            f"{fmt(v.thrust.max_thrust_n)} N does not exceed the hover thrust "
                            f"{fmt(hover)} N (vehicle plus its share of the bar)",
                        )
                    )
        issues += link_conflicts(vs)  # system ids, ports, MAVSDK's URL grammar
        raise_issues(issues)
        return vs

    @field_validator("gains")
    @classmethod
    def _gains_ids(cls, gains: GainsConfig, info: ValidationInfo) -> GainsConfig:
        vs: list[VehicleConfig] | None = info.data.get("vehicles")
        if gains.per_vehicle is None or vs is None:
            return gains
        ids = [v.id for v in vs]
        issues = unknown_vehicle_keys(("per_vehicle",), gains.per_vehicle, ids)
        for vid in ids:
            if vid not in gains.per_vehicle:
                issues.append((("per_vehicle",), f"missing the gains of vehicle {vid!r}"))
        raise_issues(issues)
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


def _valid_vehicle_ids(info: ValidationInfo) -> list[str] | None:
    """The vehicle ids, once `vehicles` has validated (None before, or if it did not)."""
    vs: list[VehicleConfig] | None = info.data.get("vehicles")
    return None if vs is None else [v.id for v in vs]


def unknown_vehicle_keys(at: Loc, keys: Iterable[str], ids: list[str]) -> list[tuple[Loc, str]]:
    """The keys of a table keyed by vehicle id that name no vehicle (a misspelt id would otherwise
    be ignored without a word)."""
    return [
        ((*at, key), f"no vehicle with id {key!r} (ids: {', '.join(ids)})")
        for key in keys
        if key not in ids
    ]


class MissionConfig(SystemConfig):
    """A mission: the system (inline or from `config:`) plus what to fly and how."""

    name: NonEmptyText
    # An omitted section is its defaults, built here once (docs/config.md): consumers read the
    # section, never a default of their own. safety comes before plan: the plan is checked
    # against the geofence.
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    plan: Plan | None = None
    mocap: MocapConfig = Field(default_factory=default_mocap)
    sim: SimConfig = Field(default_factory=SimConfig)

    @field_validator("safety", "mocap", "sim", mode="before")
    @classmethod
    def _null_is_omitted(cls, value: Any, info: ValidationInfo) -> Any:
        # `safety:` with nothing under it (or `--set safety=null`) meant "omitted" when these
        # sections were optional; it still does
        if value is None:
            return cls.model_fields[str(info.field_name)].get_default(call_default_factory=True)
        return value

    @field_validator("plan")
    @classmethod
    def _plan_in_fence(cls, plan: Plan | None, info: ValidationInfo) -> Plan | None:
        safety: SafetyConfig | None = info.data.get("safety")  # None: safety itself is invalid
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
        raise_issues(issues)
        return plan

    @field_validator("sim")
    @classmethod
    def _sim_targets(cls, sim: SimConfig, info: ValidationInfo) -> SimConfig:
        ids = _valid_vehicle_ids(info)
        if ids is None:
            return sim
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
        bad += unknown_vehicle_keys(("autopilot_params",), sim.autopilot_params, ids)
        bad += unknown_vehicle_keys(("battery_pct",), sim.battery_pct, ids)
        bad += unknown_vehicle_keys(("battery_capacity_mah",), sim.battery_capacity_mah, ids)
        bad += unknown_vehicle_keys(("radios",), sim.radios, ids)
        raise_issues(bad)
        return sim

    @field_validator("mocap")
    @classmethod
    def _mocap_ids(cls, mocap: MocapConfig, info: ValidationInfo) -> MocapConfig:
        ids = _valid_vehicle_ids(info)
        if ids is None:
            return mocap
        raise_issues(unknown_vehicle_keys(("vehicle_bodies",), mocap.vehicle_bodies, ids))
        return mocap

    @model_validator(mode="after")
    def _link_budgets(self) -> MissionConfig:
        # each link must carry what the mission sends and asks for (docs/links.md)
        from flightapp.config.linkbudget import budget_issues

        raise_issues(budget_issues(self))
        return self

