"""Preflight in the SITL world: each misconfiguration refuses arming by name, with its value and
limit, and nothing arms; the shipped hover mission passes every check.

The SITL world is built from the mission, so a configuration that disagrees with the rig needs the
world built from another mission (the true rig) than the one the runtime flies: `_world_of` swaps
SimWorld for one built from the true mission. The mocap frame mistakes need a real protocol with a
convention to get wrong: `_vicon` makes the world's emitter speak Vicon Tracker's UDP stream (in a
chosen convention) and the runtime decode it with the mission's `mocap` section.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

import flightapp.mocap.adapters as adapters
import flightapp.sim.world as sim_world
from flightapp.config import load_mission
from flightapp.mocap.conventions import Y_UP, Z_UP, SourceConvention
from flightapp.runtime.events import EventKind, FlightSummary
from flightapp.sim.mocap_emitter import MocapEmitter
from flightapp.sim.mocap_servers.vicon_server import ViconTrackerSink
from tests.sitl.flights import MISSIONS, fly_sitl

pytestmark = pytest.mark.sitl

PYM = ["vehicles[0].link.backend=pymavlink"]
SHORT = ["plan.steps[0].goto.duration=1.0"]  # the passing flights: preflight, a short hover, land
CHECKS = {"mocap:", "link up", "disarmed", "landed", "ready to arm", "battery", "attitude agrees"}


def _texts(s: FlightSummary) -> list[str]:
    return [e.text for e in s.events]


def _refused(s: FlightSummary) -> str:
    """The abort reason of a flight refused at preflight, with nothing armed."""
    assert not s.completed
    assert s.abort_reason is not None
    assert s.abort_reason.startswith("preflight failed: ")
    texts = _texts(s)
    assert "both vehicles armed" not in texts
    assert not any("in attitude mode" in t for t in texts)
    # every failure is logged as a CHECK event too
    failed = [e.text for e in s.events if e.kind is EventKind.CHECK and e.text.startswith("FAILED")]
    assert failed
    assert s.abort_reason == "preflight failed: " + "; ".join(f[len("FAILED ") :] for f in failed)
    return s.abort_reason


def _world_of(monkeypatch: pytest.MonkeyPatch, true_overrides: list[str]) -> None:
    """The SITL world is the rig of hover.yaml with `true_overrides`, whatever the runtime flies."""
    true_mission = load_mission(MISSIONS / "hover.yaml", [*PYM, *true_overrides])

    class TrueRig(sim_world.SimWorld):
        def __init__(self, mission: Any, clock: Any, **kw: Any) -> None:
            super().__init__(true_mission, clock, **kw)

    monkeypatch.setattr(sim_world, "SimWorld", TrueRig)


def _vicon(monkeypatch: pytest.MonkeyPatch, source: SourceConvention) -> None:
    """The world streams Vicon Tracker UDP in the `source` convention; the runtime decodes it with
    the mission's mocap section (its axes and unit), as in the lab."""
    make = adapters.make_mocap_source

    def real_protocol(mission: Any, clock: Any, **kw: Any) -> Any:
        kw["sim"] = False
        kw["listen"] = "127.0.0.1"
        return make(mission, clock, **kw)

    class ViconRig(sim_world.SimWorld):
        def __init__(self, mission: Any, clock: Any, **kw: Any) -> None:
            super().__init__(mission, clock, **kw)
            names = [p.name for p in self._poses()]
            sink = ViconTrackerSink(self.mocap_target, names, source)
            self.emitter = MocapEmitter(
                self._poses, self.mocap_target, clock, self.emitter.cfg, sink=sink
            )

    monkeypatch.setattr(adapters, "make_mocap_source", real_protocol)
    monkeypatch.setattr(sim_world, "SimWorld", ViconRig)


def test_the_hover_mission_passes_every_preflight_check(tmp_path: Path) -> None:
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, *SHORT])
    assert s.completed, s.abort_reason
    checks = [e.text for e in s.events if e.kind is EventKind.CHECK]
    assert not any(t.startswith("FAILED") for t in checks)
    for what in CHECKS:
        assert any(what in t for t in checks), what
    for vid in ("astec", "tarot"):
        assert any(t.startswith(f"{vid}: heading offset autopilot - mocap") for t in checks)
        assert any(t.startswith(f"{vid}: hover needs") for t in checks)
        assert any(re.match(rf"{vid}: 0\.\d+ m from its attachment point", t) for t in checks)
        assert f"mocap: {vid} tracked at 100.0 Hz >= 90.0 Hz" in " ".join(checks)
    assert "bar: on the ground" in " ".join(checks)


def test_low_battery_refuses_arming_with_value_and_limit(tmp_path: Path) -> None:
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, "sim={battery_pct: {astec: 30}}"])
    reason = _refused(s)
    assert re.search(r"astec: battery (29|30)% below 40% \(safety\.battery_arm_pct\)", reason)
    assert "tarot: battery" not in reason


def test_battery_threshold_is_the_missions(tmp_path: Path) -> None:
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, "sim={battery_pct: {tarot: 70}}", "safety.battery_arm_pct=80"],
    )
    reason = _refused(s)
    assert re.search(r"tarot: battery (69|70)% below 80%", reason)
    assert re.search(r"astec: battery 9\d% below|astec: battery 100% below", reason) is None


def test_configured_cable_shorter_than_the_rig_fails_the_cable_reach(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the rig has the 1.2 m cable of the config file; the mission says 0.4 m
    _world_of(monkeypatch, [])
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, "vehicles[1].cable_length=0.4"])
    reason = _refused(s)
    m = re.search(
        r"tarot: (\d\.\d{3}) m from its attachment point \(d = -1 m\), beyond its cable "
        r"0\.4 m \+ 0\.1 m",
        reason,
    )
    assert m is not None, reason
    assert 0.55 < float(m.group(1)) < 0.65  # the vehicle stands 0.6 m beyond the bar's end
    assert "astec:" not in reason  # astec (its cable as configured) passes


def test_vehicles_at_the_wrong_ends_of_the_bar_fail_by_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the rig: astec at d = +1 m, tarot at -1 m; the mission swaps the attachment points
    _world_of(monkeypatch, [])
    s = fly_sitl("hover.yaml", tmp_path, [*PYM, "vehicles[0].d=-1.0", "vehicles[1].d=1.0"])
    reason = _refused(s)
    assert re.search(r"astec: 2\.\d{3} m from its attachment point \(d = -1 m\)", reason)
    assert re.search(r"tarot: 2\.\d{3} m from its attachment point \(d = 1 m\)", reason)


def test_y_up_mocap_declared_z_up_fails_the_attitude_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the vehicles face 30 deg: at the pose the bodies were defined in (0 deg) the mistake hides
    _vicon(monkeypatch, SourceConvention(Y_UP, "mm"))
    s = fly_sitl(
        "hover.yaml", tmp_path, [*PYM, "mocap={system: vicon}", "plan.steps[0].goto.yaw_deg=30.0"]
    )
    reason = _refused(s)
    for vid in ("astec", "tarot"):
        m = re.search(rf"{vid}: attitude differs from mocap by (\d+\.\d) deg > 5 deg", reason)
        assert m is not None, reason
        assert 25.0 < float(m.group(1)) < 35.0


def test_y_up_mocap_with_its_axes_configured_passes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the same rig and stream as above, the mission's axes right: the checks pass and it flies
    _vicon(monkeypatch, SourceConvention(Y_UP, "mm"))
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [
            *PYM,
            *SHORT,
            "mocap={system: vicon, axes: [x, -z, y]}",
            "plan.steps[0].goto.yaw_deg=30.0",
        ],
    )
    assert "both vehicles armed" in _texts(s), s.abort_reason
    assert not any(t.startswith("FAILED") for t in _texts(s))


def test_mirrored_mocap_axes_fail_the_heading_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a z-up stream read with x and y swapped (a reflection): headings turn the wrong way (30 deg
    # reads -30 deg) while level attitudes stay level
    _vicon(monkeypatch, SourceConvention(Z_UP, "mm"))
    s = fly_sitl(
        "hover.yaml",
        tmp_path,
        [*PYM, "mocap={system: vicon, axes: [y, x, z]}", "plan.steps[0].goto.yaw_deg=30.0"],
    )
    reason = _refused(s)
    for vid in ("astec", "tarot"):
        m = re.search(
            rf"{vid}: heading offset autopilot - mocap ([+-]\d+\.\d) deg exceeds 10 deg", reason
        )
        assert m is not None, reason
        assert abs(float(m.group(1)) - 60.0) < 2.0  # autopilot 30 deg - mocap -30 deg
    assert "attitude differs" not in reason
