"""A scripted 40 s session with each flavour (signed), fed straight into the mock autopilot on a
ManualClock and a FreeVehicle (no sockets): vision with a gap, GCS heartbeats, the parameter
protocol, message intervals and requests, a refused and a good arming, take-off, attitude targets
(thrust-ignore, rate-only), offboard / guided entry and loss, position targets, link drop, refused
offboard, pilot takeover, RTL, land, disarm, reboot by command and by fault.

Everything it sends (every byte, in order), its actuator command every step, and its counters are
held to the values recorded when the autopilot was split into endpoint, vehicle and controllers
(issue 12): the old and the new code gave byte-identical traces. Regenerate only on purpose (a
behaviour change), with
    PYTHONPATH=$PWD python tests/sim/autopilot/test_session_fingerprint.py --write
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.clock import ManualClock
from flightapp.frames import enu_to_ned, euler_zyx_from_rot, rot_enu_flu_to_ned_frd
from flightapp.sim.autopilot import (
    AutopilotConfig,
    DropLink,
    MockAutopilot,
    PilotTakeover,
    Reboot,
    RefuseArming,
    RejectOffboard,
)
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.autopilot.transport import UdpLink
from flightapp.sim.free_vehicle import FreeVehicle, FreeVehicleParams

M = mavlink
DATA = Path(__file__).parent / "data" / "session_fingerprint.json"
KEY = bytes(range(32))
UNIX_TIME = 1.8e9  # signing timestamps are wall-clock time: fixed for the run
ADDR = ("127.0.0.1", 5)


class RecordingLink(UdpLink):
    """A link without a socket that records what is sent on it."""

    def __init__(self, link: UdpLink | object, out: list[tuple[str, str]]) -> None:
        assert isinstance(link, UdpLink)
        super().__init__(link.config, asyncio.Queue())  # receives nothing: fed by handle_datagram
        self._out = out

    def send(self, data: bytes) -> None:
        self._out.append((self.config.name, data.hex()))


def session(flavour: str) -> dict[str, Any]:
    clock = ManualClock()
    veh = FreeVehicle(FreeVehicleParams())
    params = (
        {"COM_FAIL_ACT_T": 1.0, "COM_OBL_RC_ACT": 4.0}
        if flavour == "px4"
        else {"GUID_TIMEOUT": 0.5, "FS_GCS_ENABLE": 5.0, "SYSID_MYGCS": 255.0}
    )
    cfg = AutopilotConfig(flavour, links=links_for_tests(), params=params, signing_key=KEY)  # type: ignore[arg-type]
    ap = MockAutopilot(cfg, veh, clock)
    sent: list[tuple[str, str]] = []
    ap.attach_offline_links()
    for ls in ap.endpoint.links.values():
        ls.link = RecordingLink(ls.link, sent)
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs.signing.secret_key = KEY
    gcs.signing.sign_outgoing = True
    gcs.signing.link_id = 0
    gcs.signing.timestamp = int((UNIX_TIME - 1420070400) * 1e5)

    def tx(link: str, msg: Any) -> None:
        ap.handle_datagram(link, bytes(msg.pack(gcs)), ADDR)

    def cmd(c: int, *p: float) -> None:
        tx("api", gcs.command_long_encode(1, 1, c, 0, *p, *[0.0] * (7 - len(p))))

    px4 = flavour == "px4"
    trace: list[list[Any]] = []
    dt = 0.01
    att_q = [math.cos(0.05), math.sin(0.05), 0.0, 0.0]
    for k in range(int(40 / dt)):
        t = k * dt
        tr = veh.truth()
        if k % 3 == 0 and not (20.0 < t < 21.5):  # vision at 33 Hz, with a 1.5 s gap
            p = enu_to_ned(tr.position)
            r, pi, y = euler_zyx_from_rot(rot_enu_flu_to_ned_frd(tr.attitude))
            tx(
                "vision",
                gcs.vision_position_estimate_encode(int(t * 1e6), *map(float, p), r, pi, y),
            )
        if k % 100 == 0 and t < 30:
            tx("gcs", gcs.heartbeat_encode(6, 8, 0, 0, 0))
        if k == 50:
            tx("api", gcs.param_request_list_encode(1, 1))
            tx("api", gcs.param_request_read_encode(1, 1, b"", 3))
            name, value = (b"MPC_LAND_SPEED", 0.9) if px4 else (b"LAND_SPEED", 60)
            tx("api", gcs.param_set_encode(1, 1, name, value, 9))
            cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000)
            cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            tx("gcs", gcs.request_data_stream_encode(1, 1, 0, 4, 1))
            tx("api", gcs.timesync_encode(0, 12345))
        if k == 80:
            ap.inject(RefuseArming("nope"))
            cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ap.clear_faults()
        if k == 100:
            if not px4:
                tx("api", gcs.set_mode_encode(1, 1, 4))  # GUIDED
            cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
            cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        if 600 <= k < 1200 and k % 2 == 0:  # attitude targets at 50 Hz
            mask = 7 if k < 1000 else 7 | 64
            thrust = 0.55 + 0.1 * math.sin(t)
            tx(
                "api",
                gcs.set_attitude_target_encode(int(t * 1e3), 1, 1, mask, att_q, 0, 0, 0, thrust),
            )
        if k == 620:
            if px4:
                cmd(M.MAV_CMD_DO_SET_MODE, 1, 6)  # OFFBOARD
            else:
                tx("api", gcs.set_mode_encode(1, 1, 20))  # GUIDED_NOGPS
        if 1100 <= k < 1150:  # rates only
            tx("api", gcs.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.1, 0, 0.2, 0.5))
        if k == 1300 and not px4:
            tx("api", gcs.set_mode_encode(1, 1, 4))
        if 1300 <= k < 1600 and k % 5 == 0:
            tx(
                "api",
                gcs.set_position_target_local_ned_encode(
                    0, 1, 1, 1, 0b0000_1111_1100_0000, 0.5, 0.3, -2.5, 0.1, 0, 0, 0, 0, 0, 0.3, 0
                ),
            )
        if k == 1310 and px4:
            cmd(M.MAV_CMD_DO_SET_MODE, 1, 6)
        if k == 1700:
            ap.inject(DropLink("both", duration_s=0.5))
        if k == 1800:
            ap.inject(RejectOffboard())
            cmd(M.MAV_CMD_DO_SET_MODE, 1, 6 if px4 else 20)
            ap.clear_faults()
            cmd(M.MAV_CMD_NAV_LOITER_UNLIM)
        if k == 1900:
            ap.inject(PilotTakeover())
        if k == 2300:
            cmd(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        if k == 2700:
            cmd(M.MAV_CMD_NAV_LAND)
        if k == 3400:
            cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            cmd(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        if k == 3700:
            ap.inject(Reboot(0.5))
        ap.control_step()
        if k % 5 == 0:  # telemetry, every streamable message on both links
            for mid in (0, 1, 147, 245, 30, 31, 32):
                for link in ("api", "gcs"):
                    ap.endpoint.send_message(link, mid)
        c = ap.last_cmd
        trace.append([int(c.armed), c.attitude.tobytes().hex(), repr(c.throttle), ap.mode.name])
        veh.step(dt / 2)
        veh.step(dt / 2)
        clock.advance(dt)
    modes: list[list[Any]] = []
    for row in trace:
        if not modes or modes[-1] != [row[3], row[0]]:
            modes.append([row[3], row[0]])
    digest = hashlib.sha256(json.dumps([sent, trace]).encode()).hexdigest()
    return {"sha256": digest, "sent": len(sent), "modes": modes, "counters": ap.counters.as_dict()}


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_session_unchanged(flavour: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(time, "time", lambda: UNIX_TIME)
    expected = json.loads(DATA.read_text())[flavour]
    got = session(flavour)
    # the readable parts first (they say what changed), then every byte
    assert got["modes"] == expected["modes"]
    assert got["counters"] == expected["counters"]
    assert got["sent"] == expected["sent"]
    assert got["sha256"] == expected["sha256"]


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/sim/autopilot/test_session_fingerprint.py --write")
    time.time = lambda: UNIX_TIME
    DATA.write_text(json.dumps({f: session(f) for f in ("px4", "ardupilot")}, indent=1) + "\n")
    print(f"wrote {DATA}")
