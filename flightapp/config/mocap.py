"""The `mocap` section: which motion-capture system, how it is reached, its frame convention."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from flightapp.config.fields import NonEmptyText, Positive, Strict, raise_issues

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

    system: Literal["qualisys", "vicon", "optitrack", "motioncapture", "sim"]
    host: NonEmptyText | None = Field(
        None,
        description="the mocap server (QTM / Motive / Vicon / VRPN host); required to fly with "
        "qualisys, optitrack, motioncapture",
    )
    backend: Literal["vicon", "vrpn", "qualisys", "optitrack"] | None = Field(
        None,
        description="motioncapture: the libmotioncapture backend (vicon = DataStream SDK, TCP 801)",
    )
    backend_options: dict[NonEmptyText, NonEmptyText] = Field(
        default_factory=dict,
        description="motioncapture: further libmotioncapture options, passed as given "
        "(e.g. {port: '22222'} for qualisys)",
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
        transports = MOCAP_TRANSPORTS.get(self.system, ())
        if self.transport is not None and self.transport not in transports:
            issues.append(
                (
                    ("transport",),
                    f"{self.system} supports {', '.join(transports)}"
                    if transports
                    else f"{self.system}: the library picks the transport",
                )
            )
        if (self.system == "motioncapture") != (self.backend is not None):
            issues.append(
                (
                    ("backend",),
                    "required for system motioncapture (vicon, vrpn, qualisys, optitrack)"
                    if self.backend is None
                    else "only for system motioncapture",
                )
            )
        if self.backend_options and self.system != "motioncapture":
            issues.append((("backend_options",), "only for system motioncapture"))
        if self.axes is not None:
            keys = [a.lstrip("+-").lower() for a in self.axes]
            if sorted(keys) != ["x", "y", "z"]:
                issues.append((("axes",), "each of x, y, z exactly once (optionally signed)"))
        if self.system == "sim" and (self.axes is not None or self.unit is not None):
            issues.append((("axes",), "the sim system declares its convention on the wire"))
        if issues:
            raise_issues(issues)
        return self


def default_mocap() -> MocapConfig:
    """What an omitted `mocap:` section stands for: the SITL wire format (`system: sim`) on UDP 5005
    at 100 Hz, the bodies named `bar` and after the vehicle ids."""
    return MocapConfig(system="sim")
