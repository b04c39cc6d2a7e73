"""The operator dashboard: a Textual app fed by a SnapshotSource (the flight's control socket, or a
replayed log). It runs in its own process (`flightapp monitor`, spawned by `flightapp fly`), never in
the flight's: rendering cannot delay the control loop, and a crash here leaves the flight flying.

Keys (roles: operator = every command; monitor = read-only, abort only; replay = no commands):
  c then y   confirm take-off (arm and start), only while the flight awaits the confirmation
  h          hold (again: resume)          l  land            a  abort, at once
  q          quit (an operator's dashboard: only once both vehicles are disarmed)
  space + -  replay: pause, faster, slower; left/right: 10 s back/forward
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any, ClassVar

from rich.console import Group
from rich.table import Table
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.css.query import NoMatches
from textual.widgets import Footer, Static

from flightapp.runtime.snapshot import FlightSnapshot, VehicleSnapshot
from flightapp.tui import render as R
from flightapp.tui.replay import ReplaySource as _ReplayLike
from flightapp.tui.source import SnapshotSource

CONFIRM_WINDOW_S = 10.0  # the second step of the arm must follow the first within this time
HISTORY = 120  # samples of the error sparklines (12 s at 10 Hz)
_OPERATOR_ACTIONS = frozenset({"confirm", "yes", "cancel", "hold", "land"})
_REPLAY_ACTIONS = frozenset({"pause", "faster", "slower", "seek_back", "seek_forward"})
_OPERATOR_KEYS = {"c": "confirm", "y": "confirm", "h": "hold", "l": "land"}


class DashboardApp(App[int]):
    TITLE = "flightapp"
    CSS = """
    Screen { layout: vertical; }
    #top { height: 5; }
    #info { width: 1fr; padding: 0 1; }
    #safety { width: 1fr; }
    #middle { height: auto; min-height: 12; }
    #bar { width: 1fr; border: round $primary; padding: 0 1; height: auto; }
    #sketch { width: 38; border: round $primary; height: auto; }
    #vehicles { height: auto; }
    .vehicle { width: 1fr; border: round $secondary; padding: 0 1; height: auto; }
    #events { height: 1fr; min-height: 4; border: round $accent; padding: 0 1; }
    #status { height: 1; padding: 0 1; background: $boost; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "confirm", "confirm take-off (c, y)"),
        Binding("y", "yes", "yes", show=False),
        Binding("n,escape", "cancel", "cancel", show=False),
        Binding("h", "hold", "hold/resume"),
        Binding("l", "land", "land"),
        Binding("a", "abort", "ABORT"),
        Binding("ctrl+c", "interrupt", "abort", show=False, priority=True),
        Binding("space", "pause", "pause"),
        Binding("plus,equals_sign", "faster", "faster"),
        Binding("minus", "slower", "slower"),
        Binding("left", "seek_back", "-10 s", show=False),
        Binding("right", "seek_forward", "+10 s", show=False),
        Binding("q", "quit", "quit"),
    ]

    def __init__(self, source: SnapshotSource, title: str | None = None) -> None:
        super().__init__()
        self.source = source
        self.role = source.role
        self.snapshot: FlightSnapshot | None = None
        self.status_text = ""
        self.ended = False  # the source ended: the flight closed the socket
        self.confirm_pending_until: float | None = None
        self.acks: list[dict[str, Any]] = []
        self._dirty = True
        self._history: deque[tuple[float, float, float]] = deque(maxlen=HISTORY)
        if title:
            self.title = title

    # -- layout ------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        with Horizontal(id="top"):
            yield Static(id="info")
            yield Static(id="safety")
        with Horizontal(id="middle"):
            yield Static(id="bar")
            yield Static(id="sketch")
        with Horizontal(id="vehicles"):
            yield Static(id="veh0", classes="vehicle")
            yield Static(id="veh1", classes="vehicle")
        yield Static(id="events")
        yield Static(id="status")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#bar").border_title = "bar"
        self.query_one("#sketch").border_title = "top view"
        self.query_one("#events").border_title = "events (newest first)"
        self.run_worker(self._follow(), name="source", exit_on_error=False)
        self.set_interval(1.0 / 15.0, self._refresh)
        self._refresh()

    async def _follow(self) -> None:
        try:
            await self.source.run(self._on_snapshot, self._on_status)
        finally:
            self.ended = True
            self._dirty = True

    # -- data --------------------------------------------------------------------------------
    def _on_snapshot(self, snap: FlightSnapshot) -> None:
        prev = self.snapshot
        if prev is not None and snap.t < prev.t:  # a replay seeking back
            self._history.clear()
        if prev is None or snap.t != prev.t:
            self._history.append(
                (
                    snap.t,
                    math.nan if snap.position_error_m is None else 100.0 * snap.position_error_m,
                    math.nan if snap.yaw_error_deg is None else abs(snap.yaw_error_deg),
                )
            )
        self.snapshot = snap
        if self.confirm_pending_until is not None and not snap.awaiting_confirmation:
            self.confirm_pending_until = None
        self._dirty = True

    def _on_status(self, text: str) -> None:
        self.say(text)

    def say(self, text: str) -> None:
        self.status_text = text
        self._dirty = True

    def _refresh(self) -> None:
        if self.confirm_pending_until is not None and time.monotonic() > self.confirm_pending_until:
            self.confirm_pending_until = None
            self.say("take-off confirmation timed out: press c again")
        if not self._dirty:
            return
        try:
            self._render_panels()
        except NoMatches:  # the app is closing: its widgets are gone
            return
        self._dirty = False

    def _render_panels(self) -> None:
        s = self.snapshot
        self.query_one("#info", Static).update(self._info(s))
        self.query_one("#safety", Static).update(
            R.safety_banner(s.safety_state, s.safety_reason)
            if s is not None
            else R.safety_banner("—", "no snapshot yet")
        )
        self.query_one("#bar", Static).update(self._bar(s))
        self.query_one("#sketch", Static).update(
            R.sketch(s, width=36, height=7) if s else Text("no pose yet")
        )
        for i in (0, 1):
            w = self.query_one(f"#veh{i}", Static)
            if s is None:
                w.update(Text(f"vehicle {i + 1}: —"))
                continue
            w.border_title = f"{i + 1}: {s.vehicles[i].vehicle_id}"
            w.update(self._vehicle(s.vehicles[i]))
        self.query_one("#events", Static).update(self._events(s))
        self.query_one("#status", Static).update(self._status())

    # -- panels ------------------------------------------------------------------------------
    def _info(self, s: FlightSnapshot | None) -> Text:
        t = Text()
        role = {"operator": "OPERATOR", "monitor": "read-only monitor", "replay": "REPLAY"}
        t.append(f"{role.get(self.role, self.role)}  ", style="bold reverse")
        if s is None:
            t.append("  waiting for the flight…")
            return t
        t.append(f"  {s.mission}", style="bold")
        t.append(f"   phase {s.phase}", style="bold cyan")
        t.append(f"   T+{R.clock(s.t)}")
        t.append(f"   plan {R.clock(s.plan_t)}" + ("  (held)" if s.holding else ""))
        t.append(f"\nstep  {s.step or R.NONE}\nnext  {s.next_step or R.NONE}")
        t.append(
            f"\nlatency p50 {R.num(s.latency_ms_p50, '.1f', 'ms')}  max "
            f"{R.num(s.latency_ms_max, '.1f', 'ms')}   mocap {R.num(s.mocap_rate_hz, '.0f', 'Hz')}"
        )
        if s.awaiting_confirmation:
            t.append("\nPREFLIGHT PASSED: waiting for take-off confirmation", style="bold yellow")
        elif s.done:
            t.append("\nflight ended", style="bold")
        if isinstance(self.source, _ReplayLike):
            t.append(
                f"\nreplay {'PAUSED' if self.source.paused else 'playing'} x{self.source.speed:g}",
                style="bold magenta",
            )
        return t

    def _bar(self, s: FlightSnapshot | None) -> Group | Text:
        if s is None:
            return Text("—")
        g = Table.grid(padding=(0, 1))
        g.add_column(style="bold", no_wrap=True)
        g.add_column(no_wrap=True)
        g.add_row("position", f"{R.vec(s.bar_position)} m")
        g.add_row("setpoint", f"{R.vec(s.reference_position)} m")
        g.add_row(
            "heading",
            f"{R.num(s.bar_yaw_deg, '+.1f', '°')}  setpoint {R.num(s.reference_yaw_deg, '+.1f', '°')}"
            f"   pitch {R.num(s.bar_pitch_deg, '+.2f', '°')}",
        )
        pos = [h[1] for h in self._history]
        yaw = [h[2] for h in self._history]
        g.add_row(
            "|e_p|",
            Text(f"{R.num(None if not pos else pos[-1], '6.2f', 'cm')} ")
            + Text(R.sparkline(pos, 40), style="cyan"),
        )
        g.add_row(
            "|e_yaw|",
            Text(f"{R.num(None if not yaw else yaw[-1], '6.2f', '°')}  ")
            + Text(R.sparkline(yaw, 40), style="cyan"),
        )
        lo, hi = s.tension_limits_n
        for i in (0, 1):
            g.add_row(
                f"T{i + 1} {s.vehicles[i].vehicle_id}",
                R.gauge(None if s.tensions_n is None else s.tensions_n[i], lo, hi),
            )
        g.add_row(
            "bar mass",
            f"estimated {R.num(s.bar_mass_estimate_kg, '.3f', 'kg')}  "
            f"configured {R.num(s.bar_mass_config_kg, '.3f', 'kg')}",
        )
        return Group(g)

    def _vehicle(self, v: VehicleSnapshot) -> Table:
        g = Table.grid(padding=(0, 1))
        for style in ("bold", "", "bold", ""):
            g.add_column(style=style, no_wrap=True)
        link = Text(f"{v.backend or R.NONE} {v.flavour}".strip())
        if not v.connected:
            link.append("  DISCONNECTED", style="bold red")
        armed = Text("ARMED", style="bold red") if v.armed else Text("disarmed")
        mode = f"{v.mode or R.NONE}{' (attitude)' if v.in_attitude_mode else ''}"
        perr = None if v.position_error_m is None else 100.0 * v.position_error_m
        thrust = Text(f"{R.num(v.thrust, '.3f')} ({R.num(v.thrust_n, '.1f', 'N')})")
        if v.thrust_saturated:
            thrust.append(" SAT", style="bold red")
        tilt = Text(R.num(v.tilt_deg, ".1f", "°"))
        if v.tilt_limited:
            tilt.append(" LIMITED", style="bold red")
        batt = R.NONE if v.battery_pct is None else f"{v.battery_pct} %"
        g.add_row("link", link, "heartbeat", R.age(v.heartbeat_age_s))
        g.add_row("mode", mode, "armed", armed)
        g.add_row("mocap age", R.age(v.mocap_age_s), "pos error", R.num(perr, ".1f", "cm"))
        g.add_row("thrust", thrust, "tilt", tilt)
        g.add_row(
            "battery",
            f"{batt} {R.num(v.battery_v, '.2f', 'V')}",
            "integral xi",
            R.num(v.xi, "+.4f", "m s"),
        )
        return g

    def _events(self, s: FlightSnapshot | None) -> Text:
        t = Text()
        if s is None:
            return t
        for te, kind, text in s.events[:40]:
            t.append(f"[{te:8.2f}] ", style="dim")
            t.append(f"{kind:8s}", style=R.EVENT_STYLE.get(kind, ""))
            t.append(f" {text}\n")
        return t

    def _status(self) -> Text:
        t = Text()
        if self.confirm_pending_until is not None:
            t.append(
                " ARM BOTH VEHICLES AND TAKE OFF? press y to confirm, n to cancel ",
                style="bold black on yellow",
            )
            return t
        if self.ended:
            t.append("[disconnected] ", style="bold red")
        t.append(self.status_text)
        return t

    # -- actions -----------------------------------------------------------------------------
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in _OPERATOR_ACTIONS:
            return self.role == "operator"
        if action in _REPLAY_ACTIONS:
            return self.role == "replay"
        if action == "abort":
            return self.role != "replay"
        return True

    def on_key(self, event: Any) -> None:
        """Feedback for the keys a read-only monitor does not have (their bindings are off)."""
        if self.role == "monitor" and event.key in _OPERATOR_KEYS:
            self.say(
                f"read-only monitor: {_OPERATOR_KEYS[event.key]} refused; only a (abort) is "
                "active (flightapp monitor --operator for the others)"
            )

    def _send(self, name: str) -> None:
        self.say(f"{name}: sent…")

        async def go() -> None:
            ack = await self.source.command(name)
            self.acks.append(ack)
            ok = bool(ack.get("accepted"))
            why = str(ack.get("why") or ack.get("error") or "")
            self.say(f"{name}: {'accepted' if ok else 'REFUSED: ' + why}")

        self.run_worker(go(), name=f"command-{name}", group="commands", exit_on_error=False)

    def action_confirm(self) -> None:
        s = self.snapshot
        if s is None or not s.awaiting_confirmation:
            self.confirm_pending_until = None
            self.say("nothing to confirm: the flight is not waiting for take-off confirmation")
            return
        self.confirm_pending_until = time.monotonic() + CONFIRM_WINDOW_S
        self._dirty = True

    def action_yes(self) -> None:
        pending = self.confirm_pending_until
        s = self.snapshot
        if pending is None or time.monotonic() > pending:
            self.confirm_pending_until = None
            self.say("press c first (two-step confirm: c, then y)")
            return
        self.confirm_pending_until = None
        if s is None or not s.awaiting_confirmation:
            self.say("nothing to confirm: the flight is not waiting for take-off confirmation")
            return
        self._send("confirm")

    def action_cancel(self) -> None:
        if self.confirm_pending_until is not None:
            self.confirm_pending_until = None
            self.say("take-off confirmation cancelled")

    def action_hold(self) -> None:
        self.confirm_pending_until = None
        s = self.snapshot
        self._send("resume" if s is not None and s.holding else "hold")

    def action_land(self) -> None:
        self.confirm_pending_until = None
        self._send("land")

    def action_abort(self) -> None:
        self.confirm_pending_until = None
        self._send("abort")

    async def action_interrupt(self) -> None:
        """Ctrl-C means what it means to the headless flight: abort (a replay: quit)."""
        if self.role == "replay":
            self.exit(0)
        else:
            self.action_abort()

    async def action_quit(self) -> None:
        s = self.snapshot
        if self.role == "operator" and not self.ended and s is not None and s.armed_any:
            self.say("cannot quit while a vehicle is armed: land first (l), or abort (a)")
            return
        self.exit(0)

    def action_pause(self) -> None:
        if isinstance(self.source, _ReplayLike):
            self.source.toggle_pause()
            self._dirty = True

    def action_faster(self) -> None:
        if isinstance(self.source, _ReplayLike):
            self.source.faster()
            self._dirty = True

    def action_slower(self) -> None:
        if isinstance(self.source, _ReplayLike):
            self.source.slower()
            self._dirty = True

    def action_seek_back(self) -> None:
        if isinstance(self.source, _ReplayLike):
            self.source.seek(-10.0)

    def action_seek_forward(self) -> None:
        if isinstance(self.source, _ReplayLike):
            self.source.seek(10.0)
