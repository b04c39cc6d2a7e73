"""The bandwidth budget of one vehicle's link: what the mission sends and asks for, per direction,
against what the link carries (pure arithmetic; the frame sizes come from flightapp.mavlink.budget).

A link is full duplex (a UART, a SiK radio in its default mode, a network): the ground station's
traffic (setpoints, vision, heartbeats) and the autopilot's (the telemetry flightapp requests, its
heartbeat) are each judged against the capacity. Refused when either direction needs more than
`max_share` of it: a link that cannot carry the plan is found at load, not in flight.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from flightapp.safety.preflight import CheckResult


class Direction(Enum):
    UP = "up"  # ground station -> autopilot
    DOWN = "down"  # autopilot -> ground station


@dataclass(frozen=True, slots=True)
class Flow:
    """One message stream on the link."""

    name: str  # the MAVLink message, e.g. SET_ATTITUDE_TARGET
    direction: Direction
    rate_hz: float
    frame_bytes: int  # one frame on the wire: header + payload + CRC (+ signature)

    @property
    def bytes_per_s(self) -> float:
        return self.rate_hz * self.frame_bytes


@dataclass(frozen=True, slots=True)
class LinkBudget:
    vehicle_id: str
    url: str
    capacity_bytes_per_s: float | None  # None: no figure (a network link without a configured one)
    capacity_source: str  # how the capacity was found, e.g. "57600 baud / 10" or "configured"
    max_share: float  # (0, 1]
    flows: tuple[Flow, ...]

    def need(self, direction: Direction) -> float:
        """[B/s] the mission needs in one direction."""
        return sum(f.bytes_per_s for f in self.flows if f.direction is direction)

    def share(self, direction: Direction) -> float | None:
        if self.capacity_bytes_per_s is None:
            return None
        return self.need(direction) / self.capacity_bytes_per_s

    @property
    def checked(self) -> bool:
        return self.capacity_bytes_per_s is not None

    def problems(self) -> list[str]:
        """Each direction over its share, with the figures (empty: it fits or is not checked)."""
        cap = self.capacity_bytes_per_s
        if cap is None:
            return []
        out = []
        for d in Direction:
            need = self.need(d)
            if need > self.max_share * cap:
                top = max((f for f in self.flows if f.direction is d), key=lambda f: f.bytes_per_s)
                out.append(
                    f"{'uplink' if d is Direction.UP else 'downlink'} needs {need:.0f} B/s = "
                    f"{100 * need / cap:.0f} % of {cap:.0f} B/s ({self.capacity_source}), over the "
                    f"{100 * self.max_share:.0f} % allowed; the largest stream is {top.name} at "
                    f"{top.rate_hz:g} Hz x {top.frame_bytes} B = {top.bytes_per_s:.0f} B/s"
                )
        return out


def check_budget(b: LinkBudget) -> CheckResult:
    """The preflight's view of a budget: the larger direction's share against max_share (the load
    already refused a link over it; preflight says what it flies with)."""
    if b.capacity_bytes_per_s is None:
        return CheckResult(
            "link_budget", b.vehicle_id, True, None, b.max_share, "",
            f"{b.vehicle_id}: link budget not checked ({b.capacity_source}); needs "
            f"{b.need(Direction.UP):.0f} B/s up, {b.need(Direction.DOWN):.0f} B/s down",
        )  # fmt: skip
    share = max(b.share(d) or 0.0 for d in Direction)
    problems = b.problems()
    ok = not problems
    msg = (
        f"{b.vehicle_id}: link budget {b.need(Direction.UP):.0f} B/s up, "
        f"{b.need(Direction.DOWN):.0f} B/s down of {b.capacity_bytes_per_s:.0f} B/s "
        f"({b.capacity_source}): {100 * share:.0f} % (limit {100 * b.max_share:.0f} %)"
        if ok
        else f"{b.vehicle_id}: link budget: " + "; ".join(problems)
    )
    return CheckResult("link_budget", b.vehicle_id, ok, share, b.max_share, "", msg)
