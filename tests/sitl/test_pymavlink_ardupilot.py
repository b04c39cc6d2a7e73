"""(b) A pymavlink client flies the ArduCopter-flavoured mock in GUIDED_NOGPS (lockstep time, the
client driven by the same clock): climb-rate thrust, then GUID_OPTIONS bit 3 thrust, tilt."""

from __future__ import annotations

import asyncio
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import Clock
from flightapp.frames import quat_to_rot, rot_ned_frd_to_enu_flu  # noqa: F401 - frames doc
from flightapp.sim.autopilot import AutopilotConfig
from flightapp.sim.autopilot.testing import MavClient, free_rig
from flightapp.sim.lockstep import LoopClock

pytestmark = [pytest.mark.sitl, pytest.mark.lockstep]
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def q_roll(deg: float) -> list[float]:
    h = math.radians(deg) / 2
    return [math.cos(h), math.sin(h), 0.0, 0.0]


async def stream(c: MavClient, clock: Clock, q: list[float], thrust: float) -> None:
    while True:
        c.send(c.mav.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, thrust))
        await clock.sleep(0.05)


@pytest.mark.asyncio
async def test_pymavlink_guided_nogps() -> None:
    clock = LoopClock()
    cfg = AutopilotConfig("ardupilot", params={"MOT_THST_HOVER": 0.49})  # tuned hover
    async with free_rig(cfg, clock) as rig, MavClient(rig.ap.link_port("gcs")) as c:
        hb = await c.recv("HEARTBEAT")
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert (
            await c.command(
                1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50_000
            )
            == 0
        )
        assert (
            await c.command(
                1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000
            )
            == 0
        )
        assert await c.command(1, M.MAV_CMD_DO_SET_MODE, CUSTOM, 20) == 0  # GUIDED_NOGPS
        assert await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        async with asyncio.TaskGroup() as tg:
            t = tg.create_task(stream(c, clock, q_roll(0.0), 0.7))  # climb at 0.4 * 2.5 m/s
            await clock.sleep(2.5)
            lp0 = await c.recv_latest("LOCAL_POSITION_NED")
            await clock.sleep(1.0)
            lp1 = await c.recv_latest("LOCAL_POSITION_NED")
            climb = -(lp1.z - lp0.z) / ((lp1.time_boot_ms - lp0.time_boot_ms) / 1000)
            assert climb == pytest.approx(1.0, abs=0.25)  # NED: climbing is negative z
            t.cancel()
        c.send(c.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8, M.MAV_PARAM_TYPE_INT32))
        pv = await c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "GUID_OPTIONS")
        assert pv.param_value == 8.0  # ArduPilot: C-cast encoding
        async with asyncio.TaskGroup() as tg:
            t = tg.create_task(stream(c, clock, q_roll(15.0), 0.55))
            await clock.sleep(1.5)
            aq = await c.recv_latest("ATTITUDE_QUATERNION")
            roll = math.degrees(
                math.atan2(2 * (aq.q1 * aq.q2 + aq.q3 * aq.q4), 1 - 2 * (aq.q2**2 + aq.q3**2))
            )
            assert roll == pytest.approx(15.0, abs=2.0)
            lp = await c.recv_latest("LOCAL_POSITION_NED")
            assert lp.vy > 0.3  # roll right in NED/FRD: accelerates east
            assert rig.ap.last_cmd.throttle == pytest.approx(0.55)  # thrust passed through
            t.cancel()
        t_stop = clock.now()
        async with asyncio.timeout(10.0):
            while rig.ap.attitude_target is not None:
                await clock.sleep(0.05)
        assert clock.now() - t_stop == pytest.approx(3.0, abs=0.3)  # GUID_TIMEOUT
        await clock.sleep(1.5)
        att = await c.recv_latest("ATTITUDE")
        assert abs(att.roll) < math.radians(2.0)  # levelled
        assert rig.ap.mode.name == "GUIDED_NOGPS"
        assert rig.ap.counters.handler_errors == 0
