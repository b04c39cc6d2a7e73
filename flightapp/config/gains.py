"""The `gains`, `saturations` and `m_hat` sections: the controller of eqs. 11-14."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, PlainValidator, field_validator, model_validator

from flightapp.config.fields import Loc, Positive, Real, Strict, fmt, raise_issues
from flightapp.core.params import BaseGains, Saturations, VehicleGains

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
                issues.append(((name,), f"[{fmt(lo)}, {fmt(hi)}]: lo must not exceed hi"))
            elif name == "k_r" and lo <= 0:
                issues.append(((name,), f"k_r bounds must be > 0, got {fmt(lo)}"))
        raise_issues(issues)
        return b

    @model_validator(mode="after")
    def _one_kind(self) -> GainsConfig:
        if (self.base is None) == (self.per_vehicle is None):
            raise_issues(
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
