"""The flight log's records: one typed record per channel, one encoder, one decoder each (docs/flight-log.md).

msgspec Structs rather than dataclasses: the same declaration gives the JSON Schema written into the
MCAP file (`json_schema`), a decoder that checks every field's type and names the path of a bad one
(`$.bar.p[2]`), and an encoder that takes a /control record from the control loop to bytes in a few
microseconds (the record is encoded on the loop, after the setpoints went out).

Non-finite floats: JSON has no NaN or inf, so the encoder writes null (as the v1 log did) and the
decoder gives None. Measured values are therefore typed `F` (float | None): None is "not finite when
written"; values from the configuration are plain floats.

Frames and units as in the rest of the project: positions world ENU z-up [m], velocities [m/s], the
bar axis n a unit vector (eq. 1), forces [N], angles [rad] unless the name says _deg, times [s] on
the flight's clock.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeAlias, TypeVar

import msgspec
import numpy as np

from flightapp.flight.profile import Phase
from flightapp.runtime.events import EventKind

if TYPE_CHECKING:
    from flightapp.flight.cycle import CycleOutput, MotionCommand
    from flightapp.flight.estimator import StateEstimate
    from flightapp.flight.setpoints import AttitudeThrustSetpoint
    from flightapp.links.base import AutopilotStatus
    from flightapp.mocap.receiver import MocapObservation
    from flightapp.runtime.events import FlightEvent, FlightSummary

# v1: every channel under one open schema ({"type": "object"}); /mocap/gate a {body: {reason: n}}
# map. v2: a JSON Schema per channel from these types; /mocap/gate a list of bodies; absent optional
# parts of /control written as null instead of left out. v3: the /monitor channel (the flight's end
# after the control stopped, until at rest) and the summary's `end`; a v2 log is a v3 log without them.
# The /link channel (1 Hz link figures) came within v3: a reader skips a channel it does not know
# (read_log), so older v3 readers read such a log whole, and a v3 log without /link is just older.
SCHEMA_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)

F: TypeAlias = float | None  # a measured float; None: it was NaN or inf when written
V3: TypeAlias = tuple[F, F, F]


class _Record(msgspec.Struct, frozen=True, kw_only=True):
    pass


class BarState(_Record, frozen=True, kw_only=True):
    """The bar's estimate: position p, velocity v, axis n (eq. 1), angular velocity w (perpendicular to
    n), and the age of its newest mocap pose."""

    p: V3
    v: V3
    n: V3
    w: V3
    age: F = None


class VehicleState(_Record, frozen=True, kw_only=True):
    """A vehicle's estimate: position p, velocity v, thrust direction r (its body z axis, world)."""

    p: V3
    v: V3
    r: V3


class SetpointState(_Record, frozen=True, kw_only=True):
    """The attitude-thrust setpoint sent: q (w, x, y, z) body FRD -> local NED, normalized thrust,
    the force it is meant to make [N], the tilt of the thrust direction [rad], and its two limits."""

    q: tuple[F, F, F, F]
    thrust: F
    thrust_n: F
    tilt: F
    tilt_limited: bool
    thrust_saturated: bool


class ReferenceState(_Record, frozen=True, kw_only=True):
    """The bar reference of the cycle (Remark 1): position p*, heading psi* [rad], and the share of
    m_hat in the feedforward (0 on the ground, 1 airborne)."""

    p: V3
    yaw: F
    load: F


class ErrorState(_Record, frozen=True, kw_only=True):
    """Bar position minus reference [m], bar heading minus reference [rad]."""

    p: V3
    yaw: F


class SaturationState(_Record, frozen=True, kw_only=True):
    """Which saturated channels of eq. 14 were beyond their level (x, y, z, integral)."""

    x: bool
    y: bool
    z: bool
    i: bool


class ControlRecord(_Record, frozen=True, kw_only=True):
    """/control: one control cycle. ref, u, xi, tensions, cables, err and saturation are null on the
    ground (no command, no control law); plan_t is null outside the plan."""

    t: float  # the cycle's time on the flight's clock (absolute; log times are relative)
    phase: Phase
    frame: int  # the mocap frame number the cycle used
    latency_s: F  # mocap frame arrival -> both setpoints sent
    bar: BarState
    vehicles: tuple[VehicleState, VehicleState]
    setpoints: tuple[SetpointState, SetpointState]
    ref: ReferenceState | None = None
    u: tuple[F, F, F, F, F, F] | None = None  # u_1, u_2 world ENU [N] (eq. 13)
    xi: tuple[F, F] | None = None  # the integral terms (eq. 8)
    tensions: tuple[F, F] | None = None  # estimated cable tensions [N]
    cables: tuple[F, F] | None = None  # measured cable lengths |p_i - (p + d_i n)| [m]
    err: ErrorState | None = None
    saturation: tuple[SaturationState, SaturationState] | None = None
    plan_t: F = None  # time into the plan [s]


class AutopilotState(_Record, frozen=True, kw_only=True):
    """What one autopilot last reported: armed, its mode's name, MAV_LANDED_STATE (0 undefined,
    1 on the ground, 2 in the air, 3 taking off, 4 landing) and its own position estimate (local
    NED [m]; null before it sent one)."""

    armed: bool
    mode: str
    landed_state: int
    p_ned: V3 | None = None


class MonitorRecord(_Record, frozen=True, kw_only=True):
    """/monitor: one mocap frame after the control stopped commanding (an abort, or the hand-over
    to the autopilots' LAND), until both vehicles are disarmed and at rest: what the bar and the
    vehicles did while the autopilots flew (docs/flight-log.md)."""

    t: float  # the frame's arrival on the flight's clock (absolute, as /control's t)
    state: str  # the sequencer's state (flightapp.runtime.sequencer.FlightState value)
    frame: int  # the mocap frame number
    valid: bool  # the estimate was valid (all three bodies seen, none stale)
    mocap: tuple[V3 | None, V3 | None, V3 | None]  # the frame's raw positions: bar, vehicles
    bar: BarState
    vehicles: tuple[VehicleState, VehicleState]
    autopilots: tuple[AutopilotState, AutopilotState]


class RadioFigures(_Record, frozen=True, kw_only=True):
    """A telemetry radio's newest RADIO_STATUS on the link (flightapp.links.base.RadioStatus)."""

    age_s: F  # how old it was when the /link record was made [s]
    rssi: int
    remrssi: int
    txbuf: int  # [%] free of the radio's transmit buffer
    noise: int
    remnoise: int
    rxerrors: int
    fixed: int


class LinkFigures(_Record, frozen=True, kw_only=True):
    """One vehicle's link in a /link record: the counters since the flight started
    (flightapp.links.base.LinkTraffic; null where the backend cannot know them: MAVSDK owns its
    transport) and the rates over the window since the previous /link record, against the
    link's capacity per direction (the bandwidth budget, flightapp.safety.bandwidth)."""

    vehicle: str
    url: str
    mode: str | None = None  # the autopilot's mode as it last reported it (null: never heard)
    armed: bool | None = None
    rx_packets: int
    rx_bad: int
    rx_lost: int | None  # gaps in the autopilot's sequence numbers: frames it sent, never here
    tx_setpoints: int
    tx_bytes: int | None
    rx_bytes: int | None
    tx_dropped_queue: int | None  # frames not sent: the outgoing queue was over its bound
    queue_bytes: int | None  # waiting to be sent when sampled [B]
    connects: int | None
    disconnects: int | None
    tx_bytes_per_s: F = None  # ground station -> autopilot [B/s]
    rx_bytes_per_s: F = None
    setpoints_per_s: F = None  # SET_ATTITUDE_TARGET sent [1/s] (one per control cycle)
    rx_lost_per_s: F = None
    tx_dropped_per_s: F = None
    capacity_bytes_per_s: F = None  # per direction; null: the mission gives none (not checked)
    tx_share: F = None  # tx_bytes_per_s / capacity_bytes_per_s
    rx_share: F = None
    max_share: float = 0.8  # link.max_link_share: the budget's allowed share
    # a radio's own report (RADIO_STATUS); null: none on this link (or an older log)
    radio: RadioFigures | None = None


class LinkRecord(_Record, frozen=True, kw_only=True):
    """/link, at 1 Hz of the flight's clock and once at the end: both vehicles' links."""

    t: float  # seconds since the flight started (as /event's t)
    window_s: F  # the rates' window: since the previous /link record [s] (null: none yet)
    links: tuple[LinkFigures, LinkFigures]


class EventRecord(_Record, frozen=True, kw_only=True):
    """/event: a phase change, an operator command, a check result, a fault, a safe state."""

    t: float  # seconds since the flight started
    kind: EventKind
    text: str


class FlightRecord(_Record, frozen=True, kw_only=True):
    """/flight, once at the start: what a replay needs to show the flight as it was."""

    mission: str
    vehicle_ids: tuple[str, str]
    backends: tuple[str, str]
    flavours: tuple[str, str]
    tension_limits_n: tuple[float, float]
    bar_mass_config_kg: float
    m_hat_kg: float
    cable_lengths_m: tuple[float, float]


class GateCounts(_Record, frozen=True, kw_only=True):
    """One body's mocap frames rejected by the gate, by reason (flight.estimator.GateReason), and its
    re-acquisitions at a consistent new pose."""

    body: str
    non_finite: int = 0
    bad_quaternion: int = 0
    out_of_range: int = 0
    position_jump: int = 0
    orientation_jump: int = 0
    frozen: int = 0
    reacquired: int = 0


class GateRecord(_Record, frozen=True, kw_only=True):
    """/mocap/gate, once at the end: the bar's and each vehicle's gate counts."""

    bodies: tuple[GateCounts, GateCounts, GateCounts]

    @classmethod
    def of_counts(cls, counts: Mapping[str, Mapping[str, int]]) -> GateRecord:
        """From MocapEstimator.gate_counts(): {body: {reason: n, ..., "reacquired": n}}."""
        bodies = [msgspec.convert({"body": name, **c}, GateCounts) for name, c in counts.items()]
        return cls(bodies=(bodies[0], bodies[1], bodies[2]))


class MocapSummaryRecord(_Record, frozen=True, kw_only=True):
    """The summary's `mocap` object: the system configured, the adapter that received the frames,
    and its counts (flightapp.mocap.receiver.MocapSummary)."""

    system: str
    adapter: str
    frames_accepted: int
    frames_skipped: int
    frames_missed: int
    stale: int
    rejected: dict[str, int]
    gate_rejected: dict[str, int]
    dropouts: dict[str, int]
    restarts: int


class EndRecord(_Record, frozen=True, kw_only=True):
    """The summary's `end` (v3): how the flight ended, measured after the control stopped."""

    at_rest: bool  # both disarmed, every body still for the dwell (False: the monitor timed out)
    t_end: float  # when the monitor stopped [s since the start]
    bar_p: V3 | None  # the bar's position then [m]
    bar_err_m: F  # its distance from the last reference the controller held [m]
    bar_touchdown_mps: F  # its downward speed at the touchdown [m/s] (null: never airborne)


class SummaryRecord(_Record, frozen=True, kw_only=True):
    """/summary, once at the end: the flight summary (docs/runtime.md, "Summary"; without `sim`)."""

    completed: bool
    aborted: bool
    abort_reason: str | None
    duration_s: float
    bar_pos_err_rms_m: F
    bar_pos_err_final_m: F
    bar_yaw_err_final_deg: F
    tension_min_N: dict[str, F]  # by vehicle id
    tension_max_N: dict[str, F]
    events: tuple[EventRecord, ...]
    log: str | None
    mocap: MocapSummaryRecord | None = None  # absent in logs written before it existed
    end: EndRecord | None = None  # v3; None: before v3, or the flight never armed

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self.tension_min_N)


Record: TypeAlias = (
    ControlRecord
    | EventRecord
    | FlightRecord
    | GateRecord
    | SummaryRecord
    | MonitorRecord
    | LinkRecord
)
R = TypeVar(
    "R",
    ControlRecord,
    EventRecord,
    FlightRecord,
    GateRecord,
    SummaryRecord,
    MonitorRecord,
    LinkRecord,
)


# -- builders from the runtime's types ------------------------------------------------------------
def _v3(a: Any) -> V3:
    x = a.tolist() if type(a) is np.ndarray else a
    return (x[0], x[1], x[2])


def control_record(
    t: float,
    phase: Phase,
    obs: MocapObservation,
    est: StateEstimate,
    cmd: MotionCommand | None,
    out: CycleOutput | None,
    sps: tuple[AttitudeThrustSetpoint, AttitudeThrustSetpoint],
    latency: float,
    plan_t: float | None = None,
) -> ControlRecord:
    """The /control record of one cycle (on the control loop, after the setpoints went out)."""
    ref = err = u = tensions = sat = None
    xi = cables = None
    if cmd is not None:
        r = cmd.reference
        ref = ReferenceState(p=_v3(r.position), yaw=r.yaw, load=cmd.load_fraction)
    if out is not None:
        uw = out.u_world.tolist()
        u = (uw[0], uw[1], uw[2], uw[3], uw[4], uw[5])
        xi = out.xi
        tn = out.tensions.tolist()
        tensions = (tn[0], tn[1])
        cables = out.cable_length_measured
        err = ErrorState(p=_v3(out.position_error), yaw=out.yaw_error)
        s0, s1 = out.saturation
        sat = (
            SaturationState(x=s0.x, y=s0.y, z=s0.z, i=s0.integral),
            SaturationState(x=s1.x, y=s1.y, z=s1.z, i=s1.integral),
        )
    return ControlRecord(
        t=t,
        phase=phase,
        frame=obs.frame_number,
        latency_s=latency,
        bar=_bar_state(est),
        vehicles=_vehicle_states(est),
        setpoints=(_setpoint(sps[0]), _setpoint(sps[1])),
        ref=ref,
        u=u,
        xi=xi,
        tensions=tensions,
        cables=cables,
        err=err,
        saturation=sat,
        plan_t=plan_t,
    )


def _bar_state(est: StateEstimate) -> BarState:
    bar = est.bar
    return BarState(
        p=_v3(bar.position), v=_v3(bar.velocity), n=_v3(est.n), w=_v3(est.omega), age=bar.age
    )


def _vehicle_states(est: StateEstimate) -> tuple[VehicleState, VehicleState]:
    vs = est.vehicles
    return (
        VehicleState(p=_v3(vs[0].position), v=_v3(vs[0].velocity), r=_v3(vs[0].rotation[:, 2])),
        VehicleState(p=_v3(vs[1].position), v=_v3(vs[1].velocity), r=_v3(vs[1].rotation[:, 2])),
    )


def _autopilot(st: AutopilotStatus) -> AutopilotState:
    return AutopilotState(
        armed=st.armed,
        mode=st.mode_name,
        landed_state=st.landed_state,
        p_ned=st.position_ned,
    )


def monitor_record(
    t: float,
    state: str,
    obs: MocapObservation,
    est: StateEstimate,
    statuses: tuple[AutopilotStatus, AutopilotStatus],
) -> MonitorRecord:
    """The /monitor record of one mocap frame after the control stopped."""
    poses = (obs.bar, *obs.vehicles)
    mocap = tuple(None if p is None else _v3(p.position) for p in poses)
    return MonitorRecord(
        t=t,
        state=state,
        frame=obs.frame_number,
        valid=est.valid,
        mocap=(mocap[0], mocap[1], mocap[2]),
        bar=_bar_state(est),
        vehicles=_vehicle_states(est),
        autopilots=(_autopilot(statuses[0]), _autopilot(statuses[1])),
    )


def _setpoint(sp: AttitudeThrustSetpoint) -> SetpointState:
    q = sp.q_ned_frd.tolist()
    return SetpointState(
        q=(q[0], q[1], q[2], q[3]),
        thrust=sp.thrust,
        thrust_n=sp.thrust_n,
        tilt=sp.tilt,
        tilt_limited=sp.tilt_limited,
        thrust_saturated=sp.thrust_saturated,
    )


def event_record(ev: FlightEvent) -> EventRecord:
    return EventRecord(t=round(ev.t, 4), kind=ev.kind, text=ev.text)


def summary_record(s: FlightSummary) -> SummaryRecord:
    return SummaryRecord(
        completed=s.completed,
        aborted=s.aborted,
        abort_reason=s.abort_reason,
        duration_s=round(s.duration_s, 3),
        bar_pos_err_rms_m=s.bar_pos_err_rms_m,
        bar_pos_err_final_m=s.bar_pos_err_final_m,
        bar_yaw_err_final_deg=s.bar_yaw_err_final_deg,
        tension_min_N=dict(s.tension_min_N),
        tension_max_N=dict(s.tension_max_N),
        events=tuple(event_record(e) for e in s.events),
        log=s.log,
        mocap=None
        if s.mocap is None
        else MocapSummaryRecord(
            system=s.mocap.system,
            adapter=s.mocap.adapter,
            frames_accepted=s.mocap.frames_accepted,
            frames_skipped=s.mocap.frames_skipped,
            frames_missed=s.mocap.frames_missed,
            stale=s.mocap.stale,
            rejected=dict(s.mocap.rejected),
            gate_rejected=dict(s.mocap.gate_rejected),
            dropouts=dict(s.mocap.dropouts),
            restarts=s.mocap.restarts,
        ),
        end=None
        if s.end is None
        else EndRecord(
            at_rest=s.end.at_rest,
            t_end=round(s.end.t_end, 3),
            bar_p=s.end.bar_p,
            bar_err_m=s.end.bar_err_m,
            bar_touchdown_mps=s.end.bar_touchdown_mps,
        ),
    )


# -- the one encoder, the one decoder per channel --------------------------------------------------
def _enc_hook(obj: Any) -> Any:
    # numpy scalars (a float64 from an array expression) and arrays: the values they hold
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"a flight-log record cannot hold a {type(obj).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=_enc_hook)


def encode_record(record: Record) -> bytes:
    """The JSON of a record as the log stores it (non-finite floats: null)."""
    return _ENCODER.encode(record)


@dataclass(frozen=True, slots=True)
class Channel(Generic[R]):
    """One MCAP channel: its topic, its record type, and the schema name written into the file."""

    topic: str
    type: type[R]

    @property
    def schema_name(self) -> str:
        return f"flightapp.{self.type.__name__}"

    def decoder(self) -> msgspec.json.Decoder[R]:
        return msgspec.json.Decoder(self.type)


CONTROL = Channel("/control", ControlRecord)
EVENT = Channel("/event", EventRecord)
FLIGHT = Channel("/flight", FlightRecord)
GATE = Channel("/mocap/gate", GateRecord)
SUMMARY = Channel("/summary", SummaryRecord)
MONITOR = Channel("/monitor", MonitorRecord)
LINK = Channel("/link", LinkRecord)
CHANNELS: dict[str, Channel[Any]] = {
    c.topic: c for c in (FLIGHT, CONTROL, EVENT, GATE, SUMMARY, MONITOR, LINK)
}


def json_schema(channel: Channel[Any]) -> dict[str, Any]:
    """The channel's JSON Schema (draft 2020-12), generated from its type, with every $ref inlined
    (Foxglove and PlotJuggler then see one self-contained object schema per channel)."""
    doc = msgspec.json.schema(channel.type)
    defs: dict[str, Any] = doc.pop("$defs", {})

    def inline(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str):
                return inline(copy.deepcopy(defs[ref.removeprefix("#/$defs/")]))
            return {k: inline(v) for k, v in node.items()}
        if isinstance(node, list):
            return [inline(x) for x in node]
        return node

    out: dict[str, Any] = inline(doc)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"{channel.schema_name}/v{SCHEMA_VERSION}",
        **out,
    }


def json_schema_bytes(channel: Channel[Any]) -> bytes:
    return json.dumps(json_schema(channel), separators=(",", ":")).encode()
