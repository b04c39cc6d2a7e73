"""The Foxglove channels of a flight: fed by the records the flight log writes, written into the same
MCAP file and, when asked, to the live server (docs/foxglove.md).

One code path for the file and the live view: `FoxgloveView` takes each record the flight log
writes (FlightLogWriter.add_tap, on the log writer's thread, off the control loop), turns the
/control and /event ones into Foxglove's well-known messages (foxglove_scene), encodes each once
(protobuf, with the SDK's own descriptors as the schema) and hands the bytes to its sinks: the
MCAP file (`McapSink`) and the WebSocket server (foxglove_live.LiveServer), which also gets the
log's own JSON channels so a live client sees every channel the file has.

The 3D channels are decimated to `rate_hz` of log time (the /control channel keeps every cycle for
the plots): a scene per cycle at 100-250 Hz would triple the log for no visible gain.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import msgspec
from foxglove.messages import FrameTransforms, Log, PoseInFrame, SceneUpdate

from flightapp.log.flightlog import FlightLogWriter
from flightapp.log.records import (
    CHANNELS,
    CONTROL,
    EVENT,
    MONITOR,
    ControlRecord,
    EventRecord,
    MonitorRecord,
    Record,
    encode_record,
    json_schema_bytes,
)
from flightapp.viz.foxglove_scene import (
    BAR_POSE_TOPIC,
    LOG_TOPIC,
    REFERENCE_POSE_TOPIC,
    SCENE_TOPIC,
    TF_TOPIC,
    FoxgloveMessage,
    SceneGeometry,
    SceneRecord,
    control_messages,
    event_message,
    vehicle_pose_topic,
)

if TYPE_CHECKING:
    from mcap.writer import Writer

    from flightapp.config.loader import Mission

__all__ = [
    "DEFAULT_RATE_HZ",
    "ChannelSpec",
    "FoxgloveSink",
    "FoxgloveView",
    "McapSink",
    "attach_to_log",
    "channel_specs",
    "scene_geometry",
]

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 20.0


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    """A channel as both MCAP and the Foxglove WebSocket protocol declare it."""

    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" (a FileDescriptorSet) | "jsonschema"
    schema_data: bytes
    message_encoding: str  # "protobuf" | "json"


class FoxgloveSink(Protocol):
    """Where the view's messages go: the MCAP file, the live server."""

    def advertise(self, specs: Sequence[ChannelSpec]) -> None:
        """Declare every channel, once, before the first message (a live client can subscribe at
        once; the live server needs them all together: foxglove_live.LiveServer)."""

    def publish(self, spec: ChannelSpec, data: bytes, t_ns: int) -> None: ...


def _spec_of(topic: str, msg: FoxgloveMessage | type[FoxgloveMessage]) -> ChannelSpec:
    s = (msg if isinstance(msg, type) else type(msg)).get_schema()
    return ChannelSpec(topic, s.name, s.encoding, bytes(s.data), "protobuf")


def _log_spec(topic: str) -> ChannelSpec:
    ch = CHANNELS[topic]
    return ChannelSpec(topic, ch.schema_name, "jsonschema", json_schema_bytes(ch), "json")


def channel_specs(vehicle_ids: Sequence[str]) -> list[ChannelSpec]:
    """Every channel a flight's view publishes: the log's and the Foxglove ones (a live server
    creates them all before it serves, so a client can subscribe before the first message).
    They depend on the vehicles' ids only, known from the mission before anything connects."""
    fox: list[tuple[str, type[FoxgloveMessage]]] = [
        (TF_TOPIC, FrameTransforms),
        (SCENE_TOPIC, SceneUpdate),
        (BAR_POSE_TOPIC, PoseInFrame),
        (REFERENCE_POSE_TOPIC, PoseInFrame),
        *((vehicle_pose_topic(v), PoseInFrame) for v in vehicle_ids),
        (LOG_TOPIC, Log),
    ]
    return [_log_spec(t) for t in CHANNELS] + [_spec_of(t, m) for t, m in fox]


class McapSink:
    """The Foxglove channels into the flight log's own MCAP file (one file per flight). Only the
    view's own channels: the log's channels are the log writer's."""

    def __init__(self, writer: Writer) -> None:
        self._w = writer
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0

    def advertise(self, specs: Sequence[ChannelSpec]) -> None:
        pass  # a file's channel is registered with its first message: no empty channels

    def publish(self, spec: ChannelSpec, data: bytes, t_ns: int) -> None:
        if spec.message_encoding != "protobuf":
            return  # a log channel: already in the file
        cid = self._channels.get(spec.topic)
        if cid is None:
            sid = self._schemas.get(spec.schema_name)
            if sid is None:
                sid = self._w.register_schema(
                    spec.schema_name, spec.schema_encoding, spec.schema_data
                )
                self._schemas[spec.schema_name] = sid
            cid = self._w.register_channel(spec.topic, spec.message_encoding, sid)
            self._channels[spec.topic] = cid
        self._w.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq)
        self._seq += 1


class FoxgloveView:
    """The tap on the flight log's records (see the module doc). Never raises into the log writer:
    a failure stops the Foxglove channels (logged once), and the flight log goes on."""

    def __init__(
        self,
        geometry: SceneGeometry,
        sinks: Sequence[FoxgloveSink],
        rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"foxglove rate must be > 0 Hz, got {rate_hz}")
        self.geometry = geometry
        self.sinks = list(sinks)
        self._period_ns = round(1e9 / rate_hz)
        self._next_ns: int | None = None
        self._decode = CONTROL.decoder()
        self._decode_monitor = MONITOR.decoder()
        self._log_specs: dict[str, ChannelSpec] = {}
        self.failed: str | None = None
        self.scenes = 0  # control records turned into a scene

    def __call__(self, topic: str, t: float, record: Record | bytes) -> None:
        if self.failed is not None:
            return
        try:
            self._on_record(topic, t, record)
        except Exception as e:  # the view is not flight-critical: the log must go on
            self.failed = f"{type(e).__name__}: {e}"
            log.error(
                "foxglove channels stopped at t=%.3f s (%s); the flight log goes on", t, self.failed
            )

    def _on_record(self, topic: str, t: float, record: Record | bytes) -> None:
        t_ns = max(0, round(t * 1e9))
        data = record if type(record) is bytes else encode_record(record)  # type: ignore[arg-type]
        self._forward_log_channel(topic, data, t_ns)
        msgs: list[tuple[str, FoxgloveMessage]]
        if topic in (CONTROL.topic, MONITOR.topic):
            nxt = self._next_ns
            if nxt is not None and t_ns < nxt:
                return
            # the next scene one period after this one's slot (a steady rate), or after this
            # record when the records stopped for more than a period (no burst to catch up)
            base = t_ns if nxt is None or t_ns - nxt >= self._period_ns else nxt
            self._next_ns = base + self._period_ns
            rec: SceneRecord
            if isinstance(record, ControlRecord | MonitorRecord):
                rec = record
            elif topic == CONTROL.topic:
                rec = self._decode.decode(data)
            else:
                rec = self._decode_monitor.decode(data)
            msgs = control_messages(self.geometry, t, rec)
            self.scenes += 1
        elif topic == EVENT.topic:
            ev = (
                record
                if isinstance(record, EventRecord)
                else msgspec.json.decode(data, type=EventRecord)
            )
            msgs = [event_message(t, ev)]
        else:
            return
        for tp, msg in msgs:
            spec, body = _spec_of(tp, msg), msg.encode()
            for s in self.sinks:
                s.publish(spec, body, t_ns)

    def _forward_log_channel(self, topic: str, data: bytes, t_ns: int) -> None:
        """The log's own JSON channel to the sinks that do not already have it (the live server)."""
        spec = self._log_specs.get(topic)
        if spec is None:
            spec = self._log_specs[topic] = _log_spec(topic)
        for s in self.sinks:
            s.publish(spec, data, t_ns)


def scene_geometry(mission: Mission, tension_limits_n: tuple[float, float]) -> SceneGeometry:
    """The scene's geometry from the mission (the supervisor's tension limits as the runtime
    resolved them: their defaults depend on the static tensions)."""
    cfg = mission.config
    params = mission.system_params()
    fence = cfg.safety.geofence
    return SceneGeometry(
        vehicle_ids=(mission.vehicle_ids[0], mission.vehicle_ids[1]),
        bar_length_m=float(cfg.bar.length),
        attach_m=(params.vehicles[0].d, params.vehicles[1].d),
        tension_limits_n=tension_limits_n,
        geofence=None
        if fence is None
        else (
            (float(fence.min[0]), float(fence.min[1]), float(fence.min[2])),
            (float(fence.max[0]), float(fence.max[1]), float(fence.max[2])),
        ),
    )


def attach_to_log(
    flight_log: FlightLogWriter,
    geometry: SceneGeometry,
    live: FoxgloveSink | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> FoxgloveView:
    """The Foxglove channels into the flight log's file (and to `live`): one call from the runtime.
    The geometry goes into the file's metadata, for a replay without the mission."""
    flight_log.add_metadata(SceneGeometry.METADATA_NAME, geometry.to_metadata())
    sinks: list[FoxgloveSink] = [McapSink(flight_log.mcap_writer)]
    if live is not None:
        sinks.append(live)
        live.advertise(channel_specs(geometry.vehicle_ids))  # declared with the server (LiveServer)
    view = FoxgloveView(geometry, sinks, rate_hz)
    flight_log.add_tap(view)
    return view
