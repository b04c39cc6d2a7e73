"""(c) Two mocks at once (PX4 sysid 1 and ArduCopter sysid 2), each with its own ports."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import Clock
from flightapp.sim.autopilot import AutopilotConfig
from flightapp.sim.autopilot.testing import MavClient, free_rig
from flightapp.sim.free_vehicle import FreeVehicle
from flightapp.sim.lockstep import LoopClock

pytestmark = [pytest.mark.sitl, pytest.mark.lockstep]
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


async def stream(c: MavClient, clock: Clock, sysid: int, thrust: float) -> None:
    while True:
        c.send(c.mav.set_attitude_target_encode(0, sysid, 1, 0b111, [1, 0, 0, 0], 0, 0, 0, thrust))
        await clock.sleep(0.05)


@pytest.mark.asyncio
async def test_two_vehicles_independent() -> None:
    clock = LoopClock()
    v1, v2 = FreeVehicle(), FreeVehicle(position=np.array([2.0, 0.0, 0.0]))
    async with (
        free_rig(AutopilotConfig("px4", instance=0), clock, vehicle=v1) as r1,
        free_rig(AutopilotConfig("ardupilot", instance=1), clock, vehicle=v2) as r2,
        MavClient(r1.ap.link_port("api")) as c1,
        MavClient(r2.ap.link_port("api")) as c2,
    ):
        assert r1.ap.link_port("api") != r2.ap.link_port("api")
        h1, h2 = await c1.recv("HEARTBEAT"), await c2.recv("HEARTBEAT")
        assert (h1.get_srcSystem(), h1.autopilot) == (1, M.MAV_AUTOPILOT_PX4)
        assert (h2.get_srcSystem(), h2.autopilot) == (2, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
        # a command for vehicle 2 sent to vehicle 1 is not executed there
        c1.send(c1.mav.command_long_encode(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        await clock.sleep(0.5)
        assert not r1.ap.armed
        assert r1.ap.counters.rx_wrong_target == 1
        assert await c2.command(2, M.MAV_CMD_DO_SET_MODE, CUSTOM, 20) == 0
        async with asyncio.TaskGroup() as tg:
            t1 = tg.create_task(stream(c1, clock, 1, 0.6))
            t2 = tg.create_task(stream(c2, clock, 2, 0.7))
            await clock.sleep(1.0)
            assert await c1.command(1, M.MAV_CMD_DO_SET_MODE, CUSTOM, 6) == 0  # OFFBOARD
            assert await c1.command(1, 400, 1) == 0
            assert await c2.command(2, 400, 1) == 0
            await clock.sleep(2.5)
            z1, z2 = v1.truth().position[2], v2.truth().position[2]
            assert z1 > 0.5
            assert z2 > 0.5
            lp1 = await c1.recv_latest("LOCAL_POSITION_NED")
            lp2 = await c2.recv_latest("LOCAL_POSITION_NED")
            assert lp1.x == pytest.approx(0.0, abs=0.1)  # NED north = ENU y
            assert lp2.y == pytest.approx(2.0, abs=0.1)  # vehicle 2 is 2 m east
            t1.cancel()
            t2.cancel()
        assert r1.ap.counters.handler_errors == r2.ap.counters.handler_errors == 0
