"""The `bar` section: mass, length, and the moment of inertia given or from a rod + point masses."""

from __future__ import annotations

from pydantic import Field, model_validator

from flightapp.config.fields import Loc, NonNegative, Positive, Real, Strict, fmt, raise_issues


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
            raise_issues(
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
                        f"{fmt(pm.position)} m is off the bar (|position| <= length/2 = {fmt(half)} m)",
                    )
                )
        points = sum(pm.mass for pm in geo.point_masses)
        rod = self.mass - points if geo.rod_mass is None else geo.rod_mass
        if geo.rod_mass is None and rod < -1e-9:
            issues.append(
                (
                    ("geometry", "point_masses"),
                    f"the point masses ({fmt(points)} kg) weigh more than the bar ({fmt(self.mass)} kg)",
                )
            )
        if geo.rod_mass is not None and abs(rod + points - self.mass) > 1e-6 * max(1.0, self.mass):
            issues.append(
                (
                    ("geometry", "rod_mass"),
                    f"rod {fmt(rod)} kg + point masses {fmt(points)} kg = {fmt(rod + points)} kg "
                    f"differs from bar.mass = {fmt(self.mass)} kg",
                )
            )
        moment = sum(pm.mass * pm.position for pm in geo.point_masses)
        if abs(moment) > 1e-3 * self.mass:
            issues.append(
                (
                    ("geometry", "point_masses"),
                    f"the point masses move the centre of mass {fmt(moment / self.mass)} m off the "
                    "rod's centre; positions and attachment points are measured from the centre "
                    "of mass, so the geometry must balance (within 1 mm)",
                )
            )
        raise_issues(issues)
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
