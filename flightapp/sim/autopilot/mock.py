"""MockAutopilot: one MAVLink 2 endpoint over UDP that behaves like a PX4 or ArduPilot copter.

It wires three parts and runs them, one asyncio task each (started and cancelled together in a
TaskGroup):
- the Endpoint (endpoint.py): rx (decode datagrams from the bounded receive queue and handle them)
  and, per link, telemetry (HEARTBEAT and the message streams at their intervals);
- the Vehicle (vehicle.py): control, its step on the injected clock (timeouts, failsafes, the
  land/hold/take-off controllers, battery), writing ActuatorCommand to the VehiclePort;
- the Flavour (px4.py / ardupilot.py): everything that differs between the two autopilots.
All timing runs on the injected Clock. Physics stepping is not done here.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from types import TracebackType
from typing import Literal

from flightapp.clock import Clock
from flightapp.sim.autopilot.ardupilot import ArduPilotFlavour
from flightapp.sim.autopilot.config import AutopilotConfig, Counters
from flightapp.sim.autopilot.endpoint import Endpoint
from flightapp.sim.autopilot.faults import (
    DropLink,
    Fault,
    LoseFrames,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
    VanishLink,
)
from flightapp.sim.autopilot.flavour import Flavour, Mode
from flightapp.sim.autopilot.params import ParamStore
from flightapp.sim.autopilot.px4 import Px4Flavour
from flightapp.sim.autopilot.setpoints import AttitudeTarget, PositionTarget, VisionEstimate
from flightapp.sim.autopilot.stream_transport import PtySerialLink
from flightapp.sim.autopilot.vehicle import Vehicle
from flightapp.sim.interfaces import ActuatorCommand, VehiclePort
from flightapp.sim.truth import LineTruth, SenderGaps

log = logging.getLogger(__name__)

FLAVOURS: dict[str, Callable[[], Flavour]] = {"px4": Px4Flavour, "ardupilot": ArduPilotFlavour}


class MockAutopilot:
    """`async with MockAutopilot(config, port, clock) as ap:` runs it in the background;
    or `await ap.run()` inside your own TaskGroup (cancel to stop)."""

    def __init__(self, config: AutopilotConfig, port: VehiclePort, clock: Clock) -> None:
        make = FLAVOURS.get(config.flavour)
        if make is None:
            raise ValueError(f"autopilot flavour {config.flavour!r}: not one of {sorted(FLAVOURS)}")
        self.config = config
        self.port = port
        self.clock = clock
        self.flavour = make()
        links = (
            config.links if config.links is not None else self.flavour.sitl_links(config.instance)
        )
        self._link_configs = list(links)
        self.sysid = config.sysid
        self.params = ParamStore(self.flavour.params(self.sysid), config.params)
        self.vehicle = Vehicle(config, self.flavour, self.params, port, clock, self._statustext)
        self.endpoint = Endpoint(config, self._link_configs, self.vehicle, clock, self.reboot)
        self.counters: Counters = self.endpoint.counters
        self._runner: asyncio.Task[None] | None = None
        self._started = asyncio.Event()

    def _statustext(self, severity: int, text: str) -> None:
        self.endpoint.statustext(severity, text)

    # ------------------------------------------------------------------ the vehicle's state
    @property
    def now(self) -> float:
        return self.clock.now()

    @property
    def armed(self) -> bool:
        return self.vehicle.armed

    @property
    def mode(self) -> Mode:
        return self.vehicle.mode

    @property
    def mode_entered_at(self) -> float:
        return self.vehicle.mode_entered_at

    @property
    def in_failsafe(self) -> bool:
        return self.vehicle.in_failsafe

    @property
    def estimate(self) -> VisionEstimate | None:
        return self.vehicle.estimate

    @property
    def attitude_target(self) -> AttitudeTarget | None:
        return self.vehicle.attitude_target

    @property
    def position_target(self) -> PositionTarget | None:
        return self.vehicle.position_target

    @property
    def setpoint_times(self) -> list[float]:
        return self.vehicle.setpoint_times

    @property
    def last_setpoint_kind(self) -> Literal["attitude", "pv"] | None:
        return self.vehicle.last_setpoint_kind

    @property
    def last_cmd(self) -> ActuatorCommand:
        return self.vehicle.last_cmd

    @property
    def battery_consumed_mah(self) -> float:
        return self.vehicle.battery_consumed_mah

    @battery_consumed_mah.setter
    def battery_consumed_mah(self, value: float) -> None:
        self.vehicle.battery_consumed_mah = value  # tests drain the battery

    @property
    def reboot_count(self) -> int:
        return self.vehicle.reboot_count

    def control_step(self) -> None:
        self.vehicle.control_step()

    def handle_datagram(self, link: str, data: bytes, addr: tuple[str, int]) -> None:
        """Decode one datagram and handle its messages. Never raises."""
        self.endpoint.handle_datagram(link, data, addr)

    def uplink_gaps(self) -> tuple[SenderGaps, ...]:
        """Per link and sender: frames received and the gaps in the sender's sequence."""
        return self.endpoint.uplink_gaps()

    def line_truth(self, name: str = "api") -> LineTruth:
        """What the link itself lost each way (and an emulated line's overflow, its radio's
        reports); zeros once the links are closed."""
        ls = self.endpoint.links.get(name)
        if ls is None:
            return LineTruth()
        link = ls.link
        if isinstance(link, PtySerialLink):
            return LineTruth(
                link.lost_up, link.lost_down, link.tx_dropped_rate, link.radio_status_sent
            )
        return LineTruth(link.lost_up, link.lost_down)

    def link_port(self, name: str) -> int:
        """Local UDP port a link is bound to (after start)."""
        return self.endpoint.links[name].link.local_port

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> MockAutopilot:
        self._runner = asyncio.create_task(self.run(), name=f"autopilot-{self.sysid}")
        started = asyncio.create_task(self._started.wait())
        done, _ = await asyncio.wait({self._runner, started}, return_when=asyncio.FIRST_COMPLETED)
        if self._runner in done:
            started.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await started
            self._runner.result()  # raises the start-up error
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def stop(self) -> None:
        if self._runner is not None:
            self._runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._runner
            self._runner = None

    async def run(self) -> None:
        """Open the links and run until cancelled; sockets are closed on the way out."""
        ep = self.endpoint
        try:
            for i, cfg in enumerate(self._link_configs):
                link = ep.make_link(cfg)
                await link.open()
                ep.add_link(i, link)
            self.vehicle.reset()
            ep.reset_streams()
            self._started.set()
            async with asyncio.TaskGroup() as tg:
                tg.create_task(ep.rx_loop(), name="ap-rx")
                tg.create_task(self._control_loop(), name="ap-control")
                for name, ls in ep.links.items():
                    tg.create_task(ep.telemetry_loop(name), name=f"ap-tm-{name}")
                    tg.create_task(ls.link.run(self.clock), name=f"ap-link-{name}")
        finally:
            self.port.command(ActuatorCommand(False, self.vehicle.last_cmd.attitude, 0.0))
            for ls in ep.links.values():
                ls.link.close()
            ep.links.clear()
            self._started.clear()

    def attach_offline_links(self) -> None:
        """Set up the links' codecs without sockets (for feeding handle_datagram directly in
        tests and fuzzers; nothing is sent)."""
        for i, cfg in enumerate(self._link_configs):
            self.endpoint.add_link(i, self.endpoint.make_link(cfg))

    async def _control_loop(self) -> None:
        period = 1.0 / self.config.control_rate_hz
        next_t = self.now
        while True:
            next_t = max(next_t + period, self.now)
            self.vehicle.control_step()
            await self.clock.sleep_until(next_t)

    # ------------------------------------------------------------------ faults
    def inject(self, fault: Fault) -> None:
        if isinstance(fault, DropLink):
            self.endpoint.drop(fault)
        elif isinstance(fault, RefuseArming):
            self.vehicle.refuse_arming = fault
        elif isinstance(fault, RejectOffboard):
            self.vehicle.reject_offboard = fault.enabled
        elif isinstance(fault, PilotTakeover):
            self.vehicle.pilot_takeover()
        elif isinstance(fault, Reboot):
            self.reboot(fault.duration_s)
        elif isinstance(fault, VanishLink):
            self.endpoint.vanish(fault)
        elif isinstance(fault, LoseFrames):
            self.endpoint.lose(fault)
        else:  # pragma: no cover - exhaustive
            raise TypeError(f"unknown fault {fault!r}")
        log.info("sys %d: fault injected: %s", self.sysid, fault)

    def clear_faults(self) -> None:
        self.endpoint.clear_drops()
        for ls in self.endpoint.links.values():
            ls.link.set_loss(None)
        self.vehicle.refuse_arming = None
        self.vehicle.reject_offboard = False

    def reboot(self, duration_s: float | None = None) -> None:
        """Links silent for duration_s (default config.reboot_duration_s); state and message
        intervals as at boot; parameters kept."""
        self.vehicle.reboot(self.config.reboot_duration_s if duration_s is None else duration_s)
        self.endpoint.reset_streams()
