"""The `sim` section: the SITL world's options, its disturbances and injected faults."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from flightapp.config.fields import (
    Fraction,
    NonEmptyText,
    NonNegative,
    Percent,
    Positive,
    Real,
    Strict,
    Vec3,
)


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
    "link_vanish",  # the API link's serial device vanishes for `duration`, then returns (USB)
    "link_loss",  # the API link loses each frame with `probability` (direction in/out/both)
]
_VEHICLE_FAULTS = (
    "drop_link",
    "refuse_arming",
    "reject_offboard",
    "pilot_takeover",
    "reboot",
    "cable_break",
    "link_vanish",
    "link_loss",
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
    direction: Literal["in", "out", "both"] = Field(
        "both", description="drop_link, link_loss: in (to the autopilot), out (from it) or both"
    )
    delay: Positive | None = Field(None, description="mocap_delay only [s]")
    probability: Fraction | None = Field(
        None, description="link_loss only: the chance that each frame is lost"
    )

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
        if (self.kind == "link_loss") != (self.probability is not None):
            raise ValueError("`probability` is for link_loss, and link_loss needs it")
        if self.kind in _VEHICLE_FAULTS and self.target == "bar":
            raise ValueError(f"{self.kind} needs a vehicle id as target, not 'bar'")
        return self


class SimConfig(Strict):
    """Software-in-the-loop options (provisional: the sim issue grows this section)."""

    speed: Positive = Field(1.0, description="simulated seconds per wall second")
    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    mocap_noise_m: NonNegative = Field(0.0005, description="mocap position noise, std per axis [m]")
    mocap_noise_rad: NonNegative = Field(0.002, description="mocap orientation noise, std [rad]")
    mocap_latency_s: NonNegative = Field(0.002, description="capture -> send delay [s]")
    bar_mass_kg: Positive | None = Field(
        None,
        description="the simulated bar's true mass [kg] (inertia scaled with it); default: bar.mass",
    )
    disturbances: list[SimDisturbance] = Field(default_factory=list)
    faults: list[SimFault] = Field(default_factory=list)
    radios: list[NonEmptyText] = Field(
        default_factory=list,
        description="vehicle ids whose emulated serial line is a SiK radio pair (RADIO_STATUS at "
        "1 Hz towards the app); serial links only",
    )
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
