"""The SITL world as one asyncio object: physics stepped on the injected clock, one mock autopilot per
vehicle speaking MAVLink on UDP, and the mocap emitter streaming the bodies' poses.

`flightapp sim MISSION` runs it alone; `flightapp fly MISSION --sim` runs it beside the flight runtime
in the same process (same clock). The world starts as a lab does: the bar on the ground under the
plan's first pose, each vehicle on the ground beside its end of the bar.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from flightapp.clock import Clock
from flightapp.config.loader import Mission
from flightapp.config.schema import SimFault
from flightapp.core.model import STATE_DIM
from flightapp.core.thrust import ThrustModel
from flightapp.safety.autopilot_params import field_kit_values
from flightapp.sim.autopilot import (
    AutopilotConfig,
    BatteryConfig,
    DropLink,
    Fault,
    LinkConfig,
    LoseFrames,
    MockAutopilot,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
    VanishLink,
)
from flightapp.sim.mocap_emitter import EmitterConfig, MocapEmitter
from flightapp.sim.mocap_servers.base import FrameSink
from flightapp.sim.physics import (
    Body,
    BodyPose,
    Gust,
    Impulse,
    SimVehicleConfig,
    World,
    WorldConfig,
    on_ground_state,
)
from flightapp.sim.truth import SimOutcome, Touchdown, TruthRecorder, VehicleEnd

log = logging.getLogger(__name__)

PHYSICS_DT = 1e-3  # [s]
DEFAULT_BATTERY_MAH = BatteryConfig().capacity_mah  # a 4S 5000 mAh pack
MAX_STEPS_PER_WAKE = 200  # if the host stalls, the world slows down rather than spiralling


@dataclass(frozen=True, slots=True)
class SimEndpoints:
    """Where the world's endpoints are, for the app and for other tools."""

    api_ports: tuple[
        int, int
    ]  # UDP ports each autopilot sends its offboard-API link to (app listens)
    autopilot_ports: tuple[
        int, int
    ]  # UDP ports the autopilots bind (replies go to the sender anyway)
    gcs_port: int
    mocap_target: tuple[str, int]

    def describe(self, vehicle_ids: tuple[str, str], flavours: tuple[str, str]) -> list[str]:
        out = []
        for i in (0, 1):
            out.append(
                f"{vehicle_ids[i]} ({flavours[i]}, sysid {i + 1}): MAVLink offboard API -> udp 127.0.0.1:"
                f"{self.api_ports[i]} (connect with udpin://0.0.0.0:{self.api_ports[i]}), "
                f"ground station -> udp 127.0.0.1:{self.gcs_port}, autopilot bound at {self.autopilot_ports[i]}"
            )
        out.append(
            f"mocap (flightapp wire format v1) -> udp {self.mocap_target[0]}:{self.mocap_target[1]}"
        )
        return out


def mission_api_ports(mission: Mission) -> tuple[int, int]:
    """The UDP ports the mission's links listen on: where each mock autopilot sends its API link
    (PX4 SITL: 14540 + i)."""
    from flightapp.mavlink.url import UdpUrl, parse_url

    ports = [14540 + i for i in (0, 1)]  # a TCP or serial vehicle does not use its UDP port
    for i, v in enumerate(mission.config.vehicles):
        url = parse_url(v.link.url)
        if isinstance(url, UdpUrl):
            ports[i] = url.port
    return ports[0], ports[1]


class SimWorld:
    def __init__(
        self,
        mission: Mission,
        clock: Clock,
        *,
        api_ports: tuple[int, int] = (14540, 14541),
        gcs_port: int = 14550,
        mocap_target: tuple[str, int] | None = None,
        seed: int | None = None,
        k_r_actual: tuple[float, float] | None = None,
        signing_keys: tuple[bytes | None, bytes | None] = (None, None),
        mocap_sink: FrameSink | None = None,
        api_links: tuple[LinkConfig, LinkConfig] | None = None,
    ) -> None:
        """api_links: each autopilot's offboard-API link (autopilot.serving: TCP, a pty line);
        default UDP to api_ports."""
        self.mission = mission
        self.clock = clock
        cfg = mission.config
        params = mission.system_params()
        gains = mission.gains()
        tms = mission.thrust_models()
        simc = cfg.sim
        if simc.bar_mass_kg is not None:
            # a bar heavier or lighter than configured (the fault suite's overweight bar)
            k = simc.bar_mass_kg / params.m
            params = replace(params, m=simc.bar_mass_kg, J=params.J * k)
        self.seed = seed if seed is not None else simc.seed
        k_r = k_r_actual or (gains[0].k_r, gains[1].k_r)
        # the airframes' true thrust may differ from the configured model (calibration tests)
        scale = simc.thrust_scale
        true_tms = tuple(ThrustModel(tms[i].max_thrust * scale[i], tms[i].curve) for i in (0, 1))
        vcfg = tuple(SimVehicleConfig(thrust=true_tms[i], k_r=k_r[i]) for i in (0, 1))
        wcfg = WorldConfig(
            params=params, vehicles=(vcfg[0], vcfg[1]), bar_length=cfg.bar.length, seed=self.seed
        )
        plan = mission.plan
        x0, y0, yaw0 = 0.0, 0.0, 0.0
        if plan is not None:
            first = plan.timeline()[0]
            x0, y0 = float(first.target[0]), float(first.target[1])
            yaw0 = math.radians(first.yaw_deg)
        z0 = on_ground_state(params, yaw=yaw0, vehicle_offset=(0.0, 0.0, 0.0))
        # each vehicle beside its end of the bar, 0.6 m further out along the bar
        for i in (0, 1):
            d = params.vehicles[i].d
            out = math.copysign(abs(d) + 0.6, d)
            z0[6 + 3 * i] = x0 + out * math.cos(yaw0)
            z0[7 + 3 * i] = y0 + out * math.sin(yaw0)
        z0[0], z0[1] = x0, y0
        assert z0.shape == (STATE_DIM,)
        self.world = World(wcfg, z0, yaw0=(yaw0, yaw0))
        self.vehicle_ids = mission.vehicle_ids
        mcfg = cfg.mocap
        self._names = (
            mcfg.bar_body,
            *(mcfg.vehicle_bodies.get(vid, vid) for vid in self.vehicle_ids),
        )
        port = mcfg.port
        self.mocap_target = mocap_target or ("127.0.0.1", port)
        rate = mcfg.rate_hz
        self.emitter = MocapEmitter(
            self._poses,
            self.mocap_target,
            clock,
            EmitterConfig(
                rate_hz=rate,
                position_noise_std_m=simc.mocap_noise_m,
                orientation_noise_std_rad=simc.mocap_noise_rad,
                latency_s=simc.mocap_latency_s,
                seed=self.seed,
            ),
            sink=mocap_sink,  # the configured system's emulator (None: the SITL wire format)
        )
        self.autopilots: list[MockAutopilot] = []
        for i, v in enumerate(cfg.vehicles):
            flavour = v.link.flavour
            # as docs/field-kit.md asks (the preflight's own table, flightapp.safety)
            params_override: dict[str, float] = field_kit_values(flavour)
            capacity_mah = simc.battery_capacity_mah.get(v.id, DEFAULT_BATTERY_MAH)
            # the capacity the autopilot reports is the one it simulates
            params_override["BAT1_CAPACITY" if flavour == "px4" else "BATT_CAPACITY"] = capacity_mah
            params_override.update(simc.autopilot_params.get(v.id, {}))
            apc = AutopilotConfig(
                flavour=flavour,
                instance=i,
                system_id=v.link.system_id,
                component_id=v.link.component_id,
                links=[
                    api_links[i] if api_links else LinkConfig("api", 0, remote_port=api_ports[i]),
                    LinkConfig("gcs", 0, remote_port=gcs_port),
                ],
                params=params_override,
                signing_key=signing_keys[i],  # the vehicle's key: it then rejects unsigned commands
                # the battery's charge at start (sim.battery_pct; default full)
                battery=BatteryConfig(
                    capacity_mah=capacity_mah,
                    initial_remaining=simc.battery_pct.get(v.id, 100) / 100.0,
                ),
            )
            self.autopilots.append(MockAutopilot(apc, self.world.vehicle_port(i), clock))
        self.api_ports = api_ports
        self.gcs_port = gcs_port
        self.ready = asyncio.Event()
        self.t_start = clock.now()
        self.physics_steps = 0
        self.backlog_dropped_s = 0.0
        self.plan_started = asyncio.Event()
        self.plan_start_t = math.nan
        self.faults_applied: list[tuple[float, str]] = []
        self.truth = TruthRecorder(self.vehicle_ids)

    def _poses(self) -> tuple[BodyPose, BodyPose, BodyPose]:
        poses = self.world.body_poses()
        return (
            BodyPose(self._names[0], poses[0].position, poses[0].quaternion),
            BodyPose(self._names[1], poses[1].position, poses[1].quaternion),
            BodyPose(self._names[2], poses[2].position, poses[2].quaternion),
        )

    def endpoints(self) -> SimEndpoints:
        return SimEndpoints(
            api_ports=self.api_ports,
            autopilot_ports=(
                self.autopilots[0].link_port("api"),
                self.autopilots[1].link_port("api"),
            ),
            gcs_port=self.gcs_port,
            mocap_target=self.mocap_target,
        )

    def body(self, name: str) -> Body:
        if name == "bar":
            return Body.BAR
        if name in self.vehicle_ids:
            return (Body.VEHICLE1, Body.VEHICLE2)[self.vehicle_ids.index(name)]
        raise ValueError(f"sim.disturbances: unknown body {name!r} (use 'bar' or a vehicle id)")

    def schedule_plan_disturbances(self, plan_start_sim_t: float) -> None:
        """Schedule the mission's sim.disturbances (and plan-clock faults): times on the plan's clock."""
        self.plan_start_t = plan_start_sim_t
        self.plan_started.set()
        simc = self.mission.config.sim
        # the physics has its own time axis (world.t); map the clock time onto it
        offset = self.world.t - self.clock.now()
        for d in simc.disturbances:
            t = plan_start_sim_t + d.at + offset
            body = self.body(d.body)
            if d.impulse is not None:
                self.world.schedule(Impulse(t, body, d.impulse))
            elif d.force is not None and d.duration is not None:
                self.world.schedule(Gust(t, d.duration, body, d.force))

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            for ap in self.autopilots:
                await ap.__aenter__()
            try:
                tg.create_task(self._physics(), name="physics")
                tg.create_task(self.emitter.run(), name="mocap-emitter")
                for f in self.mission.config.sim.faults:
                    tg.create_task(self._fault(f), name=f"fault-{f.kind}-{f.target}")
                self.ready.set()
                await asyncio.Event().wait()
            finally:
                for ap in self.autopilots:
                    await ap.__aexit__(None, None, None)

    async def _fault(self, f: SimFault) -> None:
        """Inject one fault of sim.faults at its time, and clear it after its duration."""
        if f.clock == "plan":
            await self.plan_started.wait()
            await self.clock.sleep_until(self.plan_start_t + f.at)
        else:
            await self.clock.sleep_until(self.t_start + f.at)
        clear = self.inject(f)
        if f.duration is not None and clear is not None:
            await self.clock.sleep(f.duration)
            clear()

    def inject(self, f: SimFault) -> Callable[[], None] | None:
        """Apply a fault now; returns how to clear it (None: clears itself or is permanent)."""
        self.faults_applied.append((self.clock.now(), f"{f.kind} {f.target}"))
        log.warning("sim: fault %s on %s", f.kind, f.target)
        if f.kind in ("mocap_latency", "mocap_jitter"):
            assert f.delay is not None
            if f.kind == "mocap_latency":
                self.emitter.degrade_stream(latency_s=f.delay)
            else:
                self.emitter.degrade_stream(jitter_std_s=f.delay)
            return self.emitter.degrade_stream
        if f.kind.startswith("mocap_"):
            body_id = 1 + (0 if f.target == "bar" else 1 + self.vehicle_ids.index(f.target))
            if f.kind == "mocap_drop":
                self.emitter.drop_body(body_id)
                return lambda: self.emitter.drop_body(body_id, on=False)
            if f.kind == "mocap_freeze":
                self.emitter.freeze_body(body_id)
                return lambda: self.emitter.freeze_body(body_id, on=False)
            assert f.delay is not None
            self.emitter.delay_body(body_id, f.delay)
            return lambda: self.emitter.delay_body(body_id, 0.0)
        i = self.vehicle_ids.index(f.target)
        ap = self.autopilots[i]
        if f.kind == "cable_break":
            self.world.break_cable(i)
            return None
        if f.kind == "drop_link":
            ap.inject(DropLink(direction=f.direction, duration_s=f.duration))
            return None
        if f.kind == "reboot":
            ap.inject(Reboot(duration_s=f.duration))
            return None
        if f.kind == "link_vanish":
            ap.inject(VanishLink(duration_s=f.duration))
            return None
        if f.kind == "link_loss":
            assert f.probability is not None  # SimFault's check
            # seeded per vehicle: the same mission loses the same frames
            seed = self.seed * 1000 + i
            ap.inject(LoseFrames(f.probability, f.direction, duration_s=f.duration, seed=seed))
            return None
        fault: Fault
        if f.kind == "refuse_arming":
            fault = RefuseArming()
        elif f.kind == "reject_offboard":
            fault = RejectOffboard()
        else:
            fault = PilotTakeover()
        ap.inject(fault)
        return ap.clear_faults

    def _record_truth(self) -> None:
        w = self.world
        speeds = w.contact_speeds()
        self.truth.sample(
            self.clock.now(),
            w.bar_on_ground(),
            speeds[0],
            (w.vehicle_on_ground(0), w.vehicle_on_ground(1)),
            (speeds[1], speeds[2]),
            (self.autopilots[0].armed, self.autopilots[1].armed),
        )

    def outcome(self, t0: float = 0.0) -> SimOutcome:
        """The ground truth now, with times relative to `t0` on the world's clock."""
        rest = self.truth.at_rest_since
        return SimOutcome(
            vehicles=(self._vehicle_end(0), self._vehicle_end(1)),
            bar_on_ground=self.world.bar_on_ground(),
            touchdowns=tuple(
                Touchdown(d.t - t0, d.body, d.speed_mps) for d in self.truth.touchdowns
            ),
            at_rest_since=None if rest is None else rest - t0,
            faults=tuple((t - t0, what) for t, what in self.faults_applied),
            cables_broken=self.world.cable_broken(),
        )

    def _vehicle_end(self, i: int) -> VehicleEnd:
        ap = self.autopilots[i]
        return VehicleEnd(
            self.vehicle_ids[i],
            ap.armed,
            self.world.vehicle_on_ground(i),
            ap.mode.name,
            uplink=ap.uplink_gaps(),
            api_link=ap.line_truth(),
        )

    async def _physics(self) -> None:
        t_phys = self.clock.now()
        while True:
            target = self.clock.now()
            n = min(MAX_STEPS_PER_WAKE, int((target - t_phys) / PHYSICS_DT))
            for _ in range(n):
                self.world.step(PHYSICS_DT)
            t_phys += n * PHYSICS_DT
            if target - t_phys > MAX_STEPS_PER_WAKE * PHYSICS_DT:
                # fell behind (host overloaded): the world pauses for the backlog rather than
                # spiralling; counted so that a run that did this can be told apart
                self.backlog_dropped_s += target - t_phys
                t_phys = target
            self.physics_steps += n
            self._record_truth()
            await self.clock.sleep(0.002)
