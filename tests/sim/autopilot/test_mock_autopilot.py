"""Mock autopilot behaviour over real UDP on 127.0.0.1 (pymavlink client, lockstep time)."""

from __future__ import annotations

import asyncio
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import Clock
from flightapp.sim.autopilot import (
    AutopilotConfig,
    DropLink,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
    fault_from_dict,
)
from flightapp.sim.autopilot.px4 import px4_custom_mode
from flightapp.sim.autopilot.testing import MavClient, free_rig
from flightapp.sim.lockstep import LoopClock

pytestmark = pytest.mark.lockstep
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = 6


def att_target(c: MavClient, thrust: float, sysid: int = 1, q: tuple[float, ...] = (1, 0, 0, 0),
               mask: int = 7) -> None:
    c.send(c.mav.set_attitude_target_encode(0, sysid, 1, mask, list(q), 0, 0, 0, thrust))


async def stream_attitude(c: MavClient, clock: Clock, thrust: float, hz: float = 20.0,
                          q: tuple[float, ...] = (1, 0, 0, 0), sysid: int = 1) -> None:
    while True:
        att_target(c, thrust, sysid, q)
        await clock.sleep(1.0 / hz)


@pytest.mark.asyncio
async def test_px4_heartbeat_arming_and_refusals() -> None:
    clock = LoopClock()
    async with free_rig(AutopilotConfig("px4"), clock, vision=False) as rig, \
            MavClient(rig.ap.link_port("api")) as c:
        hb = await c.recv("HEARTBEAT")
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
        assert hb.custom_mode == px4_custom_mode(4, 3)  # AUTO_LOITER (Hold)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED == 0
        assert hb.system_status == M.MAV_STATE_STANDBY
        # no vision: no position estimate -> arming in Hold denied, with a reason
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_DENIED
        assert "position" in c.statustexts[-1]
        # and no LOCAL_POSITION_NED is published
        with pytest.raises(TimeoutError):
            await c.recv("LOCAL_POSITION_NED", within_s=0.5)
        rig.vision.paused = False
        await c.recv("LOCAL_POSITION_NED", within_s=2.0)
        rig.ap.inject(RefuseArming("Preflight Fail: simulated IMU"))
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_DENIED
        assert "simulated IMU" in c.statustexts[-1]
        rig.ap.clear_faults()
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_ACCEPTED
        hb = await c.recv("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == M.MAV_STATE_ACTIVE
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_ACCEPTED  # already armed: no-op
        assert await c.command(1, ARM, 0) == M.MAV_RESULT_ACCEPTED
        assert not rig.ap.armed
        # low battery refuses arming
        rig.ap.battery_consumed_mah = 0.95 * rig.ap.config.battery.capacity_mah
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_DENIED
        assert "battery" in c.statustexts[-1]
        # force-arm overrides pre-arm checks
        assert await c.command(1, ARM, 1, 21196) == M.MAV_RESULT_ACCEPTED
        assert rig.ap.counters.handler_errors == 0


@pytest.mark.asyncio
async def test_px4_offboard_entry_needs_stream_and_loss_failsafe() -> None:
    clock = LoopClock()
    cfg = AutopilotConfig("px4", params={"COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": 0.0})
    async with free_rig(cfg, clock) as rig, MavClient(rig.ap.link_port("api")) as c:
        await c.recv("LOCAL_POSITION_NED", within_s=2.0)
        # no setpoints: OFFBOARD denied
        assert await c.command(1, SET_MODE, CUSTOM, OFFBOARD) == M.MAV_RESULT_DENIED
        assert "offboard" in c.statustexts[-1].lower()
        # a single setpoint is not a stream
        att_target(c, 0.6)
        await clock.sleep(0.1)
        assert await c.command(1, SET_MODE, CUSTOM, OFFBOARD) == M.MAV_RESULT_DENIED
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_ACCEPTED
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(stream_attitude(c, clock, 0.6))
            await clock.sleep(0.5)
            rig.ap.inject(RejectOffboard())
            assert await c.command(1, SET_MODE, CUSTOM, OFFBOARD) == M.MAV_RESULT_DENIED
            rig.ap.clear_faults()
            assert await c.command(1, SET_MODE, CUSTOM, OFFBOARD) == M.MAV_RESULT_ACCEPTED
            assert rig.ap.mode.name == "OFFBOARD"
            await clock.sleep(2.0)
            assert rig.vehicle.truth().position[2] > 0.5  # thrust 0.6 > hover: climbing
            task.cancel()
        t_stop = clock.now()
        hb = await c.recv("HEARTBEAT", within_s=3.0,
                          cond=lambda m: m.custom_mode != px4_custom_mode(OFFBOARD))
        t_left = clock.now() - t_stop
        # COM_OF_LOSS_T = 1 s after the last setpoint, measured on the mock's side ...
        loss_after = rig.ap.mode_entered_at - rig.ap.setpoint_times[-1]
        assert loss_after == pytest.approx(1.0, abs=0.1)
        # ... and seen by the client within one heartbeat period more (loose: wall jitter)
        assert 0.9 < t_left < 1.0 + 2.0
        assert hb.custom_mode == px4_custom_mode(4, 6)  # COM_OBL_RC_ACT 4 -> AUTO_LAND
        assert hb.system_status == M.MAV_STATE_CRITICAL
        # lands and disarms on touchdown
        async with asyncio.timeout(40.0):  # simulated seconds (lockstep)
            while rig.ap.armed:
                await clock.sleep(0.2)
        assert rig.vehicle.truth().on_ground


@pytest.mark.asyncio
async def test_params_and_message_interval() -> None:
    clock = LoopClock()
    async with free_rig(AutopilotConfig("px4", instance=2), clock) as rig, \
            MavClient(rig.ap.link_port("gcs")) as c:
        sysid = 3
        c.send(c.mav.param_request_list_encode(sysid, 1))
        first = await c.recv("PARAM_VALUE")
        names = {first.param_id}
        for _ in range(first.param_count - 1):
            names.add((await c.recv("PARAM_VALUE")).param_id)
        assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "EKF2_EV_CTRL", "MAV_SYS_ID"} <= names
        c.send(c.mav.param_request_read_encode(sysid, 1, b"MAV_SYS_ID", -1))
        pv = await c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MAV_SYS_ID")
        assert pv.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 3  # bytewise
        c.send(c.mav.param_set_encode(sysid, 1, b"COM_OF_LOSS_T", 0.5, M.MAV_PARAM_TYPE_REAL32))
        pv = await c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")
        assert pv.param_value == pytest.approx(0.5)
        assert rig.ap.params.get("COM_OF_LOSS_T") == pytest.approx(0.5)
        c.send(c.mav.param_set_encode(sysid, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
        await clock.sleep(0.3)
        assert rig.ap.counters.unknown_param == 1
        # SET_MESSAGE_INTERVAL: ATTITUDE at 8 Hz on this link (default 20), then off
        assert await c.command(sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                               M.MAVLINK_MSG_ID_ATTITUDE, 125000) == M.MAV_RESULT_ACCEPTED
        await c.recv("ATTITUDE")
        t0, n = clock.now(), 0
        while clock.now() - t0 < 2.0:
            await c.recv("ATTITUDE")
            n += 1
        rate = n / (clock.now() - t0)
        assert 6.0 < rate < 10.0, rate
        assert await c.command(sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                               M.MAVLINK_MSG_ID_ATTITUDE, -1) == M.MAV_RESULT_ACCEPTED
        await clock.sleep(0.2)
        c.drain()
        with pytest.raises(TimeoutError):
            await c.recv("ATTITUDE", within_s=0.5)
        assert await c.command(sysid, M.MAV_CMD_REQUEST_MESSAGE,
                               M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        av = c.last["AUTOPILOT_VERSION"]
        assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # TIMESYNC request answered
        c.send(c.mav.timesync_encode(0, 123456789))
        ts = await c.recv("TIMESYNC", cond=lambda m: m.ts1 == 123456789)
        assert ts.tc1 > 0


@pytest.mark.asyncio
async def test_bad_targets_and_unsupported_commands() -> None:
    clock = LoopClock()
    async with free_rig(AutopilotConfig("px4"), clock) as rig, \
            MavClient(rig.ap.link_port("api")) as c:
        c.send(c.mav.command_long_encode(42, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))  # other system
        with pytest.raises(TimeoutError):
            await c.recv("COMMAND_ACK", within_s=0.5)
        assert rig.ap.counters.rx_wrong_target == 1
        assert await c.command(1, 31337) == M.MAV_RESULT_UNSUPPORTED
        assert await c.command(1, M.MAV_CMD_DO_SET_MODE, CUSTOM, 99) == M.MAV_RESULT_DENIED
        assert await c.command(1, ARM, float("nan")) == M.MAV_RESULT_DENIED
        c.send_raw(b"\xfd\x09garbage-bytes" * 3)
        await clock.sleep(0.2)
        assert rig.ap.counters.rx_bad_data >= 1
        assert rig.ap.counters.cmd_unsupported == 1
        assert rig.ap.counters.handler_errors == 0


@pytest.mark.asyncio
async def test_faults_drop_reboot_pilot_takeover() -> None:
    clock = LoopClock()
    async with free_rig(AutopilotConfig("px4"), clock) as rig, \
            MavClient(rig.ap.link_port("api")) as c:
        await c.recv("LOCAL_POSITION_NED", within_s=2.0)
        rig.ap.inject(fault_from_dict({"type": "drop_link", "direction": "in", "duration_s": 1.0}))
        c.send(c.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        with pytest.raises(TimeoutError):
            await c.recv("COMMAND_ACK", within_s=0.1)
        await c.recv("HEARTBEAT", within_s=2.0)  # outbound still flows
        await clock.sleep(1.0)
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_ACCEPTED  # link is back
        rig.ap.inject(DropLink("out", duration_s=3.0))
        await clock.sleep(0.3)
        c.drain()
        with pytest.raises(TimeoutError):  # 2 s of silence (heartbeat is 1 Hz)
            await c.recv("HEARTBEAT", within_s=2.0)
        assert rig.ap.counters.tx_dropped_fault > 0
        await clock.sleep(1.0)
        assert await c.command(1, M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
        async with asyncio.timeout(8.0):  # climbs to MIS_TAKEOFF_ALT (2.5 m), simulated s
            while rig.vehicle.truth().position[2] < 1.5:
                await clock.sleep(0.1)
        rig.ap.inject(PilotTakeover())
        hb = await c.recv("HEARTBEAT", within_s=2.0, cond=lambda m: m.custom_mode ==
                          px4_custom_mode(3))
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        # reboot: silent, then disarmed in the boot mode
        rig.ap.inject(Reboot(duration_s=3.0))
        await clock.sleep(0.3)
        c.drain()
        with pytest.raises(TimeoutError):
            await c.recv("HEARTBEAT", within_s=2.0)
        hb = await c.recv("HEARTBEAT", within_s=3.0)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == px4_custom_mode(4, 3)
        assert rig.ap.reboot_count == 1


@pytest.mark.asyncio
async def test_signing_rejects_unsigned_commands() -> None:
    clock = LoopClock()
    key = bytes(range(32))
    async with free_rig(AutopilotConfig("px4", signing_key=key), clock) as rig, \
            MavClient(rig.ap.link_port("api")) as plain, \
            MavClient(rig.ap.link_port("api"), signing_key=key) as signed:
        plain.send(plain.mav.command_long_encode(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0))
        await clock.sleep(0.3)
        assert rig.ap.counters.rx_bad_signature >= 1
        assert rig.ap.counters.cmd_unsupported == 0  # never reached the command handler
        assert await signed.command(1, 31337) == M.MAV_RESULT_UNSUPPORTED
        hb = await signed.recv("HEARTBEAT")
        assert hb.get_signed()  # the mock signs its own traffic


@pytest.mark.asyncio
async def test_ardupilot_guided_nogps_climb_rate_and_timeout() -> None:
    clock = LoopClock()
    async with free_rig(AutopilotConfig("ardupilot", params={"MOT_THST_HOVER": 0.49}), clock,
                        vision=False) as rig, \
            MavClient(rig.ap.link_port("api")) as c:
        hb = await c.recv("HEARTBEAT")
        assert (hb.autopilot, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)  # STABILIZE
        # GUIDED needs a position estimate: mode change FAILED
        assert await c.command(1, SET_MODE, CUSTOM, 4) == M.MAV_RESULT_FAILED
        # SET_MODE message (what pymavlink's set_mode sends for ArduPilot), acked with id 11
        c.send(c.mav.set_mode_encode(1, CUSTOM, 20))
        ack = await c.recv("COMMAND_ACK")
        assert (ack.command, ack.result) == (11, M.MAV_RESULT_ACCEPTED)
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_ACCEPTED  # GUIDED_NOGPS: no GPS
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(stream_attitude(c, clock, 0.8))  # climb 0.6 * 2.5 m/s
            await clock.sleep(3.0)
            vz = rig.vehicle.truth().velocity[2]
            assert vz == pytest.approx(1.5, abs=0.3)
            task.cancel()
        # GUID_TIMEOUT (3 s): then level and zero climb rate
        await clock.sleep(5.0)
        tr = rig.vehicle.truth()
        assert abs(tr.velocity[2]) < 0.2
        assert rig.ap.attitude_target is None
        assert rig.ap.mode.name == "GUIDED_NOGPS"
        # GUID_OPTIONS bit 3: thrust is thrust
        c.send(c.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8, M.MAV_PARAM_TYPE_INT32))
        await c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "GUID_OPTIONS")
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(stream_attitude(c, clock, 0.3))  # below hover: descends
            await clock.sleep(1.0)
            assert rig.ap.last_cmd.throttle == pytest.approx(0.3)
            task.cancel()
        assert await c.command(1, ARM, 0) != M.MAV_RESULT_ACCEPTED  # in the air: needs force
        assert await c.command(1, SET_MODE, CUSTOM, 9) == M.MAV_RESULT_ACCEPTED  # LAND
        async with asyncio.timeout(50.0):  # simulated seconds (lockstep)
            while rig.ap.armed:
                await clock.sleep(0.2)
        assert rig.vehicle.truth().on_ground
        assert await c.command(1, ARM, 1) == M.MAV_RESULT_FAILED  # LAND is not armable
        assert "Mode not armable" in c.statustexts[-1]
