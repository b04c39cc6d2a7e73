"""The `safety` section: the geofence and the thresholds of the supervisor and of preflight."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from flightapp.config.fields import Fraction, Percent, Positive, Strict, Vec3, raise_issues


class Geofence(Strict):
    """Axis-aligned box in the world frame (ENU) [m]."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Geofence:
        bad = [a for a, lo, hi in zip("xyz", self.min, self.max, strict=True) if not lo < hi]
        if bad:
            raise_issues(
                [(("max",), f"max must exceed min on every axis (not on {', '.join(bad)})")]
            )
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
            raise_issues(
                [
                    (
                        ("battery_arm_pct",),
                        f"{self.battery_arm_pct}% must exceed battery_land_pct = "
                        f"{self.battery_land_pct}% (else a vehicle could take off already due to land)",
                    )
                ]
            )
        return self
