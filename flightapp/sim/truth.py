"""What really happened in the SITL world: the ground truth a flight is judged by.

The app only knows what its links and the mocap tell it; after a fault those can be lost or wrong.
The fault-injection suite (tests/sitl/test_faults.py, docs/faults.md) judges each flight's end by
this record instead: were both vehicles disarmed on the ground, how hard did the bar and the
vehicles touch down, and since when was everything at rest.

Pure: fed samples of the physics and the mock autopilots on the world's clock; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field


@dataclass(frozen=True, slots=True)
class Touchdown:
    """A body reaching the ground after having been off it."""

    t: float  # world clock [s]
    body: str  # 'bar' or a vehicle id
    speed_mps: float  # speed of the lowest point at contact [m/s]


@dataclass(frozen=True, slots=True)
class SenderGaps:
    """The frames one sender's (sysid, compid) sequence numbers say an autopilot's link received
    and missed, as PX4's MavlinkReceiver::update_rx_stats counts them per component."""

    link: str  # the mock's link ("api", "gcs")
    sysid: int
    compid: int
    received: int
    lost: int  # gaps in the sender's sequence (frames sent that never arrived whole)


@dataclass(frozen=True, slots=True)
class LineTruth:
    """What a vehicle's API link itself did to the frames (SITL only; a real one does not say)."""

    lost_up: int = 0  # frames lost towards the autopilot (sim.faults link_loss)
    lost_down: int = 0  # frames lost towards the app
    overflow_down: int = 0  # frames towards the app an emulated line's full buffer dropped
    radio_status: int = 0  # RADIO_STATUS frames the line injected as a SiK radio


@dataclass(frozen=True, slots=True)
class VehicleEnd:
    vehicle_id: str
    armed: bool
    on_ground: bool
    mode: str  # the mock autopilot's mode at the end
    uplink: tuple[SenderGaps, ...] = ()  # what the autopilot received, per sender and link
    api_link: LineTruth = LineTruth()


@dataclass(frozen=True, slots=True)
class SimOutcome:
    """The world's state at the end of a flight, and how it got there (times on the flight clock)."""

    vehicles: tuple[VehicleEnd, VehicleEnd]
    bar_on_ground: bool
    touchdowns: tuple[Touchdown, ...]
    at_rest_since: float | None  # both disarmed on the ground and the bar on the ground since then
    faults: tuple[tuple[float, str], ...]  # (time injected, what)
    cables_broken: tuple[bool, bool]

    @property
    def safe(self) -> bool:
        """Nothing armed, everything on the ground."""
        return self.bar_on_ground and all(v.on_ground and not v.armed for v in self.vehicles)

    def max_touchdown_speed(self, body: str, after: float = -math.inf) -> float:
        """The hardest touchdown of `body` after time `after` (0 when it never touched down)."""
        speeds = [d.speed_mps for d in self.touchdowns if d.body == body and d.t >= after]
        return max(speeds, default=0.0)

    def as_json(self) -> dict[str, object]:
        return {
            "safe": self.safe,
            "vehicles": [
                {
                    "id": v.vehicle_id,
                    "armed": v.armed,
                    "on_ground": v.on_ground,
                    "mode": v.mode,
                    "uplink": [asdict(g) for g in v.uplink],
                    "api_link": asdict(v.api_link),
                }
                for v in self.vehicles
            ],
            "bar_on_ground": self.bar_on_ground,
            "at_rest_since": None if self.at_rest_since is None else round(self.at_rest_since, 3),
            "touchdowns": [
                {"t": round(d.t, 3), "body": d.body, "speed_mps": round(d.speed_mps, 3)}
                for d in self.touchdowns
            ],
            "faults": [{"t": round(t, 3), "fault": f} for t, f in self.faults],
            "cables_broken": list(self.cables_broken),
        }


@dataclass(slots=True)
class _Contact:
    on_ground: bool
    speed: float = 0.0  # the body's last airborne speed [m/s]


@dataclass(slots=True)
class TruthRecorder:
    """Touchdowns and the time of coming to rest, from samples taken every physics wake-up."""

    vehicle_ids: tuple[str, str]
    touchdowns: list[Touchdown] = field(default_factory=list)
    at_rest_since: float | None = None
    _contacts: dict[str, _Contact] = field(default_factory=dict)

    def sample(
        self,
        t: float,
        bar_on_ground: bool,
        bar_lowest_speed: float,
        vehicles_on_ground: tuple[bool, bool],
        vehicle_speeds: tuple[float, float],
        armed: tuple[bool, bool],
    ) -> None:
        """One sample: on-ground flags, the speed of each body's lowest point, armed states."""
        bodies = (
            ("bar", bar_on_ground, bar_lowest_speed),
            (self.vehicle_ids[0], vehicles_on_ground[0], vehicle_speeds[0]),
            (self.vehicle_ids[1], vehicles_on_ground[1], vehicle_speeds[1]),
        )
        for name, on, speed in bodies:
            c = self._contacts.get(name)
            if c is None:
                self._contacts[name] = _Contact(on, speed)
                continue
            if on and not c.on_ground:
                # the contact is a penalty spring: the speed just before it is the impact speed
                self.touchdowns.append(Touchdown(t, name, max(c.speed, speed)))
            c.on_ground = on
            if not on:
                c.speed = speed
        rest = bar_on_ground and all(vehicles_on_ground) and not any(armed)
        if not rest:
            self.at_rest_since = None
        elif self.at_rest_since is None:
            self.at_rest_since = t
