"""The link bandwidth budget: frame sizes from pymavlink's encoders, refused at load with figures."""

from __future__ import annotations

import json

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightapp.config import ConfigError, load_mission
from flightapp.config.linkbudget import link_budgets
from flightapp.mavlink.budget import MESSAGES, SIGNATURE_BYTES, frame_bytes, mission_flows
from flightapp.safety.bandwidth import Direction, LinkBudget
from tests.config.helpers import PAPER_MISSION


def _encoder(signed: bool) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1
    return mav


@pytest.mark.parametrize("signed", [False, True])
def test_frame_sizes_are_the_encoders(signed: bool) -> None:
    """The sizes the budget uses are what pymavlink's encoder puts on the wire for a full payload
    (the last field non-zero, so nothing is trimmed)."""
    mav = _encoder(signed)
    sat = mav.set_attitude_target_encode(123, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    assert len(sat.pack(mav)) == frame_bytes(mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, signed)
    vis = mav.vision_position_estimate_encode(1, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3, [0.1] * 21, 1)
    assert len(vis.pack(mav)) == frame_bytes(mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, signed)
    hb = mav.heartbeat_encode(6, 8, 0, 0, 4)
    assert len(hb.pack(mav)) == frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT, signed)


def test_message_table_is_pymavlinks() -> None:
    for msg_id, (name, payload) in MESSAGES.items():
        cls = mavlink.mavlink_map[msg_id]
        assert cls.msgname == name
        assert cls.unpacker.size == payload


def test_signing_adds_13_bytes() -> None:
    for msg_id in (mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_ATTITUDE):
        assert frame_bytes(msg_id, True) - frame_bytes(msg_id, False) == SIGNATURE_BYTES == 13


def test_budget_arithmetic() -> None:
    flows = mission_flows(100.0, signed=False)
    b = LinkBudget("v", "serial:///dev/x:57600", 5760.0, "57600 baud / 10", 0.8, flows)
    sat = next(f for f in flows if f.name == "SET_ATTITUDE_TARGET")
    assert sat.bytes_per_s == 100.0 * frame_bytes(mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, False)
    up = sum(f.rate_hz * f.frame_bytes for f in flows if f.direction is Direction.UP)
    assert b.need(Direction.UP) == pytest.approx(up)
    assert b.share(Direction.UP) == pytest.approx(up / 5760.0)
    assert b.problems()
    assert "uplink" in b.problems()[0]
    unlimited = LinkBudget("v", "udpin://:1", None, "none", 0.8, flows)
    assert not unlimited.checked
    assert unlimited.problems() == []


def test_vision_never_outpaces_the_mocap() -> None:
    vis = [f for f in mission_flows(10.0, signed=False) if f.name == "VISION_POSITION_ESTIMATE"]
    assert vis[0].rate_hz == 10.0



def test_57600_baud_refused_for_the_paper_mission() -> None:
    with pytest.raises(ConfigError) as err:
        load_mission(PAPER_MISSION, ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:57600"])
    text = err.value.format()
    assert "vehicles[1].link.url" in text
    assert "vehicle tarot" in text
    assert "uplink needs" in text
    assert "5760 B/s (57600 baud / 10)" in text
    assert "80 %" in text


@pytest.mark.parametrize(
    "overrides",
    [
        ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:57600", "mocap.rate_hz=10.0"],
        ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:115200"],
        # a radio's configured figure overrides the baud rate's
        ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:57600",
         "vehicles.tarot.link.capacity_bytes_per_s=20000.0"],
    ],
)
def test_a_rate_that_fits_is_accepted(overrides: list[str]) -> None:
    m = load_mission(PAPER_MISSION, overrides)
    b = link_budgets(m.config)[1]
    assert b.checked
    assert b.problems() == []
    share = b.share(Direction.UP)
    assert share is not None
    assert share <= 0.8


def test_configured_share_and_capacity_refuse_a_network_link() -> None:
    with pytest.raises(ConfigError, match=r"link\.capacity_bytes_per_s"):
        load_mission(PAPER_MISSION, ["vehicles.tarot.link.capacity_bytes_per_s=5000.0"])
    with pytest.raises(ConfigError, match="over the 50 % allowed"):
        load_mission(
            PAPER_MISSION,
            ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:115200",
             "vehicles.tarot.link.max_link_share=0.5"],
        )


def test_check_shows_the_budgets(capsys: pytest.CaptureFixture[str]) -> None:
    from flightapp.cli import main

    url = "vehicles.tarot.link.url=serial:///dev/ttyUSB0:115200"
    assert main(["check", str(PAPER_MISSION), "--json", "--set", url]) == 0
    links = json.loads(capsys.readouterr().out)["links"]
    astec, tarot = links
    assert astec["vehicle"] == "astec"
    assert not astec["checked"]
    assert tarot["capacity_bytes_per_s"] == 11520.0
    assert tarot["fits"]
    up = sum(f["rate_hz"] * f["frame_bytes"] for f in tarot["flows"] if f["direction"] == "up")
    assert tarot["uplink_bytes_per_s"] == pytest.approx(up)
    assert main(["check", str(PAPER_MISSION), "--set", url]) == 0
    text = capsys.readouterr().out
    assert "Link budgets" in text
    assert "fits 80 %" in text


def test_check_refuses_an_overloaded_link(capsys: pytest.CaptureFixture[str]) -> None:
    from flightapp.cli import main

    url = "vehicles.tarot.link.url=serial:///dev/ttyUSB0:57600"
    assert main(["check", str(PAPER_MISSION), "--set", url]) == 2
    assert "uplink needs" in capsys.readouterr().err


def test_preflight_check_has_value_and_limit() -> None:
    from flightapp.safety.bandwidth import check_budget

    m = load_mission(PAPER_MISSION, ["vehicles.tarot.link.url=serial:///dev/ttyUSB0:115200"])
    astec, tarot = (check_budget(b) for b in link_budgets(m.config))
    assert astec.passed
    assert astec.value is None
    assert "not checked" in astec.message
    assert tarot.passed
    assert tarot.value == pytest.approx((100 * 51 + 30 * 129 + 21) / 11520.0)  # frames of 51, 129, 21 B
    assert tarot.limit == 0.8
    over = LinkBudget("v", "u", 5760.0, "57600 baud / 10", 0.8, mission_flows(100.0, False))
    r = check_budget(over)
    assert not r.passed
    assert "uplink needs 8991 B/s" in r.message
