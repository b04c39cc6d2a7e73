"""Fault hooks of the mock autopilots: typed, injected with `MockAutopilot.inject(fault)`,
and buildable from plain dicts (YAML scenarios) with `fault_from_dict`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

Direction = Literal["in", "out", "both"]


@dataclass(frozen=True, slots=True)
class DropLink:
    """Drop MAVLink traffic: "in" (to the autopilot), "out" (from it) or both ways."""

    direction: Direction = "both"
    link: str | None = None  # one link by name, None: all links
    duration_s: float | None = None  # None: until clear_faults()


@dataclass(frozen=True, slots=True)
class RefuseArming:
    """Pre-arm check failure: arming is refused with this STATUSTEXT."""

    reason: str = "Preflight Fail: simulated fault"
    bypass_with_force: bool = False  # force-arm (21196) overrides it, like a real pre-arm check


@dataclass(frozen=True, slots=True)
class RejectOffboard:
    """Refuse OFFBOARD / GUIDED_NOGPS mode changes (as when the mode is not available)."""

    enabled: bool = True


@dataclass(frozen=True, slots=True)
class PilotTakeover:
    """The pilot flips the mode switch: PX4 -> POSCTL, ArduCopter -> LOITER."""


@dataclass(frozen=True, slots=True)
class Reboot:
    """Link silent for duration_s, then state reset (disarmed, boot mode). Params persist."""

    duration_s: float | None = None  # None: AutopilotConfig.reboot_duration_s


@dataclass(frozen=True, slots=True)
class VanishLink:
    """The link's device is gone for duration_s, then back (a serial line: the pty and its path
    vanish and return, as a USB device re-enumerates; UDP or TCP: all traffic dropped)."""

    link: str = "api"
    duration_s: float | None = None  # None: gone for good


@dataclass(frozen=True, slots=True)
class LoseFrames:
    """The link loses whole frames at random (a radio's air losses): each frame in `direction`
    ("in": towards the autopilot, "out": from it) is lost with `probability`, drawn from a
    generator seeded with `seed` (the same flight loses the same frames). The transport counts
    what it lost each way (the truth the gap counters on both ends are judged by)."""

    probability: float
    direction: Direction = "both"
    link: str = "api"
    duration_s: float | None = None  # None: until clear_faults()
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"link_loss probability must be within [0, 1], got {self.probability}")


Fault = DropLink | RefuseArming | RejectOffboard | PilotTakeover | Reboot | VanishLink | LoseFrames

_KINDS: dict[str, type[Any]] = {
    "drop_link": DropLink,
    "refuse_arming": RefuseArming,
    "reject_offboard": RejectOffboard,
    "pilot_takeover": PilotTakeover,
    "reboot": Reboot,
    "link_vanish": VanishLink,
    "link_loss": LoseFrames,
}


def fault_from_dict(d: dict[str, Any]) -> Fault:
    """{"type": "drop_link", "direction": "in", "duration_s": 2} -> DropLink("in", None, 2.0)."""
    args = dict(d)
    kind = args.pop("type", None)
    if kind not in _KINDS:
        raise ValueError(f"unknown fault type {kind!r}; one of {sorted(_KINDS)}")
    directed = kind in ("drop_link", "link_loss")
    if directed and args.get("direction", "both") not in ("in", "out", "both"):
        raise ValueError(f"{kind} direction must be in/out/both, got {args['direction']!r}")
    fault: Fault = _KINDS[kind](**args)
    return fault
