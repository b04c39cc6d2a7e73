"""The mock autopilot's vehicle state machine (vehicle.py) on its own: a ManualClock, a FreeVehicle
stepped by hand, vision samples and setpoints as method calls, STATUSTEXTs collected from `notify`.
No sockets, no MAVLink framing, no event loop: arming and its refusals, take-off, the mode rules,
each failsafe of each flavour, landing and the disarms, reboot."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import ManualClock
from flightapp.frames import enu_to_ned, rot_enu_flu_to_ned_frd, rot_to_quat
from flightapp.sim.autopilot import ardupilot as apm
from flightapp.sim.autopilot import px4
from flightapp.sim.autopilot.config import AutopilotConfig
from flightapp.sim.autopilot.faults import RefuseArming
from flightapp.sim.autopilot.flavour import Behaviour
from flightapp.sim.autopilot.mock import FLAVOURS
from flightapp.sim.autopilot.params import ParamStore
from flightapp.sim.autopilot.setpoints import AttitudeTarget, PositionTarget, VisionSample
from flightapp.sim.autopilot.vehicle import Vehicle
from flightapp.sim.free_vehicle import FreeVehicle

DT = 0.01
ACCEPTED, DENIED, FAILED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED


class Sim:
    def __init__(self, flavour: str, **params: float) -> None:
        self.clock = ManualClock()
        self.body = FreeVehicle()
        cfg = AutopilotConfig(flavour, params=dict(params))  # type: ignore[arg-type]
        fl = FLAVOURS[flavour]()
        self.texts: list[str] = []
        self.v = Vehicle(
            cfg,
            fl,
            ParamStore(fl.params(cfg.sysid), cfg.params),
            self.body,
            self.clock,
            lambda _sev, text: self.texts.append(text),
        )
        self.k = 0

    def see(self) -> None:
        tr = self.body.truth()
        q = rot_to_quat(rot_enu_flu_to_ned_frd(tr.attitude))
        self.v.vision(VisionSample(enu_to_ned(tr.position), q, None, None))

    def run(
        self,
        seconds: float,
        vision: bool = True,
        each: Callable[[Sim], None] | None = None,
        until: Callable[[Sim], bool] | None = None,
    ) -> None:
        for _ in range(round(seconds / DT)):
            if vision and self.k % 3 == 0:
                self.see()
            if each is not None:
                each(self)
            self.v.control_step()
            self.body.step(DT)
            self.clock.advance(DT)
            self.k += 1
            if until is not None and until(self):
                return

    @property
    def z(self) -> float:
        return float(self.body.truth().position[2])

    def attitude(self, thrust: float) -> None:
        self.v.attitude_setpoint(AttitudeTarget(self.clock.now(), np.eye(3), thrust, np.zeros(3), 7))

    def airborne(self) -> None:
        """Armed, taken off to 2.5 m, holding."""
        self.run(0.1)
        assert self.v.arm() == ACCEPTED
        if isinstance(self.v.flavour, apm.ArduPilotFlavour):
            assert self.v.request_mode(apm.GUIDED) == ACCEPTED
        assert self.v.takeoff(2.5) == ACCEPTED
        self.run(15.0, until=lambda s: s.v.mode.behaviour is not Behaviour.TAKEOFF)
        assert self.z == pytest.approx(2.5, abs=0.3)


def test_boot_state_and_disarmed_output() -> None:
    for flavour, mode in (("px4", "AUTO_LOITER"), ("ardupilot", "STABILIZE")):
        s = Sim(flavour)
        assert (s.v.mode.name, s.v.armed, s.v.in_failsafe) == (mode, False, False)
        s.run(0.5)
        assert not s.v.last_cmd.armed
        assert s.v.last_cmd.throttle == 0.0
        assert s.v.estimate_valid()


def test_px4_arming_needs_a_position_in_hold_and_force_skips_checks() -> None:
    s = Sim("px4")
    s.run(0.1, vision=False)
    assert s.v.arm() == DENIED
    assert s.texts[-1] == "Arming denied: no valid local position estimate"
    assert s.v.arm(force=True) == ACCEPTED
    assert s.v.armed
    assert s.v.home_enu is not None
    assert s.v.arm() == ACCEPTED  # already armed: a no-op


def test_arming_fault_blocks_even_force_unless_it_allows_bypass() -> None:
    s = Sim("px4")
    s.run(0.1)
    s.v.refuse_arming = RefuseArming("Preflight Fail: IMU")
    assert s.v.arm(force=True) == DENIED
    assert s.texts[-1] == "Preflight Fail: IMU"
    s.v.refuse_arming = RefuseArming("Preflight Fail: IMU", bypass_with_force=True)
    assert s.v.arm() == DENIED
    assert s.v.arm(force=True) == ACCEPTED


def test_ardupilot_refusals_use_its_words_and_result() -> None:
    s = Sim("ardupilot")
    s.run(0.1)
    s.v.set_mode(apm.LAND, "test")
    assert s.v.arm() == FAILED
    assert s.texts[-1] == "Arm: Mode not armable"
    s.v.set_mode(apm.LOITER, "test")
    s.run(1.5, vision=False)  # the estimate times out
    assert s.v.arm() == FAILED
    assert s.texts[-1] == "PreArm: Need Position Estimate"
    s.run(0.1)
    s.v.battery_consumed_mah = 0.9 * s.v.config.battery.capacity_mah
    assert s.v.arm() == FAILED
    assert "low voltage" in s.texts[-1]


def test_px4_takeoff_climbs_to_mis_takeoff_alt_then_holds() -> None:
    s = Sim("px4", MIS_TAKEOFF_ALT=2.0)
    s.run(0.1)
    assert s.v.takeoff(0.0) == DENIED  # disarmed
    assert s.texts[-1] == "Takeoff denied: disarmed"
    assert s.v.arm() == ACCEPTED
    assert s.v.takeoff(float("nan")) == ACCEPTED  # param7 (AMSL) is not used
    assert s.v.mode is px4.TAKEOFF
    s.run(15.0, until=lambda s: s.v.mode is not px4.TAKEOFF)
    assert s.v.mode is px4.HOLD  # within 0.15 m of the take-off altitude
    z_hold = s.z
    assert z_hold == pytest.approx(2.0, abs=0.15)
    s.run(5.0)
    assert s.z == pytest.approx(z_hold, abs=0.1)  # holds where Hold was entered
    assert s.v.took_off


def test_ardupilot_takeoff_only_in_guided_to_param7() -> None:
    s = Sim("ardupilot")
    s.run(0.1)
    assert s.v.arm() == ACCEPTED  # STABILIZE
    assert s.v.takeoff(3.0) == FAILED
    assert s.texts[-1] == "Takeoff denied in this mode"
    assert s.v.request_mode(apm.GUIDED) == ACCEPTED
    assert s.v.takeoff(3.0) == ACCEPTED
    s.run(15.0, until=lambda s: s.v.mode is not apm.TAKEOFF)
    assert s.v.mode is apm.GUIDED
    assert s.z == pytest.approx(3.0, abs=0.2)


def test_disarm_in_the_air_needs_force() -> None:
    for flavour in ("px4", "ardupilot"):
        s = Sim(flavour)
        s.airborne()
        assert s.v.disarm() == s.v.flavour.arm_refused_result
        assert s.texts[-1] == s.v.flavour.disarm_denied_text
        assert s.v.disarm(force=True) == ACCEPTED
        assert not s.v.armed


def test_px4_offboard_entry_rate_and_loss_failsafe_then_action() -> None:
    s = Sim("px4", COM_OF_LOSS_T=0.5, COM_FAIL_ACT_T=1.0, COM_OBL_RC_ACT=4)
    s.airborne()
    assert s.v.request_mode(px4.OFFBOARD_ATT) == DENIED  # no stream
    assert s.texts[-1].endswith("no offboard signal")
    s.run(0.5, each=lambda s: s.attitude(0.5) if s.k % 5 == 0 else None)
    assert s.v.request_mode(px4.OFFBOARD_ATT) == ACCEPTED
    s.v.reject_offboard = True
    assert s.v.flavour.mode_change_refusal(s.v, px4.OFFBOARD_ATT) is not None
    s.v.reject_offboard = False
    s.run(1.0, each=lambda s: s.attitude(0.5) if s.k % 5 == 0 else None)
    assert s.v.mode is px4.OFFBOARD_ATT
    t_last = s.v.setpoint_times[-1]
    s.run(3.0, until=lambda s: s.v.mode is not px4.OFFBOARD_ATT)
    assert s.v.mode is px4.HOLD  # COM_FAIL_ACT_T > 0: hold first
    assert s.v.in_failsafe
    assert s.texts[-1] == "Failsafe activated: no offboard signal"
    assert s.v.mode_entered_at - t_last == pytest.approx(0.5, abs=DT + 1e-9)
    s.run(3.0, until=lambda s: s.v.mode is not px4.HOLD)
    assert s.v.mode is px4.LAND  # COM_OBL_RC_ACT 4
    assert s.v.mode_entered_at - t_last == pytest.approx(1.5, abs=2 * DT + 1e-9)
    s.run(30.0, until=lambda s: not s.v.armed)
    assert not s.v.armed
    assert s.body.truth().on_ground
    assert s.texts[-1] == "Landing detected"
    assert not s.v.in_failsafe  # a disarm ends it


@pytest.mark.parametrize(("act", "mode"), [(3, px4.RTL), (5, px4.HOLD), (0, px4.HOLD)])
def test_px4_offboard_loss_actions(act: int, mode: object) -> None:
    s = Sim("px4", COM_OF_LOSS_T=0.5, COM_FAIL_ACT_T=0.0, COM_OBL_RC_ACT=act)
    s.airborne()
    s.v.home_enu = np.array([5.0, 0.0, 0.0])  # away from here: RTL does not land at once
    s.run(0.5, each=lambda s: s.attitude(0.5) if s.k % 5 == 0 else None)
    assert s.v.request_mode(px4.OFFBOARD_ATT) == ACCEPTED
    s.run(2.0, until=lambda s: s.v.mode is not px4.OFFBOARD_ATT)
    assert s.v.mode is mode
    assert s.v.in_failsafe


def test_px4_offboard_loss_terminate_disarms() -> None:
    s = Sim("px4", COM_OF_LOSS_T=0.5, COM_FAIL_ACT_T=0.0, COM_OBL_RC_ACT=6)
    s.airborne()
    s.run(0.5, each=lambda s: s.attitude(0.5) if s.k % 5 == 0 else None)
    assert s.v.request_mode(px4.OFFBOARD_ATT) == ACCEPTED
    s.run(2.0, until=lambda s: not s.v.armed)
    assert not s.v.armed


def test_an_operator_mode_change_ends_a_failsafe() -> None:
    s = Sim("px4", COM_OF_LOSS_T=0.5, COM_FAIL_ACT_T=5.0)
    s.airborne()
    s.run(0.5, each=lambda s: s.attitude(0.5) if s.k % 5 == 0 else None)
    assert s.v.request_mode(px4.OFFBOARD_ATT) == ACCEPTED
    s.run(2.0, until=lambda s: s.v.in_failsafe)
    assert s.v.failsafe_action_at is not None
    assert s.v.request_mode(px4.LAND) == ACCEPTED
    assert not s.v.in_failsafe
    assert s.v.failsafe_action_at is None


@pytest.mark.parametrize(
    ("flavour", "text"),
    [("px4", "Failsafe activated: no local position, Land"), ("ardupilot", "EKF Failsafe: changed to LAND Mode")],
)
def test_losing_the_position_in_a_position_mode_lands(flavour: str, text: str) -> None:
    s = Sim(flavour)
    s.airborne()
    s.run(3.0, vision=False, until=lambda s: s.v.in_failsafe)
    assert s.v.mode is s.v.flavour.land_mode()
    assert s.texts[-1] == text
    s.run(30.0, vision=False, until=lambda s: not s.v.armed)
    assert not s.v.armed  # landed blind (level, at the landing speed) and disarmed


def test_ardupilot_guided_nogps_thrust_is_a_climb_rate_and_times_out() -> None:
    s = Sim("ardupilot", GUID_TIMEOUT=0.5)
    s.airborne()
    assert s.v.request_mode(apm.GUIDED_NOGPS) == ACCEPTED
    z0 = s.z
    s.run(2.0, each=lambda s: s.attitude(1.0) if s.k % 5 == 0 else None)  # full climb rate
    vz = float(s.body.truth().velocity[2])
    assert vz == pytest.approx(s.v.params.get("WPNAV_SPEED_UP") / 100.0, abs=0.3)
    assert s.z > z0 + 2.0
    s.run(0.6)  # no target for longer than GUID_TIMEOUT: dropped, holds its height
    assert s.v.attitude_target is None
    assert s.v.mode is apm.GUIDED_NOGPS
    s.run(3.0)
    assert abs(float(s.body.truth().velocity[2])) < 0.1


def test_ardupilot_ignores_and_drops_targets_outside_guided() -> None:
    s = Sim("ardupilot")
    s.run(0.1)
    assert s.v.mode is apm.STABILIZE
    target = AttitudeTarget(0.0, np.eye(3), 0.5, np.zeros(3), 7)
    assert not s.v.attitude_setpoint(target)
    assert s.v.attitude_target is None
    assert not s.v.position_setpoint(PositionTarget(0.0, np.zeros(3), None, None))
    assert s.v.position_target is None
    s.v.set_mode(apm.GUIDED, "test")
    assert s.v.position_setpoint(PositionTarget(0.0, np.zeros(3), None, None))
    assert s.v.mode is apm.GUIDED_PV  # the guided sub-mode follows the setpoint kind
    assert s.v.attitude_setpoint(target)
    assert s.v.mode is apm.GUIDED_ANGLE


def test_ardupilot_gcs_failsafe_after_heartbeats_stop() -> None:
    s = Sim("ardupilot", FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=1.0, SYSID_MYGCS=245)
    s.airborne()
    s.run(2.0)
    assert not s.v.in_failsafe  # never heard the GCS: nothing to lose
    s.v.gcs_heartbeat(255)  # not SYSID_MYGCS
    assert s.v.last_gcs_heartbeat is None
    s.v.gcs_heartbeat(245)
    t_hb = s.clock.now()
    s.run(3.0, until=lambda s: s.v.in_failsafe)
    assert s.clock.now() - t_hb == pytest.approx(1.0, abs=2 * DT)
    assert s.v.mode is apm.LAND
    assert s.texts[-1] == "GCS Failsafe"


def test_px4_auto_disarm_when_it_never_takes_off() -> None:
    s = Sim("px4", COM_DISARM_PRFLT=2.0)
    s.run(0.1)
    assert s.v.arm() == ACCEPTED
    s.run(1.9)
    assert s.v.armed
    s.run(0.2)
    assert not s.v.armed
    assert s.texts[-1] == "Disarmed by auto preflight disarming"


def test_ardupilot_land_disarms_a_second_after_touchdown() -> None:
    s = Sim("ardupilot")
    s.airborne()
    assert s.v.request_mode(apm.LAND) == ACCEPTED
    s.run(30.0, until=lambda s: s.body.truth().on_ground)
    t_down = s.clock.now()
    s.run(3.0, until=lambda s: not s.v.armed)
    assert s.clock.now() - t_down == pytest.approx(1.0, abs=0.05)
    assert s.texts[-1] == "Land complete, disarming"


def test_rtl_flies_home_then_lands() -> None:
    s = Sim("px4")
    s.airborne()
    home = np.array([-3.0, 1.0, 0.0])
    s.v.home_enu = home  # as if it had been armed there
    assert s.v.request_mode(px4.RTL) == ACCEPTED
    s.run(20.0, until=lambda s: s.v.mode is not px4.RTL)
    assert s.v.mode is px4.LAND
    assert np.linalg.norm(s.body.truth().position[:2] - home[:2]) < 0.3
    assert s.z > 1.0  # flew back at height, lands from there


def test_pilot_takeover_and_reboot() -> None:
    s = Sim("px4")
    s.airborne()
    s.v.pilot_takeover()
    assert s.v.rc_present
    assert s.v.mode is px4.POSCTL
    s.v.disarm(force=True)
    s.run(3.0, until=lambda s: s.body.truth().on_ground)
    s.v.reboot(1.0)
    assert s.v.reboot_count == 1
    assert s.v.rebooting()
    assert (s.v.armed, s.v.mode, s.v.estimate) == (False, px4.HOLD, None)
    assert s.v.arm(force=True) == ACCEPTED  # a command is still executed if it arrives ...
    s.v.disarm_now("test")
    s.run(0.5)
    assert not s.v.last_cmd.armed  # ... but while rebooting the motors stay off
    s.run(0.6)
    assert not s.v.rebooting()
    assert s.v.rc_present  # a fault condition, kept across the reboot


def test_battery_integrates_the_current_drawn() -> None:
    s = Sim("px4")
    s.airborne()
    used0 = s.v.battery_consumed_mah
    s.run(10.0)
    b = s.v.config.battery
    thrust = s.body.truth().thrust_n
    expected = (b.idle_current_a + b.amps_per_newton * thrust) * 10.0 / 3.6
    assert s.v.battery_consumed_mah - used0 == pytest.approx(expected, rel=0.02)
    assert s.v.battery_remaining() == pytest.approx(1 - s.v.battery_consumed_mah / b.capacity_mah)
    assert math.isfinite(s.v.battery_voltage())
