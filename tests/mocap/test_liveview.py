"""The `flightapp mocap` live view: geometry checks and a short run against the SITL emitter."""

from __future__ import annotations

import asyncio
import math
import socket
from dataclasses import dataclass
from types import SimpleNamespace

import pytest

from flightapp.clock import WallClock
from flightapp.config.loader import load_mission
from flightapp.mocap.adapters import make_mocap_source
from flightapp.mocap.liveview import (
    LiveModel,
    _live,
    geometry_checks,
    plain,
    run_liveview,
    yaw_tilt_deg,
)
from flightapp.mocap.wire import RigidBodyPose
from flightapp.sim.mocap_emitter import EmitterConfig, MocapEmitter

PAPER = "missions/paper_experiment.yaml"


def test_geometry_checks_attachment_distance_and_tilt() -> None:
    m = load_mission(PAPER)
    v1, v2 = m.config.vehicles
    tilt = math.radians(10.0)
    # bar axis n = body x, pitched up by 10 deg about -y: n = (cos, 0, sin)
    q = (math.cos(-tilt / 2), 0.0, math.sin(-tilt / 2), 0.0)
    p = (0.0, 0.0, 1.0)
    n = (math.cos(tilt), 0.0, math.sin(tilt))
    a1 = tuple(p[k] + v1.d * n[k] for k in range(3))
    a2 = tuple(p[k] + v2.d * n[k] for k in range(3))
    veh1 = RigidBodyPose(2, "a", (a1[0], a1[1], a1[2] + v1.cable_length), (1.0, 0.0, 0.0, 0.0))
    veh2 = RigidBodyPose(
        3, "b", (a2[0], a2[1], a2[2] + v2.cable_length + 0.2), (1.0, 0.0, 0.0, 0.0)
    )
    checks = geometry_checks(m, RigidBodyPose(1, "bar", p, q), (veh1, veh2))
    assert checks[0].value == pytest.approx(10.0)
    assert checks[1].value == pytest.approx(v1.cable_length)
    assert checks[1].ok
    assert checks[2].value == pytest.approx(v2.cable_length + 0.2)
    assert checks[2].ok is False
    assert yaw_tilt_deg((math.cos(0.5), 0.0, 0.0, math.sin(0.5)))[0] == pytest.approx(
        math.degrees(1.0)
    )


@dataclass(frozen=True)
class P:
    name: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


@pytest.mark.asyncio
async def test_live_view_runs_against_the_sitl_emitter(capsys: pytest.CaptureFixture[str]) -> None:
    m = load_mission(PAPER)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    src = make_mocap_source(m, WallClock(), sim=True, port=port)
    poses = [
        P("bar", (0.0, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0)),
        P("astec", (1.0, 0.0, 1.5), (1.0, 0.0, 0.0, 0.0)),
    ]
    em = MocapEmitter(lambda: poses, ("127.0.0.1", port), WallClock(), EmitterConfig(rate_hz=100))
    task = asyncio.create_task(em.run())
    try:
        rc = await _live(m, src, 1.2, tui=False)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    out = capsys.readouterr().out
    assert rc == 0
    assert "SITL wire format" in out
    assert "astec" in out
    assert "tarot | NO" in out  # the second vehicle is not in the stream
    assert "distance to attachment" in out


def test_live_model_counts_dropouts_and_unused_bodies() -> None:
    m = load_mission(PAPER)
    src = make_mocap_source(m, WallClock(), sim=True, port=0)
    model = LiveModel(m, src)
    from flightapp.mocap.wire import MocapFrame

    model.on_frame(
        MocapFrame(
            1,
            0,
            1000,
            (
                RigidBodyPose(1, "bar", (0, 0, 0), (1, 0, 0, 0)),
                RigidBodyPose(9, "wand", (0, 0, 0), (1, 0, 0, 0)),
            ),
        )
    )
    assert model.bodies["astec"].dropouts == 1
    assert model.bodies["bar"].seen == 1
    assert "wand" in model.others
    assert "(not used)" in plain(model)
    import io

    from rich.console import Console

    from flightapp.mocap.liveview import render

    buf = io.StringIO()
    Console(file=buf, width=200).print(render(model))
    assert "geometry" in buf.getvalue()
    assert "wand" in buf.getvalue()


def test_run_liveview_refuses_an_unusable_section(capsys: pytest.CaptureFixture[str]) -> None:
    m = load_mission(PAPER)  # qualisys without a host
    assert run_liveview(m, SimpleNamespace(duration=0.1, sim=False)) == 2
    assert "mocap.host" in capsys.readouterr().out


def test_mocap_sim_starts_the_world_and_views_it_through_the_systems_adapter(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from flightapp.runtime.launch import sim_mocap_world

    # the paper mission says qualisys (without a host): --sim needs none, the world serves QTM RT
    m = load_mission(PAPER)
    args = SimpleNamespace(duration=2.0, sim=True, no_tui=True, port=None)
    assert run_liveview(m, args, sim_mocap_world) == 0
    out = capsys.readouterr().out
    assert "QTM RT 1.25 at tcp 127.0.0.1:" in out
    assert "[SITL emulator]" in out
    assert "the SITL world streams through the QTM RT emulator" in out
    assert "rejected: none" in out
    # the bar lies on the ground at the plan's first pose: tracked, at z ~ 0
    rows = [ln for ln in out.splitlines() if ln.startswith("bar | bar | yes |")]
    assert rows, out
