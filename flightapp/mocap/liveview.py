"""`flightapp mocap MISSION`: a live view of the mission's mocap stream, for setting up a field.

Per body: tracked or not, position (world ENU m), yaw and tilt, the rate it is seen at, the
source's declared latency, the age of its last pose, dropouts (frames without it, or with it not
tracked). The stream: datagrams, accepted, late/duplicate (stale), frames the source skipped, and
rejections by reason. Geometry: the bar's tilt, and each vehicle's distance to its cable's
attachment point on the bar, a_i = p + d_i n (n the bar body's x axis), against the cable length
l_i (the bar's length between the attachment points is not measurable from one bar body, so this is
the check). Runs until Ctrl-C or `--duration`. Exit 0 if frames arrived, 1 if none did, 2 if the
mocap section cannot be used.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightapp.clock import Clock, WallClock
from flightapp.config.loader import Mission
from flightapp.frames import axis_pitch_deg
from flightapp.mocap.adapters import MocapConfigError, MocapSource, make_mocap_source
from flightapp.mocap.conventions import quat_to_matrix
from flightapp.mocap.receiver import find_body
from flightapp.mocap.wire import MocapFrame, RigidBodyPose

RATE_WINDOW_S = 2.0


@dataclass
class BodyStats:
    name: str
    role: str
    seen: int = 0
    dropouts: int = 0
    last: RigidBodyPose | None = None
    t_last: float | None = None
    latency_s: float = 0.0
    arrivals: deque[float] = field(default_factory=deque)

    def rate_hz(self, now: float) -> float:
        while self.arrivals and self.arrivals[0] < now - RATE_WINDOW_S:
            self.arrivals.popleft()
        return len(self.arrivals) / RATE_WINDOW_S


@dataclass(frozen=True, slots=True)
class GeometryCheck:
    label: str
    value: float
    expected: float | None
    unit: str
    ok: bool | None  # None: not judged


def yaw_tilt_deg(q: tuple[float, float, float, float]) -> tuple[float, float]:
    r = quat_to_matrix(q)
    yaw = math.degrees(math.atan2(r[1][0], r[0][0]))
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, r[2][2]))))
    return yaw, tilt


def geometry_checks(
    mission: Mission,
    bar: RigidBodyPose | None,
    vehicles: tuple[RigidBodyPose | None, RigidBodyPose | None],
    tol_m: float = 0.05,
) -> list[GeometryCheck]:
    """Bar tilt; each vehicle's distance to its attachment point vs its cable length (taut when
    the vehicle holds the bar up; shorter while the bar rests on the ground)."""
    out: list[GeometryCheck] = []
    if bar is None or not bar.valid:
        return out
    r = np.asarray(quat_to_matrix(bar.quaternion))
    n = r[:, 0]
    p = np.asarray(bar.position)
    out.append(
        GeometryCheck(
            "bar tilt (axis n above horizontal)",
            axis_pitch_deg(float(n[2])),
            None,
            "deg",
            None,
        )
    )
    for vcfg, v in zip(mission.config.vehicles, vehicles, strict=True):
        if v is None or not v.valid:
            continue
        a = p + vcfg.d * n
        dist = float(np.linalg.norm(np.asarray(v.position) - a))
        out.append(
            GeometryCheck(
                f"{vcfg.id}: distance to attachment p + d n (d = {vcfg.d:+.3f} m)",
                dist,
                vcfg.cable_length,
                "m",
                dist <= vcfg.cable_length + tol_m,
            )
        )
    return out


class LiveModel:
    """What the view shows; fed by the receiver's on_frame hook."""

    def __init__(self, mission: Mission, source: MocapSource) -> None:
        self.mission = mission
        self.source = source
        b = source.receiver.bodies
        vids = mission.vehicle_ids
        self.bodies = {
            b.bar: BodyStats(b.bar, "bar"),
            b.vehicles[0]: BodyStats(b.vehicles[0], vids[0]),
            b.vehicles[1]: BodyStats(b.vehicles[1], vids[1]),
        }
        self.others: dict[str, BodyStats] = {}
        self.frames = 0
        self.last_frame: MocapFrame | None = None

    def on_frame(self, frame: MocapFrame) -> None:
        now = time.monotonic()
        self.frames += 1
        self.last_frame = frame
        for name, st in self.bodies.items():
            body = find_body(frame.bodies, name)
            if body is None or not body.valid:
                st.dropouts += 1
                continue
            st.seen += 1
            st.last, st.t_last, st.latency_s = body, now, frame.latency_s
            st.arrivals.append(now)
        for body in frame.bodies:
            key = body.name or f"#{body.id}"
            if key in self.bodies or f"#{body.id}" in self.bodies:
                continue
            st = self.others.setdefault(key, BodyStats(key, "(not used)"))
            if body.valid:
                st.seen += 1
                st.last, st.t_last, st.latency_s = body, now, frame.latency_s
                st.arrivals.append(now)
            else:
                st.dropouts += 1

    def current(
        self,
    ) -> tuple[RigidBodyPose | None, tuple[RigidBodyPose | None, RigidBodyPose | None]]:
        b = self.source.receiver.bodies
        return (
            self.bodies[b.bar].last,
            (self.bodies[b.vehicles[0]].last, self.bodies[b.vehicles[1]].last),
        )

    def rows(self) -> list[list[str]]:
        now = time.monotonic()
        out = []
        for st in [*self.bodies.values(), *self.others.values()]:
            if st.last is None:
                out.append(
                    [
                        st.role,
                        st.name,
                        "NO",
                        "-",
                        "-",
                        "-",
                        f"{st.rate_hz(now):.0f}",
                        "-",
                        "-",
                        str(st.dropouts),
                    ]
                )
                continue
            x, y, z = st.last.position
            yaw, tilt = yaw_tilt_deg(st.last.quaternion)
            age = (now - st.t_last) * 1e3 if st.t_last is not None else float("nan")
            tracked = "yes" if age < 250 else "STALE"
            out.append(
                [
                    st.role,
                    st.name,
                    tracked,
                    f"{x:+.3f} {y:+.3f} {z:+.3f}",
                    f"{yaw:+.1f}",
                    f"{tilt:.1f}",
                    f"{st.rate_hz(now):.0f}",
                    f"{st.latency_s * 1e3:.1f}",
                    f"{age:.0f}",
                    str(st.dropouts),
                ]
            )
        return out

    def stream_line(self) -> str:
        c = self.source.receiver.counters
        rej = ", ".join(f"{k} {v}" for k, v in sorted(c.rejected.items())) or "none"
        return (
            f"datagrams {c.datagrams}  accepted {c.accepted}  stale {c.stale}  source gaps {c.missed}  "
            f"restarts {c.restarts}  foreign {c.foreign}  control {c.control}  rejected: {rej}"
        )


HEADERS = [
    "role",
    "body",
    "tracked",
    "x y z [m, ENU]",
    "yaw [deg]",
    "tilt [deg]",
    "rate [Hz]",
    "latency [ms]",
    "age [ms]",
    "dropouts",
]


def render(model: LiveModel) -> Any:
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    t = Table(title=f"mocap: {model.source.protocol}", expand=False)
    for h in HEADERS:
        t.add_column(h, justify="right" if h not in ("role", "body") else "left")
    for row in model.rows():
        t.add_row(*row, style="red" if row[2] != "yes" else None)
    g = Table(title="geometry", expand=False)
    for h in ("check", "value", "expected", "ok"):
        g.add_column(h)
    bar, veh = model.current()
    for chk in geometry_checks(model.mission, bar, veh):
        exp = "-" if chk.expected is None else f"<= {chk.expected:.3f} {chk.unit} (cable)"
        ok = "" if chk.ok is None else ("ok" if chk.ok else "LONGER THAN CABLE")
        g.add_row(chk.label, f"{chk.value:.3f} {chk.unit}", exp, ok)
    return Group(*(Text(s) for s in model.source.describe), t, g, Text(model.stream_line()))


def plain(model: LiveModel) -> str:
    lines = [" | ".join(HEADERS)] + [" | ".join(r) for r in model.rows()]
    bar, veh = model.current()
    for chk in geometry_checks(model.mission, bar, veh):
        lines.append(
            f"{chk.label}: {chk.value:.3f} {chk.unit}"
            + ("" if chk.expected is None else f" (cable {chk.expected:.3f})")
        )
    lines.append(model.stream_line())
    return "\n".join(lines)


async def _live(
    mission: Mission, source: MocapSource, duration: float | None, tui: bool, opened: bool = False
) -> int:
    from rich.console import Console
    from rich.live import Live

    model = LiveModel(mission, source)
    source.receiver.on_frame = model.on_frame
    console = Console()
    if not opened:
        await source.open()
    for line in source.describe:
        console.print(line)
    t_end = None if duration is None else time.monotonic() + duration
    try:
        if tui and console.is_terminal:
            with Live(render(model), console=console, refresh_per_second=4) as live:
                while t_end is None or time.monotonic() < t_end:
                    await asyncio.sleep(0.25)
                    live.update(render(model))
        else:
            while t_end is None or time.monotonic() < t_end:
                await asyncio.sleep(min(1.0, max(0.0, t_end - time.monotonic())) if t_end else 1.0)
                console.print(plain(model), highlight=False)
    finally:
        await source.close()
    return 0 if model.frames > 0 else 1


# the SITL world around the mission's mocap adapter, opened (runtime.launch.sim_mocap_world): handed
# in by the CLI, since nothing below the launcher imports the simulator
SimWorld = Callable[[Mission, Clock], AbstractAsyncContextManager[MocapSource]]


async def _live_sim(mission: Mission, duration: float | None, tui: bool, world: SimWorld) -> int:
    async with world(mission, WallClock()) as source:
        return await _live(mission, source, duration, tui, opened=True)


def run_liveview(mission: Mission, args: Any, sim_world: SimWorld | None = None) -> int:
    """CLI entry: args.duration (s or None), args.sim (bool: start the SITL world, as `flightapp fly
    --sim` does, and view it), args.no_tui (bool: plain text once a second), args.port (int or None:
    override the local UDP port; without --sim)."""
    duration = getattr(args, "duration", None)
    tui = not getattr(args, "no_tui", False)
    try:
        if getattr(args, "sim", False):
            if sim_world is None:
                raise ValueError("--sim needs the SITL world, which only the CLI starts")
            return asyncio.run(_live_sim(mission, duration, tui, sim_world))
        source = make_mocap_source(mission, WallClock(), port=getattr(args, "port", None))
        return asyncio.run(_live(mission, source, duration, tui))
    except (MocapConfigError, ValueError) as exc:
        print(f"flightapp mocap: {exc}")
        return 2
    except KeyboardInterrupt:
        return 0
    except OSError as exc:
        print(f"flightapp mocap: {exc}")
        return 2
