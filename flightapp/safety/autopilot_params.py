"""The autopilot-parameter policy: which PX4 / ArduPilot parameters the preflight reads back, the
limit each must meet and the words of each refusal (docs/field-kit.md, "Autopilot parameters").

One table, two readers: the runtime's preflight judges what it read from each autopilot
(`judge`), and the SITL world sets its mock autopilots to the field kit's values
(`field_kit_values`), so the simulated vehicles pass for the reasons a real one must.

Pure: values in, refusal texts out (no I/O, no clock).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from flightapp.mavlink.modes import Flavour

PX4_SAFE_OFFBOARD_LOSS_ACTIONS = (1, 4)  # COM_OBL_RC_ACT: Altitude, Land
EV_CTRL_REQUIRED = 0b1011  # EKF2_EV_CTRL: horizontal position, vertical position, yaw
ARDUPILOT_FS_GCS_LAND = 5  # FS_GCS_ENABLE: always Land
ARDUPILOT_MAX_FS_GCS_TIMEOUT_S = 5.0  # ArduCopter's default
GUID_OPTIONS_THRUST_BIT = 1 << 3  # ArduCopter: SET_ATTITUDE_TARGET thrust is thrust, not climb rate
# flightapp's own MAVLink system id (links.base.LinkSettings.own_system's default), which the
# ArduPilot GCS failsafe must watch
GCS_SYSTEM_ID = 245


@dataclass(frozen=True, slots=True)
class ParamContext:
    """What a limit depends on: the mission's largest setpoint loss, the app's system id."""

    max_setpoint_loss_s: float
    own_system: int = GCS_SYSTEM_ID


@dataclass(frozen=True, slots=True)
class ParamRule:
    flavour: Flavour
    name: str
    # the refusal for a value read back, the text after "<vehicle>: <name>"; None when it passes
    refuse: Callable[[float, ParamContext], str | None]
    # the value the field kit sets (None: the autopilot's default passes)
    field_kit: Callable[[ParamContext], float] | None = None


def _loss_timeout(what: str) -> Callable[[float, ParamContext], str | None]:
    def refuse(v: float, c: ParamContext) -> str | None:
        if v > c.max_setpoint_loss_s:
            return (
                f" = {v:g} s > {c.max_setpoint_loss_s:g} s: the vehicle would follow a stale "
                f"{what} that long"
            )
        return None

    return refuse


def _offboard_loss_action(v: float, c: ParamContext) -> str | None:
    if int(v) in PX4_SAFE_OFFBOARD_LOSS_ACTIONS:
        return None
    return (
        f" = {int(v)}: offboard loss must Land (4) or hold Altitude (1); "
        "Position/Hold need the vision pose flightapp stops sending, Return drags the bar away"
    )


def _ev_ctrl(v: float, c: ParamContext) -> str | None:
    if (int(v) & EV_CTRL_REQUIRED) == EV_CTRL_REQUIRED:
        return None
    return f" = {int(v)}: must fuse vision position and yaw (bits 0, 1, 3 = 11)"


def _gcs_failsafe(v: float, c: ParamContext) -> str | None:
    # If flightapp dies, GUID_TIMEOUT only levels the vehicle: it would hover on, blind, until its
    # battery failsafe. The GCS failsafe must land it, watching flightapp's heartbeats.
    if int(v) == ARDUPILOT_FS_GCS_LAND:
        return None
    return f" = {int(v)}: must be 5 (Land), or the vehicle hovers on when flightapp stops"


def _my_gcs(v: float, c: ParamContext) -> str | None:
    if int(v) == c.own_system:
        return None
    return f" = {int(v)}: the GCS failsafe must watch flightapp's system id {c.own_system}"


def _gcs_timeout(v: float, c: ParamContext) -> str | None:
    if v > ARDUPILOT_MAX_FS_GCS_TIMEOUT_S:
        return f" = {v:g} s > {ARDUPILOT_MAX_FS_GCS_TIMEOUT_S:g} s"
    return None


def _guid_options(v: float, c: ParamContext) -> str | None:
    if int(v) & GUID_OPTIONS_THRUST_BIT:
        return None
    return f"={int(v)} reads thrust as a climb rate; set bit 3 (thrust as thrust)"


def _const(v: float) -> Callable[[ParamContext], float]:
    return lambda c: v


# in the order the preflight reads them (its refusals come out in this order)
RULES: tuple[ParamRule, ...] = (
    ParamRule(Flavour.PX4, "COM_OF_LOSS_T", _loss_timeout("setpoint")),
    # offboard loss: Land (Position needs the vision pose flightapp stops sending)
    ParamRule(Flavour.PX4, "COM_OBL_RC_ACT", _offboard_loss_action, _const(4.0)),
    ParamRule(Flavour.PX4, "EKF2_EV_CTRL", _ev_ctrl),
    # stop following a stale target quickly
    ParamRule(Flavour.ARDUPILOT, "GUID_TIMEOUT", _loss_timeout("attitude"), _const(0.5)),
    # flightapp gone: Land (ArduCopter's default is off)
    ParamRule(Flavour.ARDUPILOT, "FS_GCS_ENABLE", _gcs_failsafe, _const(ARDUPILOT_FS_GCS_LAND)),
    ParamRule(Flavour.ARDUPILOT, "SYSID_MYGCS", _my_gcs, lambda c: float(c.own_system)),
    ParamRule(Flavour.ARDUPILOT, "FS_GCS_TIMEOUT", _gcs_timeout),
    ParamRule(
        Flavour.ARDUPILOT, "GUID_OPTIONS", _guid_options, _const(float(GUID_OPTIONS_THRUST_BIT))
    ),
)


def rules(flavour: Flavour) -> tuple[ParamRule, ...]:
    return tuple(r for r in RULES if r.flavour is flavour)


def judge(vid: str, rule: ParamRule, value: float | None, ctx: ParamContext) -> str | None:
    """The preflight's refusal for one parameter read back (None: it passes)."""
    if value is None:
        return f"{vid}: {rule.name} could not be read"
    why = rule.refuse(value, ctx)
    if why is None:
        return None
    return f"{vid}: {rule.name}{why}"


def field_kit_values(flavour: Flavour | str, own_system: int = GCS_SYSTEM_ID) -> dict[str, float]:
    """The parameters docs/field-kit.md asks to set on a vehicle of this flavour (the SITL world's
    mock autopilots start with them)."""
    fl = Flavour(flavour)
    ctx = ParamContext(max_setpoint_loss_s=float("inf"), own_system=own_system)
    return {r.name: r.field_kit(ctx) for r in rules(fl) if r.field_kit is not None}
