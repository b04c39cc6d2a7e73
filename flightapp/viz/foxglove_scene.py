"""The flight as a Foxglove 3D scene: one /control record (+ the mission's geometry) -> Foxglove's
well-known messages (docs/foxglove.md).

Pure: no I/O, no clock; the log and the live server (foxglove_log.py, foxglove_live.py) call the
same `control_messages` / `event_message`, so a replay in Foxglove and the live view show the same.

Frames: the world frame is named `world` and is the project's world, ENU z up [m]. The bar's frame
`bar` has its x axis along the bar axis n (eq. 1) and its y axis horizontal; a vehicle's frame
`vehicle_<id>` has its z axis along the measured thrust direction r and its x axis towards the
heading of its attitude setpoint (the log keeps r, not the measured heading); `bar_reference` is
the reference pose p*, psi* (Remark 1), its x axis horizontal at psi*.

Entities are drawn in `world` with explicit poses (not frame-locked): what a panel shows then does
not depend on a transform lookup, and the test compares them with the record's numbers directly.
"""

from __future__ import annotations

import math
from enum import Enum

import msgspec
import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from flightapp import frames
from flightapp.log.records import ControlRecord, EventRecord, MonitorRecord
from flightapp.runtime.events import EventKind

__all__ = [
    "BAR_FRAME",
    "REFERENCE_FRAME",
    "WORLD_FRAME",
    "FoxgloveMessage",
    "Pose3",
    "SceneGeometry",
    "Tension",
    "attachment_point",
    "bar_pose",
    "control_messages",
    "event_message",
    "reference_pose",
    "tension_state",
    "vehicle_frame",
    "vehicle_pose",
]

WORLD_FRAME = "world"  # ENU, z up: the project's world frame
BAR_FRAME = "bar"
REFERENCE_FRAME = "bar_reference"

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
BAR_POSE_TOPIC = "/pose/bar"
REFERENCE_POSE_TOPIC = "/pose/bar_reference"
LOG_TOPIC = "/log"

BAR_WIDTH_M = 0.03  # drawn cross-section of the bar (the model's bar is a line)
VEHICLE_SIZE_M = 0.25  # drawn diameter of a vehicle (the model's vehicle is a point mass)
CABLE_THICKNESS_M = 0.01

FoxgloveMessage = FrameTransforms | SceneUpdate | PoseInFrame | Log


# A scene comes from a /control record (our control flying) or, after an abort or the hand-over to
# the autopilots' LAND, from a /monitor record: the same bar and vehicles, no reference, no
# setpoints, no tension estimate (the cables drawn grey), so the 3D view shows the bar come down.
SceneRecord = ControlRecord | MonitorRecord


def vehicle_frame(vehicle_id: str) -> str:
    return f"vehicle_{vehicle_id}"


def vehicle_pose_topic(vehicle_id: str) -> str:
    return f"/pose/{vehicle_id}"


class SceneGeometry(msgspec.Struct, frozen=True, kw_only=True):
    """What the scene needs beyond a /control record: from the mission, and written into the log's
    metadata (`flightapp.scene`) so that a replay draws the same scene without the mission."""

    vehicle_ids: tuple[str, str]
    bar_length_m: float
    attach_m: tuple[float, float]  # d_i: attachment points along n from the centre of mass [m]
    tension_limits_n: tuple[float, float]  # the supervisor's (slack below, over-limit above) [N]
    geofence: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    METADATA_NAME = "flightapp.scene"

    def to_metadata(self) -> dict[str, str]:
        return {"geometry": msgspec.json.encode(self).decode()}

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> SceneGeometry:
        """Raises msgspec.ValidationError / DecodeError naming the bad field."""
        return msgspec.json.decode(md["geometry"], type=cls)


class Tension(Enum):
    """A cable's estimated tension against the supervisor's limits."""

    SLACK = "slack"  # below tension_min: the cable may be slack
    NOMINAL = "nominal"
    OVER = "over"  # above tension_max
    UNKNOWN = "unknown"  # no estimate (on the ground, no control law) or not finite


# distinct in hue and in brightness (a grey-scale print or a colour-blind reader still tells them)
TENSION_COLORS: dict[Tension, tuple[float, float, float, float]] = {
    Tension.SLACK: (0.15, 0.45, 1.0, 1.0),  # blue
    Tension.NOMINAL: (0.1, 0.8, 0.2, 1.0),  # green
    Tension.OVER: (1.0, 0.1, 0.1, 1.0),  # red
    Tension.UNKNOWN: (0.6, 0.6, 0.6, 0.6),  # grey
}
BAR_COLOR = (0.85, 0.65, 0.2, 1.0)
GHOST_COLOR = (0.85, 0.65, 0.2, 0.25)  # the reference bar: the bar's colour, mostly transparent
VEHICLE_COLORS = ((0.9, 0.3, 0.9, 1.0), (0.2, 0.8, 0.9, 1.0))
FENCE_COLOR = (1.0, 0.6, 0.0, 0.6)
TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)


def tension_state(tension: float | None, limits: tuple[float, float]) -> Tension:
    if tension is None or not math.isfinite(tension):
        return Tension.UNKNOWN
    if tension < limits[0]:
        return Tension.SLACK
    if tension > limits[1]:
        return Tension.OVER
    return Tension.NOMINAL


class Pose3(msgspec.Struct, frozen=True):
    """A pose in the world frame: position [m] and orientation as (x, y, z, w), Foxglove's order."""

    p: tuple[float, float, float]
    q_xyzw: tuple[float, float, float, float]


def _finite3(v: tuple[float | None, ...]) -> tuple[float, float, float] | None:
    if len(v) != 3 or any(x is None or not math.isfinite(x) for x in v):
        return None
    return (float(v[0]), float(v[1]), float(v[2]))  # type: ignore[arg-type]


def _q_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = frames.rot_to_quat(R).tolist()
    return (x, y, z, w)


def _axis_quat(x_axis: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation whose x axis is the direction `x_axis` and whose y axis is
    horizontal: yaw psi about z after pitch theta (Rz(psi) Ry(-theta)); a vertical axis takes
    psi = 0. Plain float arithmetic: it runs a few times per scene, numpy's overhead would
    dominate (~0.2 ms of cross/norm per call)."""
    ax, ay, az = x_axis
    psi = math.atan2(ay, ax) if math.hypot(ax, ay) > 1e-12 else 0.0
    theta = math.atan2(az, math.hypot(ax, ay))
    cz, sz = math.cos(psi / 2), math.sin(psi / 2)
    cy, sy = math.cos(-theta / 2), math.sin(-theta / 2)
    return (-sz * sy, cz * sy, sz * cy, cz * cy)


def bar_pose(rec: SceneRecord) -> Pose3 | None:
    p, n = _finite3(rec.bar.p), _finite3(rec.bar.n)
    if p is None or n is None or math.hypot(*n) < 1e-9:
        return None
    return Pose3(p, _axis_quat(n))


def reference_pose(rec: SceneRecord) -> Pose3 | None:
    if not isinstance(rec, ControlRecord) or rec.ref is None or rec.ref.yaw is None:
        return None
    p = _finite3(rec.ref.p)
    if p is None:
        return None
    yaw = rec.ref.yaw
    return Pose3(p, _axis_quat((math.cos(yaw), math.sin(yaw), 0.0)))


def vehicle_pose(rec: SceneRecord, i: int) -> Pose3 | None:
    v = rec.vehicles[i]
    p, r = _finite3(v.p), _finite3(v.r)
    if p is None or r is None or math.hypot(*r) < 1e-9:
        return None
    yaw = 0.0  # after the control stopped (a /monitor record): no setpoint to take the heading from
    q = rec.setpoints[i].q if isinstance(rec, ControlRecord) else None
    if q is not None and all(c is not None and math.isfinite(c) for c in q):
        w, x, y, z = q  # body FRD -> local NED: its heading, then the same heading in ENU
        yaw_ned = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))  # type: ignore[operator]
        yaw = frames.yaw_ned_to_enu(yaw_ned)
    return Pose3(p, _q_xyzw(frames.thrust_dir_yaw_to_rot(r, yaw)))  # type: ignore[arg-type]


def attachment_point(
    rec: SceneRecord, geometry: SceneGeometry, i: int
) -> tuple[float, float, float] | None:
    """Vehicle i's cable attachment point p + d_i n (eq. 4), world ENU [m]."""
    p, n = _finite3(rec.bar.p), _finite3(rec.bar.n)
    if p is None or n is None:
        return None
    d = geometry.attach_m[i]
    return (p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2])


# -- Foxglove messages ----------------------------------------------------------------------------
def _ts(t: float) -> Timestamp:
    ns = max(0, round(t * 1e9))
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _color(c: tuple[float, float, float, float]) -> Color:
    return Color(r=c[0], g=c[1], b=c[2], a=c[3])


def _pose(p: Pose3) -> Pose:
    return Pose(
        position=Vector3(x=p.p[0], y=p.p[1], z=p.p[2]),
        orientation=Quaternion(x=p.q_xyzw[0], y=p.q_xyzw[1], z=p.q_xyzw[2], w=p.q_xyzw[3]),
    )


def _at(p: tuple[float, float, float]) -> Pose:
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(w=1.0))


def _transform(t: float, child: str, p: Pose3) -> FrameTransform:
    return FrameTransform(
        timestamp=_ts(t),
        parent_frame_id=WORLD_FRAME,
        child_frame_id=child,
        translation=Vector3(x=p.p[0], y=p.p[1], z=p.p[2]),
        rotation=Quaternion(x=p.q_xyzw[0], y=p.q_xyzw[1], z=p.q_xyzw[2], w=p.q_xyzw[3]),
    )


def _label(p: tuple[float, float, float], text: str, dz: float = 0.15) -> TextPrimitive:
    return TextPrimitive(
        pose=_at((p[0], p[1], p[2] + dz)),
        billboard=True,
        font_size=14.0,
        scale_invariant=True,
        color=_color(TEXT_COLOR),
        text=text,
    )


def _entity(t: float, eid: str, **prims: object) -> SceneEntity:
    # lifetime 0 (forever): each update replaces the entity of the same id
    return SceneEntity(timestamp=_ts(t), frame_id=WORLD_FRAME, id=eid, **prims)  # type: ignore[arg-type]


def _bar_entity(
    t: float, eid: str, p: Pose3, length: float, color: tuple[float, ...]
) -> SceneEntity:
    cube = CubePrimitive(
        pose=_pose(p),
        size=Vector3(x=length, y=BAR_WIDTH_M, z=BAR_WIDTH_M),
        color=_color(color),  # type: ignore[arg-type]
    )
    return _entity(t, eid, cubes=[cube], texts=[_label(p.p, eid)])


def _fence_entity(
    t: float, lo: tuple[float, float, float], hi: tuple[float, float, float]
) -> SceneEntity:
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    # the box's 12 edges: corner pairs differing in exactly one coordinate
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    line = LinePrimitive(
        type=LinePrimitiveLineType.LineList,
        pose=_at((0.0, 0.0, 0.0)),
        thickness=0.02,
        points=[Point3(x=c[0], y=c[1], z=c[2]) for c in corners],
        indices=[k for e in edges for k in e],
        color=_color(FENCE_COLOR),
    )
    return _entity(t, "geofence", lines=[line])


def scene_update(
    geometry: SceneGeometry,
    t: float,
    rec: SceneRecord,
    poses: tuple[Pose3 | None, Pose3 | None, Pose3 | None, Pose3 | None] | None = None,
) -> SceneUpdate:
    """The scene of one /control record: bar, reference ghost, vehicles, cables, geofence.
    `poses`: (bar, reference, vehicle 1, vehicle 2) when the caller has them already."""
    bp, rp, vp0, vp1 = poses or (
        bar_pose(rec),
        reference_pose(rec),
        vehicle_pose(rec, 0),
        vehicle_pose(rec, 1),
    )
    ents: list[SceneEntity] = []
    if bp is not None:
        ents.append(_bar_entity(t, "bar", bp, geometry.bar_length_m, BAR_COLOR))
    if rp is not None:
        ents.append(_bar_entity(t, "bar_reference", rp, geometry.bar_length_m, GHOST_COLOR))
    for i, (vid, vp) in enumerate(zip(geometry.vehicle_ids, (vp0, vp1), strict=True)):
        if vp is None:
            continue
        body = SpherePrimitive(
            pose=_pose(vp),
            size=Vector3(x=VEHICLE_SIZE_M, y=VEHICLE_SIZE_M, z=0.3 * VEHICLE_SIZE_M),
            color=_color(VEHICLE_COLORS[i]),
        )
        ents.append(_entity(t, f"vehicle/{vid}", spheres=[body], texts=[_label(vp.p, vid, 0.25)]))
        a = attachment_point(rec, geometry, i)
        if a is None:
            continue
        tension = (
            rec.tensions[i] if isinstance(rec, ControlRecord) and rec.tensions is not None else None
        )
        state = tension_state(tension, geometry.tension_limits_n)
        cable = LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            pose=_at((0.0, 0.0, 0.0)),
            thickness=CABLE_THICKNESS_M,
            points=[Point3(x=vp.p[0], y=vp.p[1], z=vp.p[2]), Point3(x=a[0], y=a[1], z=a[2])],
            color=_color(TENSION_COLORS[state]),
        )
        mid = ((vp.p[0] + a[0]) / 2, (vp.p[1] + a[1]) / 2, (vp.p[2] + a[2]) / 2)
        text = f"{vid}: {state.value}" + ("" if tension is None else f" {tension:.1f} N")
        ents.append(_entity(t, f"cable/{vid}", lines=[cable], texts=[_label(mid, text, 0.0)]))
    if geometry.geofence is not None:
        ents.append(_fence_entity(t, *geometry.geofence))
    return SceneUpdate(entities=ents)


def control_messages(
    geometry: SceneGeometry, t: float, rec: SceneRecord
) -> list[tuple[str, FoxgloveMessage]]:
    """(topic, message) of one /control or /monitor record at log time t [s, the flight's clock]: the frame
    transforms (/tf), the scene (/scene), the bar's, the reference's and each vehicle's pose."""
    both = (bar_pose(rec), reference_pose(rec), vehicle_pose(rec, 0), vehicle_pose(rec, 1))
    tfs: list[FrameTransform] = []
    out: list[tuple[str, FoxgloveMessage]] = []
    v0, v1 = geometry.vehicle_ids
    frames_topics = [
        (BAR_FRAME, BAR_POSE_TOPIC),
        (REFERENCE_FRAME, REFERENCE_POSE_TOPIC),
        (vehicle_frame(v0), vehicle_pose_topic(v0)),
        (vehicle_frame(v1), vehicle_pose_topic(v1)),
    ]
    for (frame, topic), p in zip(frames_topics, both, strict=True):
        if p is None:
            continue
        tfs.append(_transform(t, frame, p))
        out.append((topic, PoseInFrame(timestamp=_ts(t), frame_id=WORLD_FRAME, pose=_pose(p))))
    return [
        (TF_TOPIC, FrameTransforms(transforms=tfs)),
        (SCENE_TOPIC, scene_update(geometry, t, rec, both)),
        *out,
    ]


_LEVELS = {
    EventKind.FAULT: LogLevel.Warning,
    EventKind.SAFE: LogLevel.Warning,
    EventKind.CHECK: LogLevel.Info,
}


def event_message(t: float, ev: EventRecord) -> tuple[str, Log]:
    """An /event record as a foxglove.Log (the Log panel; its `name` is the event's kind)."""
    msg = Log(
        timestamp=_ts(t),
        level=_LEVELS.get(ev.kind, LogLevel.Info),
        message=ev.text,
        name=ev.kind.value,
    )
    return LOG_TOPIC, msg
