"""Each vehicle's link budget from the mission (flightapp.safety.bandwidth): refused at load when the
link cannot carry the plan, shown by `flightapp check` and the preflight."""

from __future__ import annotations

from typing import TYPE_CHECKING

from flightapp.config.fields import Loc
from flightapp.mavlink.budget import mission_flows
from flightapp.mavlink.url import SerialUrl, parse_url
from flightapp.safety.bandwidth import LinkBudget

if TYPE_CHECKING:
    from flightapp.config.documents import MissionConfig
    from flightapp.config.vehicle import VehicleConfig


def vehicle_budget(v: VehicleConfig, setpoint_rate_hz: float) -> LinkBudget:
    """One vehicle's budget: the control cycle sends one setpoint per mocap frame."""
    link = v.link
    url = parse_url(link.url)  # valid: the vehicle section checked it
    capacity: float | None
    if link.capacity_bytes_per_s is not None:
        capacity, source = link.capacity_bytes_per_s, "link.capacity_bytes_per_s"
    elif isinstance(url, SerialUrl):
        capacity, source = url.bytes_per_s, f"{url.baud} baud / 10"
    else:
        capacity, source = None, "no capacity_bytes_per_s for a network link"
    signed = link.signing_key_file is not None or link.signing_key_env is not None
    return LinkBudget(
        vehicle_id=v.id,
        url=link.url,
        capacity_bytes_per_s=capacity,
        capacity_source=source,
        max_share=link.max_link_share,
        flows=mission_flows(setpoint_rate_hz, signed),
    )


def link_budgets(cfg: MissionConfig) -> tuple[LinkBudget, ...]:
    return tuple(vehicle_budget(v, cfg.mocap.rate_hz) for v in cfg.vehicles)


def budget_issues(cfg: MissionConfig) -> list[tuple[Loc, str]]:
    """A link over its share, naming the vehicle and the figures (at the vehicle's link url)."""
    issues: list[tuple[Loc, str]] = []
    for k, b in enumerate(link_budgets(cfg)):
        for p in b.problems():
            issues.append(
                (
                    ("vehicles", k, "link", "url"),
                    f"vehicle {b.vehicle_id}: link {b.url} cannot carry the mission at "
                    f"mocap.rate_hz = {cfg.mocap.rate_hz:g} Hz: {p}",
                )
            )
    return issues
