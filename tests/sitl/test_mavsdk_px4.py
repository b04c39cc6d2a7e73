"""(a) The real `mavsdk` package (native core, wall timers) against the PX4-flavoured mock:
connect, arm, offboard attitude, see tilt and climb in telemetry, offboard-loss failsafe."""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.component_type import ComponentType

from flightapp.clock import WallClock
from flightapp.sim.autopilot import AutopilotConfig
from flightapp.sim.autopilot.testing import free_rig, free_udp_port, links_for_tests

pytestmark = [pytest.mark.sitl, pytest.mark.realtime]


async def wait_for(pred: object, within_s: float, poll: float = 0.05) -> None:
    async with asyncio.timeout(within_s):
        while not await pred():  # type: ignore[operator]  # noqa: ASYNC110 - polls MAVSDK
            await asyncio.sleep(poll)


@pytest.mark.asyncio
async def test_mavsdk_offboard_attitude_and_loss_failsafe() -> None:
    clock = WallClock()
    api_port = free_udp_port()
    cfg = AutopilotConfig(
        "px4", links=links_for_tests(api_remote_port=api_port), params={"COM_OBL_RC_ACT": 5}
    )
    async with free_rig(cfg, clock) as rig:
        conf = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(conf) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            assert await system.get_system_id() == 1
            action, offboard, tele = (
                ActionAsync(system),
                OffboardAsync(system),
                TelemetryAsync(system),
            )
            await wait_for(lambda: _has_position(tele), 5.0)
            await action.arm()
            await wait_for(tele.armed, 3.0)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.3))
            await asyncio.sleep(1.0)  # the stream must exist before the switch
            await offboard.start()
            await wait_for(lambda: _mode_is(tele, FlightMode.OFFBOARD), 3.0)
            await offboard.set_attitude(Attitude(10.0, 0.0, 0.0, 0.62))
            await asyncio.sleep(2.5)
            euler = await tele.attitude_euler()
            pv = await tele.position_velocity_ned()
            assert euler.roll_deg == pytest.approx(10.0, abs=2.0)
            assert pv.position.down_m < -0.5  # climbed (NED: up is negative down)
            assert pv.velocity.east_m_s > 0.2  # roll right (FRD) -> moves east
            # stop the setpoints without leaving offboard (destroying the plugin stops
            # MAVSDK's 20 Hz stream): the mock must leave OFFBOARD after COM_OF_LOSS_T
            offboard.destroy()
            t0 = clock.now()
            await wait_for(lambda: _mode_is_not(tele, FlightMode.OFFBOARD), 4.0, 0.02)
            dt = clock.now() - t0
            assert 0.8 < dt < 1.0 + 1.5, dt  # + heartbeat period
            loss_after = rig.ap.mode_entered_at - rig.ap.setpoint_times[-1]
            assert loss_after == pytest.approx(1.0, abs=0.1)  # COM_OF_LOSS_T
            assert await tele.flight_mode() == FlightMode.HOLD  # COM_OBL_RC_ACT 5
            assert rig.ap.mode.name == "AUTO_LOITER"
            assert rig.ap.counters.handler_errors == 0


async def _has_position(tele: TelemetryAsync) -> bool:
    try:
        pv = await tele.position_velocity_ned()
    except Exception:
        return False
    return math.isfinite(pv.position.north_m)


async def _mode_is(tele: TelemetryAsync, mode: FlightMode) -> bool:
    return bool(await tele.flight_mode() == mode)


async def _mode_is_not(tele: TelemetryAsync, mode: FlightMode) -> bool:
    return bool(await tele.flight_mode() != mode)
