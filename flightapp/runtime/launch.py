"""Assembling a flight: clock, the SITL world (with --sim), links, mocap receiver, log, signals.

The CLI calls `fly()`; the SITL tests call it too, with free ports and a faster clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import sys
from collections.abc import AsyncIterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from flightapp.clock import Clock, WallClock
from flightapp.config.errors import ConfigIssue
from flightapp.config.loader import Mission
from flightapp.flight.profile import Phase, ProfileTiming
from flightapp.links.base import Backend, LinkSettings, VehicleLink
from flightapp.log.flightlog import FlightLogWriter, TlogWriter
from flightapp.mavlink.modes import Flavour
from flightapp.mavlink.udp import free_udp_port, held_udp_socket
from flightapp.mavlink.url import UdpUrl, parse_udp_url
from flightapp.mocap.adapters import MocapSource
from flightapp.runtime.app import FlightRuntime, RuntimeOptions, default_log_path
from flightapp.runtime.events import BusyPollSummary, FlightSummary
from flightapp.runtime.operator import Command, CommandInbox, OperatorCommand
from flightapp.runtime.polling import PollingSelector
from flightapp.runtime.probe import NULL_PROBE, Probe

log = logging.getLogger(__name__)


# How long the control loop may wait for the GIL while another thread of the flight holds it (the
# log writer's batches, MAVSDK's callback thread, the Foxglove server's callbacks): CPython lets the
# holder run for the whole switch interval before it must hand over, 5 ms by default, a whole
# control period at 250 Hz. Measured (docs/benchmarks.md, 2026-12-18): p99 0.82x with 0.5 ms.
FLIGHT_SWITCH_INTERVAL_S = 0.5e-3

SETTLE_S = 30.0  # SITL: how long the world may take to come to rest after the app's end [s]
SIM_GCS_PORT = 14550  # SITL without --auto-ports: the world's autopilots send their GCS stream here


class LaunchError(Exception):
    """The flight cannot start as configured (says why); nothing was armed."""


@dataclass(frozen=True, slots=True)
class LaunchOptions:
    sim: bool = True
    speed: float | None = None  # SITL clock speed (None: the mission's sim.speed, default 1)
    auto_ports: bool = False  # SITL: OS-chosen free ports instead of the PX4 SITL layout
    log_dir: Path = Path("runs")
    runtime: RuntimeOptions = field(default_factory=RuntimeOptions)
    timing: ProfileTiming | None = None
    install_signal_handlers: bool = True
    backends: tuple[str, str] | None = None  # override each vehicle's link backend
    control_socket: bool = True  # serve the local control socket (flightapp abort / monitor)
    rt_priority: int | None = None  # SCHED_FIFO priority for the flight (runtime/realtime.py)
    busy_poll_s: float | None = None  # poll this long before each frame is due (runtime/polling.py)
    # the interpreter's GIL switch interval during a real-time flight (None: leave it as it is)
    switch_interval_s: float | None = None
    probe: Probe = NULL_PROBE  # the runtime's stage hooks (runtime/probe.py; the benchmarks')


def signing_key(mission: Mission, i: int) -> bytes | None:
    """Vehicle i's MAVLink 2 signing key from its key file or environment variable (None: unsigned).
    Errors name the file or variable and the problem, never the key."""
    v = mission.config.vehicles[i]
    where = f"vehicles[{i}].link"
    if v.link.signing_key_file is not None:
        path = Path(v.link.signing_key_file)
        if not path.is_absolute():
            path = mission.path.parent / path
        source = f"{where}.signing_key_file {str(path)!r}"
        try:
            text = path.read_text().strip()
        except OSError as exc:
            raise LaunchError(f"{source}: {exc.strerror or exc}") from None
    elif v.link.signing_key_env is not None:
        source = f"{where}.signing_key_env ${v.link.signing_key_env}"
        text = os.environ.get(v.link.signing_key_env, "").strip()
        if not text:
            raise LaunchError(f"{source}: not set")
    else:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise LaunchError(f"{source}: not hex digits (64 expected)") from None
    if len(key) != 32:
        raise LaunchError(f"{source}: {len(key)} bytes, a MAVLink 2 signing key has 32")
    return key


def link_settings(
    mission: Mission,
    urls: tuple[str, str] | None,
    backends: tuple[str, str] | None,
    keys: tuple[bytes | None, bytes | None] | None = None,
) -> tuple[LinkSettings, LinkSettings]:
    out = []
    for i, v in enumerate(mission.config.vehicles):
        backend = backends[i] if backends is not None else v.link.backend
        key = keys[i] if keys is not None else signing_key(mission, i)
        if key is not None and backend == Backend.MAVSDK.value:
            raise LaunchError(
                f"{v.id}: signed link on the mavsdk backend: MAVSDK cannot sign, and flightapp "
                "does not fly a signed vehicle unsigned (use the pymavlink backend)"
            )
        out.append(
            LinkSettings(
                vehicle_id=v.id,
                backend=Backend(backend),
                flavour=Flavour(v.link.flavour),
                url=urls[i] if urls is not None else v.link.url,
                target_system=v.link.system_id,
                target_component=v.link.component_id,
                signing_key=key,
                # the link's own "connected" by the mission's limit, as the preflight and the
                # supervisor judge it (a fixed 1.5 s called a link down that safety.link_lost_s
                # allowed)
                heartbeat_timeout=mission.config.safety.link_lost_s,
            )
        )
    return out[0], out[1]


# ------------------------------------------------------------- refused before anything connects


def launch_issues(
    mission: Mission, *, sim: bool, auto_ports: bool, probe: bool = True, certify: bool = True
) -> list[ConfigIssue]:
    """What refuses `fly` beyond the document's own checks, found before any link, socket of the
    flight or SITL world opens (docs/config.md, "Refused before anything connects"): the SITL
    world's ports against the mission's, the listen ports bound by another process and udpout
    hosts that do not resolve (`probe`: these look at this machine), and the stability
    certificate (`certify`; `flightapp sim` flies no controller). Each issue names the file, the field and the reason."""
    from flightapp.config.certificate import certificate_issues

    file = os.path.normpath(str(mission.config_path or mission.path))
    issues: list[ConfigIssue] = []
    listens: list[tuple[int, UdpUrl]] = []  # (vehicle index, where its link binds)
    for i, v in enumerate(mission.config.vehicles):
        at = f"vehicles[{i}].link.url"
        try:
            url = parse_udp_url(v.link.url)
        except ValueError:
            # tcp / serial: no UDP port to check; with --sim the SITL serves each of them
            # (flightapp.sim.autopilot.serving; docs/links.md)
            continue
        if sim and not auto_ports:  # the link listens on loopback at the URL's port
            listens.append((i, UdpUrl("in", "127.0.0.1", url.port)))
        elif not sim:
            if url.mode == "in":
                listens.append((i, url))
            elif probe and (why := _resolve_reason(url.host)):
                issues.append(ConfigIssue(file, at, why))
    if sim and not auto_ports:
        issues += _sim_port_clashes(mission, file, listens)
    if probe and not issues:
        for i, url in listens:
            if why := _bind_reason(url):
                issues.append(ConfigIssue(file, f"vehicles[{i}].link.url", why))
    return issues + (certificate_issues(mission) if certify else [])


def _sim_port_clashes(
    mission: Mission, file: str, listens: list[tuple[int, UdpUrl]]
) -> list[ConfigIssue]:
    """--sim without --auto-ports: the world sends each autopilot's API stream to the mission's
    port, every autopilot's GCS stream to SIM_GCS_PORT, and the SITL mocap to its receiver."""
    from flightapp.mocap.adapters import SITL_PORT

    mcfg = mission.config.mocap
    taken = {SIM_GCS_PORT: "the SITL world's ground-station port (both autopilots send there)"}
    if mcfg.system == "sim":
        mport = mcfg.port if "port" in mcfg.model_fields_set else SITL_PORT
        taken[mport] = "the SITL mocap receiver's port (mocap.port)"
    out = []
    for i, url in listens:
        if url.port in taken:
            why = taken[url.port]
        elif i == 1 and (0, url) in listens:
            why = "vehicles[0]'s port: with --sim both links listen on 127.0.0.1"
        else:
            continue
        out.append(
            ConfigIssue(
                file,
                f"vehicles[{i}].link.url",
                f"--sim: udp port {url.port} is {why}; choose another port or add --auto-ports",
            )
        )
    return out


def _bind_reason(url: UdpUrl) -> str | None:
    """Why the link could not bind `url` now (None: it can): a test bind, at once released. What
    it checks is a fact of this machine, not of any process: whether the kernel lets a UDP socket
    take HOST:PORT (another socket holding it, with or without SO_REUSEADDR, refuses it)."""
    import errno

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setblocking(False)
        try:
            s.bind((url.host, url.port))
        except socket.gaierror as exc:
            return f"cannot resolve {url.host!r} to bind it ({exc.strerror})"
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return (
                    f"udp {url.host}:{url.port} is already bound on this machine (a test bind at "
                    f"load failed with EADDRINUSE; `ss -uapn 'sport = :{url.port}'` shows who holds it)"
                )
            if exc.errno == errno.EADDRNOTAVAIL:
                return f"{url.host} is not an address of this machine (a test bind failed: EADDRNOTAVAIL)"
            return f"cannot bind udp {url.host}:{url.port} ({exc.strerror or exc})"
    return None


def _resolve_reason(host: str) -> str | None:
    """Why a udpout host cannot be sent to (None: it resolves to an IPv4 address)."""
    try:
        socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        return f"host {host!r} does not resolve to an IPv4 address ({exc.strerror})"
    return None


def make_link(settings: LinkSettings, clock: Clock, tlog: TlogWriter | None) -> VehicleLink:
    if settings.backend is Backend.MAVSDK:
        from flightapp.links.mavsdk_link import MavsdkLink

        return MavsdkLink(settings, clock, tlog)
    from flightapp.links.pymavlink_link import PymavlinkLink

    return PymavlinkLink(settings, clock, tlog)


async def fly(
    mission: Mission,
    opts: LaunchOptions,
    inbox: CommandInbox | None = None,
    poller: PollingSelector | None = None,
) -> FlightSummary:
    """The flight; `poller`: the running loop's busy-polling selector, told when each next mocap
    frame is due (run_flight makes both)."""
    simc = mission.config.sim
    speed = opts.speed if opts.speed is not None else simc.speed
    backends = opts.backends or tuple(v.link.backend for v in mission.config.vehicles)
    if opts.sim and speed != 1.0 and "mavsdk" in backends:
        raise LaunchError(
            f"sim speed {speed:g}: the mavsdk backend runs MAVSDK's own wall-clock timers and needs "
            "real time (speed 1); use the pymavlink backend for faster-than-real-time SITL"
        )
    if not opts.sim and speed != 1.0:
        raise LaunchError("a clock speed other than 1 is only for --sim")
    clock: Clock
    if opts.sim and speed != 1.0:
        from flightapp.sim.lockstep import LockstepEventLoop, LoopClock

        if not isinstance(asyncio.get_running_loop(), LockstepEventLoop):
            raise LaunchError(
                "faster-than-real-time SITL runs on a lockstep loop: use run_flight()"
            )
        clock = LoopClock(speed)
    else:
        clock = WallClock()
    # every check that can refuse the launch runs before anything is opened or bound
    keys = (signing_key(mission, 0), signing_key(mission, 1))
    link_settings(mission, None, opts.backends, keys)
    inbox = inbox or CommandInbox()
    log_path = default_log_path(mission, opts.log_dir)
    served = None
    gcs_sink: socket.socket | None = None
    if opts.sim:  # each vehicle's link in its mission's transport: UDP, TCP or a pty serial line
        from flightapp.sim.autopilot.serving import serve_sim_links
        from flightapp.sim.world import mission_api_ports

        api_ports = (
            (free_udp_port(), free_udp_port()) if opts.auto_ports else mission_api_ports(mission)
        )
        try:
            served = serve_sim_links(mission, api_ports, log_path.with_suffix(""), opts.auto_ports)
        except ValueError as exc:
            raise LaunchError(str(exc)) from None
    from flightapp.mocap.adapters import MocapConfigError, make_mocap_source, mocap_labels

    system, adapter = mocap_labels(mission)
    flight_log = FlightLogWriter(
        log_path,
        metadata={
            "mission": mission.name,
            "sim": str(opts.sim),
            "mocap_system": system,
            "mocap_adapter": adapter,
        },
    )
    tlogs = tuple(TlogWriter(log_path.with_suffix(f".{vid}.tlog")) for vid in mission.vehicle_ids)
    sim_mocap = None
    try:
        if opts.sim:  # the world streams through the emulator of the configured system
            from flightapp.sim.mocap_servers.mission import open_sim_mocap_source

            sim_mocap, source, mocap_port = await open_sim_mocap_source(
                mission, clock, auto_ports=opts.auto_ports
            )
        else:
            source = make_mocap_source(mission, clock)
            mocap_port = await source.open()
    except (MocapConfigError, OSError, ValueError) as exc:
        flight_log.close()
        for tl in tlogs:
            tl.close()
        raise LaunchError(f"mocap: {exc}") from exc
    receiver = source.receiver
    for line in source.describe:
        log.info(line)
    if poller is not None:
        period = 1.0 / mission.config.mocap.rate_hz
        receiver.frame_hint = lambda t: poller.expect(t + period)
        log.info(
            "busy-poll: from %.2f ms before each frame is due (mocap.rate_hz %g)",
            poller.lead_s * 1e3, mission.config.mocap.rate_hz,
        )  # fmt: skip
    world = None
    urls = None
    if served is not None:
        from flightapp.sim.world import SimWorld

        if opts.auto_ports:  # held for the flight: the autopilots send to it, nothing reads it
            gcs_sink = held_udp_socket()
            gcs_port = int(gcs_sink.getsockname()[1])
        else:
            gcs_port = SIM_GCS_PORT
        world = SimWorld(
            mission,
            clock,
            api_ports=api_ports,
            gcs_port=gcs_port,
            mocap_target=("127.0.0.1", mocap_port),
            signing_keys=keys,
            mocap_sink=sim_mocap.sink if sim_mocap is not None else None,
            api_links=(served[0].config, served[1].config),
        )
        if sim_mocap is not None:
            log.info("sim mocap: %s", sim_mocap.describe)
        urls = (served[0].app_url, served[1].app_url)
    settings = link_settings(mission, urls, opts.backends, keys)
    links = (make_link(settings[0], clock, tlogs[0]), make_link(settings[1], clock, tlogs[1]))
    rt_opts = opts.runtime
    if opts.control_socket and rt_opts.control_socket is None:
        from flightapp.runtime.ipc import default_socket_path

        rt_opts = replace(rt_opts, control_socket=default_socket_path(mission.name))
    if opts.sim and speed != 1.0:  # lockstep: repeatable only without the log's thread (app.py)
        rt_opts = replace(rt_opts, log_in_thread=False)
    runtime = FlightRuntime(
        mission, clock, links, receiver, flight_log, rt_opts, inbox, opts.timing, opts.probe
    )
    loop = asyncio.get_running_loop()
    if opts.install_signal_handlers:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(
                sig, inbox.submit, OperatorCommand(Command.ABORT, f"signal {sig.name}")
            )
    try:
        if world is None:
            summary = await runtime.run()
        else:
            summary = await _fly_with_world(runtime, world)
        if poller is not None:
            summary = replace(summary, busy_poll=_busy_poll_summary(poller, summary.duration_s))
        return summary
    finally:
        if opts.install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
        await source.close()
        for lk in links:
            await lk.close()
        for tl in tlogs:
            tl.close()
        flight_log.close()
        if gcs_sink is not None:
            gcs_sink.close()


def _busy_poll_summary(poller: PollingSelector, duration_s: float) -> BusyPollSummary:
    share = poller.polled_s / duration_s if duration_s > 0 else 0.0
    log.info(
        "busy-poll: %d polls, %.2f s polled (%.0f %% of a core over the flight)",
        poller.polls, poller.polled_s, 100 * share,
    )  # fmt: skip
    return BusyPollSummary(poller.lead_s, poller.polls, poller.polled_s, share)


async def _fly_with_world(runtime: FlightRuntime, world: object) -> FlightSummary:
    from flightapp.sim.world import SimWorld

    assert isinstance(world, SimWorld)
    world_task = asyncio.create_task(world.run(), name="sim-world")
    try:
        await world.ready.wait()
        plan_watch = asyncio.create_task(
            _schedule_disturbances(runtime, world), name="sim-disturbances"
        )
        try:
            summary = await runtime.run()
        finally:
            plan_watch.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await plan_watch
        # The app may have ended without knowing the world's state (a lost link); in SITL we can
        # look: let the autopilots' own landing finish, then report the truth with the summary.
        t_end = runtime.clock.now() + SETTLE_S
        while not world.outcome().safe and runtime.clock.now() < t_end:
            await runtime.clock.sleep(0.1)
        return replace(summary, sim=world.outcome(runtime.t0))
    finally:
        world_task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await world_task


async def _schedule_disturbances(runtime: FlightRuntime, world: object) -> None:
    """The mission's SITL pushes are on the plan's clock: schedule them once the plan starts."""
    from flightapp.sim.world import SimWorld

    assert isinstance(world, SimWorld)
    while runtime.profile.phase is not Phase.PLAN:
        await runtime.clock.sleep(0.05)
    t_plan = next(t for t, ph, _ in runtime.profile.transitions if ph is Phase.PLAN)
    world.schedule_plan_disturbances(t_plan)


def run_flight(
    mission: Mission, opts: LaunchOptions, inbox: CommandInbox | None = None
) -> FlightSummary:
    """Run a flight to its end on the right event loop: lockstep virtual time for SITL faster than
    real time (deterministic, immune to host load), the ordinary loop otherwise."""
    simc = mission.config.sim
    speed = opts.speed if opts.speed is not None else simc.speed
    if opts.sim and speed != 1.0:
        if opts.rt_priority is not None:
            raise LaunchError(
                f"--rt-priority is for flights at real time; the SITL at speed {speed:g} runs on "
                "virtual time (a real-time task that never sleeps would hold a core)"
            )
        if opts.busy_poll_s is not None:
            raise LaunchError(
                f"--busy-poll is for flights at real time; the SITL at speed {speed:g} runs on "
                "virtual time (no wall-clock moment to poll towards)"
            )
        from flightapp.sim.lockstep import LockstepEventLoop

        with asyncio.Runner(loop_factory=lambda: LockstepEventLoop(speed)) as runner:
            return runner.run(fly(mission, opts, inbox))
    poller = None
    if opts.busy_poll_s is not None:
        try:
            poller = PollingSelector(opts.busy_poll_s)
        except ValueError as exc:
            raise LaunchError(f"--busy-poll: {exc}") from None
    if opts.rt_priority is None:
        return _run_loop(mission, opts, inbox, poller)
    return _run_realtime(mission, opts, inbox, opts.rt_priority, poller)


def _run_loop(
    mission: Mission,
    opts: LaunchOptions,
    inbox: CommandInbox | None,
    poller: PollingSelector | None,
) -> FlightSummary:
    """The flight on asyncio's ordinary loop, or on one whose selector busy-polls around each
    expected mocap frame (`poller`, a runtime.polling.PollingSelector); with the GIL's switch
    interval at `opts.switch_interval_s` (FLIGHT_SWITCH_INTERVAL_S from the CLI) and put back after."""
    before = sys.getswitchinterval()
    if opts.switch_interval_s is not None:
        sys.setswitchinterval(opts.switch_interval_s)
    try:
        if poller is None:
            return asyncio.run(fly(mission, opts, inbox))
        with asyncio.Runner(loop_factory=lambda: asyncio.SelectorEventLoop(poller)) as runner:
            return runner.run(fly(mission, opts, inbox, poller))
    finally:
        sys.setswitchinterval(before)


def _run_realtime(
    mission: Mission,
    opts: LaunchOptions,
    inbox: CommandInbox | None,
    priority: int,
    poller: PollingSelector | None = None,
) -> FlightSummary:
    """The flight under SCHED_FIFO `priority`, entered before the flight starts any thread (they
    inherit it) and left afterwards."""
    from flightapp.runtime.realtime import RealtimeError, rt_throttling, sched_fifo

    try:
        with sched_fifo(priority):  # RealtimeError comes only from entering it
            thr = rt_throttling()
            if thr is not None and thr.runtime_us < 0:
                log.warning(
                    "real-time throttling is off (sched_rt_runtime_us = -1): a runaway SCHED_FIFO "
                    "task could hold a core"
                )
            log.info(
                "real time: SCHED_FIFO priority %d%s",
                priority,
                ""
                if thr is None
                else f" (throttled to {thr.runtime_us} us per {thr.period_us} us)",
            )
            return _run_loop(mission, opts, inbox, poller)
    except RealtimeError as exc:
        raise LaunchError(str(exc)) from None


@contextlib.asynccontextmanager
async def sim_mocap_world(mission: Mission, clock: Clock) -> AsyncIterator[MocapSource]:
    """For `flightapp mocap MISSION --sim`: the SITL world as `flightapp fly --sim` starts it
    (physics, mock autopilots, the configured system's emulator; OS-chosen ports), and the
    configured system's adapter on it, opened; the world stops when the block ends."""
    from flightapp.sim.mocap_servers.mission import open_sim_mocap_source
    from flightapp.sim.world import SimWorld

    sim_mocap, source, port = await open_sim_mocap_source(mission, clock, auto_ports=True)
    world = SimWorld(
        mission,
        clock,
        api_ports=(free_udp_port(), free_udp_port()),
        gcs_port=free_udp_port(),
        mocap_target=("127.0.0.1", port),
        mocap_sink=sim_mocap.sink,
    )
    source.describe.append(f"sim: the SITL world streams through the {sim_mocap.describe}")
    world_task = asyncio.create_task(world.run(), name="sim-world")
    try:
        await world.ready.wait()
        yield source
    finally:
        world_task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await world_task
