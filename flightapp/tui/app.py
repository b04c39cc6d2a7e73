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

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.widgets import Static

from flightapp.runtime.snapshot import FlightSnapshot, VehicleSnapshot
from flightapp.tui import render as R
from flightapp.tui.replay import ReplaySource as _ReplayLike
from flightapp.tui.source import SnapshotSource

CONFIRM_WINDOW_S = 10.0  # the second step of the arm must follow the first within this time
HISTORY = 120  # samples of the error sparklines (12 s at 10 Hz)
_OPERATOR_ACTIONS = frozenset({"confirm", "yes", "cancel", "hold", "land"})
_REPLAY_ACTIONS = frozenset({"pause", "faster", "slower", "seek_back", "seek_forward"})
_OPERATOR_KEYS = {"c": "confirm", "y": "confirm", "h": "hold", "l": "land"}
SKETCH_W, SKETCH_H = 36, 5  # the top view grid (odd: a centre row) and its scale line: 6 rows


MIN_SIZE = (100, 30)  # columns, rows: below this the dashboard says so instead of cutting fields
_FLYING = "flying"  # FlightState.FLYING's value: hold, resume and land mean something only then


class DashboardApp(App[int]):
    TITLE = "flightapp"
    CSS = """
    Screen { layout: vertical; }
    #main { height: 1fr; }
    #top { height: 4; }
    #info { width: 58; padding: 0 1; }
    #safety { width: 1fr; }
    #notice { height: 1; padding: 0 1; }
    #middle { height: auto; }
    #bar { width: 1fr; border: round $primary; padding: 0 1; height: auto; }
    #sketch { width: 38; border: round $primary; height: auto; }
    #vehicles { height: auto; }
    .vehicle { width: 1fr; border: round $secondary; padding: 0 1; height: auto; }
    #info, #notice, .vehicle, #status, #keys { text-wrap: nowrap; text-overflow: ellipsis; }
    #events { height: 1fr; min-height: 3; border: round $accent; padding: 0 1; }
    #status { height: 1; padding: 0 1; background: $boost; }
    #keys { height: 1; padding: 0 1; background: $panel; }
    #small { height: 1fr; padding: 1 2; display: none; }
    """
    # the footer (#keys) lists only the keys valid now (_keys); the bindings themselves stay on,
    # so that a key pressed out of turn is answered with why, not ignored
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "confirm", "confirm take-off", show=False),
        Binding("y", "yes", "yes", show=False),
        Binding("n,escape", "cancel", "cancel", show=False),
        Binding("h", "hold", "hold/resume", show=False),
        Binding("l", "land", "land", show=False),
        Binding("a", "abort", "ABORT", show=False),
        Binding("ctrl+c", "interrupt", "abort", show=False, priority=True),
        Binding("space", "pause", "pause", show=False),
        Binding("plus,equals_sign", "faster", "faster", show=False),
        Binding("minus", "slower", "slower", show=False),
        Binding("left", "seek_back", "-10 s", show=False),
        Binding("right", "seek_forward", "+10 s", show=False),
        Binding("q", "quit", "quit", show=False),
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
        self._view: R.View | None = None  # the top view's frame, kept while the bodies fit in it
        self._said_in: str | None = None  # the flight's state when status_text was said
        if title:
            self.title = title

    # -- layout ------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        with Vertical(id="main"):
            with Horizontal(id="top"):
                yield Static(id="info")
                yield Static(id="safety")
            yield Static(id="notice")
            with Horizontal(id="middle"):
                yield Static(id="bar")
                yield Static(id="sketch")
            with Horizontal(id="vehicles"):
                yield Static(id="veh0", classes="vehicle")
                yield Static(id="veh1", classes="vehicle")
            yield Static(id="events")
        yield Static(id="small")
        yield Static(id="status")
        yield Static(id="keys")

    def on_mount(self) -> None:
        self.query_one("#bar").border_title = "bar"
        self.query_one("#sketch").border_title = "top view"
        self.query_one("#events").border_title = "events (newest first)"
        self.run_worker(self._follow(), name="source", exit_on_error=False)
        self.set_interval(1.0 / 15.0, self._refresh)
        self._refresh()

    def on_resize(self, event: Any) -> None:
        self._dirty = True

    @property
    def too_small(self) -> bool:
        return self.size.width < MIN_SIZE[0] or self.size.height < MIN_SIZE[1]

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
        # the flight's state when it was said: an answer ("confirm: accepted") is not shown as
        # news once the flight has moved on (aborted, ended)
        self._said_in = None if self.snapshot is None else self.snapshot.state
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

    @property
    def lost(self) -> bool:
        """The socket closed without the flight's final state: what is shown is the last known."""
        s = self.snapshot
        return self.ended and self.role != "replay" and s is not None and not s.outcome

    def _render_panels(self) -> None:
        s = self.snapshot
        small = self.too_small
        self.query_one("#main").display = not small
        self.query_one("#small").display = small
        self.query_one("#status", Static).update(self._status())
        self.query_one("#keys", Static).update(self._keys_text())
        if small:
            self.query_one("#small", Static).update(self._small(s))
            return
        self.query_one("#info", Static).update(self._info(s))
        self.query_one("#safety", Static).update(self._banner(s))
        self.query_one("#notice", Static).update(self._notice(s))
        self.query_one("#bar", Static).update(self._bar(s))
        self.query_one("#sketch", Static).update(self._sketch(s))
        for i in (0, 1):
            w = self.query_one(f"#veh{i}", Static)
            if s is None:
                w.update(Text(f"vehicle {i + 1}: —"))
                continue
            w.border_title = f"{i + 1}: {s.vehicles[i].vehicle_id}"
            w.update(self._vehicle(s.vehicles[i], s.no_control))
        self.query_one("#events", Static).update(self._events(s))

    # -- panels ------------------------------------------------------------------------------
    def _banner(self, s: FlightSnapshot | None) -> RenderableType:
        if s is None:
            return R.safety_banner("—", "no snapshot yet")
        if s.outcome:
            return R.safety_banner(s.outcome, s.end_reason, style=R.OUTCOME_STYLE.get(s.outcome))
        if self.lost:
            return R.safety_banner(
                "LINK LOST",
                f"the flight closed the socket without its final state; last seen: "
                f"{s.safety_state} {s.safety_reason}".strip(),
                style=R.OUTCOME_STYLE["LINK LOST"],
            )
        return R.safety_banner(s.safety_state, s.safety_reason)

    def _info(self, s: FlightSnapshot | None) -> Text:
        t = Text(no_wrap=True, overflow="ellipsis")
        role = {"operator": "OPERATOR", "monitor": "read-only monitor", "replay": "REPLAY"}
        t.append(f"{role.get(self.role, self.role)}", style="bold reverse")
        if s is None:
            t.append("  waiting for the flight…")
            return t
        t.append(f"  {s.mission}", style="bold")
        if s.no_control and s.state:
            t.append(f"  state {s.state}", style="bold yellow")
        else:
            t.append(f"  phase {s.phase}", style="bold cyan")
        t.append(f"  T+{R.clock(s.t)}")
        if s.no_control:
            t.append(f"\nplan  {R.NONE}  ({s.no_control})", style="dim")
        else:
            t.append(f"\nplan  {R.clock(s.plan_t)}" + ("  (held)" if s.holding else ""))
        t.append(f"\nstep  {s.step or R.NONE}  →  next {s.next_step or R.NONE}")
        t.append(
            f"\nlatency p50 {R.num(s.latency_ms_p50, '.1f', 'ms')}  max "
            f"{R.num(s.latency_ms_max, '.1f', 'ms')}   mocap {R.num(s.mocap_rate_hz, '.0f', 'Hz')}"
        )
        return t

    def _notice(self, s: FlightSnapshot | None) -> Text:
        """One line for what the operator must know first: the end, a lost link, the prompt."""
        t = Text(no_wrap=True, overflow="ellipsis")
        if s is None:
            return t
        armed = [v.vehicle_id for v in s.vehicles if v.armed]
        arm_text = f"STILL ARMED: {', '.join(armed)}" if armed else "both vehicles disarmed"
        if s.outcome:
            style = R.OUTCOME_STYLE.get(s.outcome, "bold reverse")
            t.append(f" FLIGHT OVER: {s.outcome} ", style=style)
            t.append(f"  {arm_text}", style="bold red" if armed else "bold green")
            t.append("   q closes the dashboard", style="dim")
        elif self.lost:
            t.append(" CONNECTION TO THE FLIGHT LOST ", style="bold white on red")
            t.append(f"  last known: {arm_text}; values below are the last received", style="bold")
        elif s.awaiting_confirmation:
            t.append(
                "PREFLIGHT PASSED: waiting for take-off confirmation (c, then y)",
                style="bold yellow",
            )
        elif s.no_control and s.state != "connecting":
            t.append(f"{s.no_control}: {arm_text}", style="bold yellow")
        if isinstance(self.source, _ReplayLike):
            t.append(
                f"   replay {'PAUSED' if self.source.paused else 'playing'} x{self.source.speed:g}",
                style="bold magenta",
            )
        return t

    def _nolive(self, s: FlightSnapshot, value: str) -> str:
        """A control-loop field: its value, or why it has no live source."""
        return f"{R.NONE}  ({s.no_control})" if s.no_control and value.startswith(R.NONE) else value

    def _bar(self, s: FlightSnapshot | None) -> Group | Text:
        if s is None:
            return Text("—")
        g = Table.grid(padding=(0, 1))
        g.add_column(style="bold", no_wrap=True)
        g.add_column(no_wrap=True, overflow="ellipsis")
        g.add_row(
            "position",
            f"{R.vec(s.bar_position)} m  yaw {R.num(s.bar_yaw_deg, '+.1f', '°')}"
            f"  pitch {R.num(s.bar_pitch_deg, '+.2f', '°')}",
        )
        g.add_row(
            "setpoint",
            self._nolive(
                s,
                f"{R.vec(s.reference_position)} m  yaw {R.num(s.reference_yaw_deg, '+.1f', '°')}"
                if s.reference_position is not None
                else R.NONE,
            ),
        )
        # the sparklines end at the panel's right edge with the newest sample
        spark_w = max(8, self.query_one("#bar").content_size.width - 22)
        pos = [h[1] for h in self._history]
        yaw = [h[2] for h in self._history]
        for label, vals, spec, unit in (
            ("|e_p|", pos, "6.2f", "cm"),
            ("|e_yaw|", yaw, "6.2f", "°"),
        ):
            last = None if not vals else vals[-1]
            if s.no_control and (last is None or not math.isfinite(last)):
                g.add_row(label, Text(f"{R.NONE}  ({s.no_control})", style="dim"))
                continue
            g.add_row(
                label,
                Text(f"{R.num(last, spec, unit):>9} ")
                + Text(R.sparkline(vals, spark_w), style="cyan"),
            )
        lo, hi = s.tension_limits_n
        for i in (0, 1):
            label = f"T{i + 1} {s.vehicles[i].vehicle_id}"
            if s.tensions_n is None and s.no_control:
                g.add_row(label, Text(f"{R.NONE}  ({s.no_control})", style="dim"))
                continue
            g.add_row(label, R.gauge(None if s.tensions_n is None else s.tensions_n[i], lo, hi))
        g.add_row(
            "bar mass",
            f"estimated {R.num(s.bar_mass_estimate_kg, '.3f', 'kg')}  "
            f"configured {R.num(s.bar_mass_config_kg, '.3f', 'kg')}",
        )
        return Group(g)

    def _sketch(self, s: FlightSnapshot | None) -> Text:
        if s is None:
            return Text("no pose yet")
        pts = [
            (p[0], p[1])
            for p in (s.bar_position, s.reference_position, *(v.position for v in s.vehicles))
            if p is not None
        ]
        if pts:
            self._view = R.fit_view(pts, SKETCH_W, SKETCH_H, self._view)
        return R.sketch(s, width=SKETCH_W, height=SKETCH_H, view=self._view)

    def _vehicle(self, v: VehicleSnapshot, no_control: str) -> Text:
        """Six lines that fit a 46-column panel (a 100-column terminal): nothing cut."""
        t = Text(no_wrap=True, overflow="ellipsis")
        t.append("link ", style="bold")
        t.append(f"{v.backend or R.NONE} {v.flavour}".strip())
        if v.connected:
            t.append("  heartbeat ", style="bold")
            t.append(R.age(v.heartbeat_age_s))
        else:
            t.append(f"  NO LINK {R.age(v.heartbeat_age_s)}", style="bold red")
        t.append("\n")
        t.append_text(R.link_line(v.link, v.backend))
        t.append("\nmode ", style="bold")
        t.append(f"{v.mode or R.NONE}{' (attitude)' if v.in_attitude_mode else ''}  ")
        t.append("ARMED" if v.armed else "disarmed", style="bold red" if v.armed else "")
        perr = None if v.position_error_m is None else 100.0 * v.position_error_m
        t.append("\nmocap ", style="bold")
        t.append(R.age(v.mocap_age_s))
        t.append("  pos error ", style="bold")
        t.append(R.num(perr, ".1f", "cm"))
        t.append("  tilt ", style="bold")
        t.append(R.num(v.tilt_deg, ".1f", "°"))
        if v.tilt_limited:
            t.append(" LIMITED", style="bold red")
        t.append("\nthrust ", style="bold")
        if no_control and v.thrust is None:
            t.append(f"{R.NONE}  ({no_control})", style="dim")
        else:
            t.append(f"{R.num(v.thrust, '.3f')} ({R.num(v.thrust_n, '.1f', 'N')})")
            if v.thrust_saturated:
                t.append(" SAT", style="bold red")
            t.append("  xi ", style="bold")
            t.append(R.num(v.xi, "+.4f", "m s"))
        batt = R.NONE if v.battery_pct is None else f"{v.battery_pct} %"
        t.append("\nbattery ", style="bold")
        t.append(f"{batt} {R.num(v.battery_v, '.2f', 'V')}")
        return t

    def _events(self, s: FlightSnapshot | None) -> Text:
        t = Text()  # a long event (an abort's reason) wraps: read whole, never cut
        if s is None:
            return t
        for te, kind, text in s.events[:40]:
            t.append(f"[{te:7.2f}] ", style="dim")
            t.append(f"{kind:7s}", style=R.EVENT_STYLE.get(kind, ""))
            t.append(f" {text}\n")
        return t

    def _small(self, s: FlightSnapshot | None) -> Text:
        """Below the minimum size: say so, and keep only what must never be missed."""
        w, h = self.size.width, self.size.height
        t = Text()
        t.append(
            f"terminal {w}x{h} is smaller than the dashboard's minimum {MIN_SIZE[0]}x{MIN_SIZE[1]}:"
            " enlarge it to see every field\n\n",
            style="bold yellow",
        )
        if s is None:
            return t
        state = s.outcome or ("LINK LOST" if self.lost else s.safety_state)
        reason = s.end_reason if s.outcome else s.safety_reason
        t.append(f"{state}", style=R.OUTCOME_STYLE.get(state) or R.STATE_STYLE.get(state, "bold"))
        t.append(f"  {reason}\n")
        t.append(f"{s.mission}  {s.state or s.phase}  T+{R.clock(s.t)}\n")
        for v in s.vehicles:
            t.append(f"{v.vehicle_id}: {v.mode or R.NONE} {'ARMED' if v.armed else 'disarmed'}\n")
        for te, kind, text in s.events[:3]:
            t.append(f"[{te:7.2f}] {kind} {text}\n")
        return t

    def _status(self) -> Text:
        t = Text(no_wrap=True, overflow="ellipsis")
        if self.confirm_pending_until is not None:
            t.append(
                " ARM BOTH VEHICLES AND TAKE OFF? press y to confirm, n to cancel ",
                style="bold black on yellow",
            )
            return t
        if self.ended:
            t.append("[disconnected] ", style="bold red")
        s = self.snapshot
        if s is not None and self._said_in is not None and s.state != self._said_in:
            t.append(f"{self.status_text}  (while {self._said_in}; now {s.state})", style="dim")
        else:
            t.append(self.status_text)
        return t

    def _keys(self) -> list[tuple[str, str]]:
        """The keys valid now, in this role and this state of the flight (the footer)."""
        s = self.snapshot
        if self.role == "replay":
            return [("space", "pause"), ("+/-", "speed"), ("←/→", "10 s"), ("q", "quit")]
        over = self.ended or (s is not None and bool(s.outcome))
        keys: list[tuple[str, str]] = []
        if self.confirm_pending_until is not None:
            return [("y", "ARM AND TAKE OFF"), ("n", "cancel"), ("a", "ABORT")]
        if self.role == "operator" and s is not None and not over:
            if s.awaiting_confirmation:
                keys.append(("c", "confirm take-off"))
            if s.state == _FLYING:
                keys.append(("h", "resume" if s.holding else "hold"))
                if s.safety_state != "LANDING":
                    keys.append(("l", "land"))
        if not over:
            keys.append(("a", "ABORT"))
        if self._quit_refusal() is None:
            keys.append(("q", "quit"))
        return keys

    def _keys_text(self) -> Text:
        t = Text(no_wrap=True, overflow="ellipsis")
        for key, label in self._keys():
            t.append(f" {key} ", style="bold reverse")
            t.append(f" {label}  ")
        return t

    def _quit_refusal(self) -> str | None:
        s = self.snapshot
        if self.role == "operator" and not self.ended and s is not None and s.armed_any:
            return "cannot quit while a vehicle is armed: land first (l), or abort (a)"
        return None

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

    def _not_flying(self, what: str) -> bool:
        """True (and says so) when `what` means nothing now: only while the plan is flown."""
        s = self.snapshot
        if s is not None and s.state and s.state != _FLYING:
            self.say(f"{what}: only while flying (the flight is {s.state})")
            return True
        return False

    def action_hold(self) -> None:
        self.confirm_pending_until = None
        s = self.snapshot
        name = "resume" if s is not None and s.holding else "hold"
        if not self._not_flying(name):
            self._send(name)

    def action_land(self) -> None:
        self.confirm_pending_until = None
        if not self._not_flying("land"):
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
        why = self._quit_refusal()
        if why is not None:
            self.say(why)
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
