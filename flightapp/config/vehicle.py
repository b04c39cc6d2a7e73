"""The `vehicles` section: each multirotor's model parameters, thrust model and autopilot link."""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from flightapp.config.fields import (
    Fraction,
    Identifier,
    NonEmptyText,
    Positive,
    Real,
    Strict,
    Text,
    fmt,
    raise_issues,
)
from flightapp.core.thrust import ThrustModel


class ThrustModelConfig(Strict):
    """Normalized throttle -> thrust, PX4's THR_MDL_FAC form (flightapp.core.thrust.ThrustModel)."""

    max_thrust_n: Positive = Field(description="total thrust at full throttle [N]")
    curve: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)] = Field(
        0.0, description="a in F = F_max ((1 - a) t + a t^2); 0 linear, 1 quadratic"
    )

    def to_core(self) -> ThrustModel:
        return ThrustModel(max_thrust=self.max_thrust_n, curve=self.curve)


class AutopilotLink(Strict):
    """How the ground station talks to this vehicle's autopilot."""

    backend: Literal["mavsdk", "pymavlink"]
    flavour: Literal["px4", "ardupilot"]
    url: NonEmptyText = Field(
        description="udpin://HOST:PORT (listen; PX4 SITL sends to 14540+i), udpout://HOST:PORT, "
        "tcpin://HOST:PORT, tcpout://HOST:PORT (e.g. ArduPilot SITL's 5760) or "
        "serial://DEVICE[:BAUD] (e.g. serial:///dev/ttyACM0:921600; 57600 if omitted); docs/links.md"
    )
    capacity_bytes_per_s: Positive | None = Field(
        None,
        description="what the link carries in each direction [B/s], for the bandwidth budget: a "
        "radio's air rate or a network's figure; default: a serial url's baud / 10, none for UDP/TCP",
    )
    max_link_share: Fraction = Field(
        0.8, description="the mission may need at most this share of the link's capacity"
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
            raise_issues(
                [(("signing_key_file",), "give signing_key_file or signing_key_env, not both")]
            )
        if self.backend == "mavsdk" and (self.signing_key_file or self.signing_key_env):
            field = "signing_key_file" if self.signing_key_file else "signing_key_env"
            raise_issues(
                [
                    (
                        (field,),
                        "the mavsdk backend cannot sign (MAVSDK has no MAVLink 2 signing API); "
                        "flightapp refuses rather than fly unsigned: use the pymavlink backend",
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

    @field_validator("link")
    @classmethod
    def _url_matches_backend(cls, link: AutopilotLink, info: ValidationInfo) -> AutopilotLink:
        # here rather than in AutopilotLink, so that the message names the vehicle
        vid = info.data.get("id", "?")
        reason = url_problem(link.url, link.backend)
        if reason is not None:
            raise_issues([(("url",), f"vehicle {vid}: {reason}")])
        return link


def url_problem(url: str, backend: str) -> str | None:
    """Why `url` cannot configure `backend`'s link (naming the url), or None. Both backends take every transport of
    flightapp.mavlink.url in MAVSDK's spelling; pymavlink's own (udpin:HOST:PORT) is refused for
    MAVSDK, which would not understand it."""
    from flightapp.mavlink.url import parse_url

    try:
        parse_url(url)
    except ValueError as exc:
        return str(exc)
    if backend == "mavsdk" and not re.match(r"^[a-z]+://", url):
        return (
            f"{url!r} is not a MAVSDK connection url, which spells the scheme with '://' "
            "(e.g. udpin://0.0.0.0:14540, tcpout://127.0.0.1:5760, serial:///dev/ttyACM0:57600)"
        )
    return None


def off_bar_reason(d: float, length: float) -> str | None:
    if abs(d) > length / 2 + 1e-12:
        return f"{fmt(d)} m is off the bar (|d| <= bar.length/2 = {fmt(length / 2)} m)"
    return None
