"""The autopilot-parameter policy (flightapp.safety.autopilot_params): limits and refusal words."""

from __future__ import annotations

import pytest

from flightapp.mavlink.modes import Flavour
from flightapp.safety import autopilot_params as AP

CTX = AP.ParamContext(max_setpoint_loss_s=1.0, own_system=245)


def _rule(name: str) -> AP.ParamRule:
    return next(r for r in AP.RULES if r.name == name)


@pytest.mark.parametrize(
    ("name", "value", "refusal"),
    [
        (
            "COM_OF_LOSS_T",
            2.5,
            "v: COM_OF_LOSS_T = 2.5 s > 1 s: the vehicle would follow a stale setpoint that long",
        ),
        (
            "COM_OBL_RC_ACT",
            0,
            "v: COM_OBL_RC_ACT = 0: offboard loss must Land (4) or hold Altitude (1); Position/Hold "
            "need the vision pose flightapp stops sending, Return drags the bar away",
        ),
        (
            "EKF2_EV_CTRL",
            3,
            "v: EKF2_EV_CTRL = 3: must fuse vision position and yaw (bits 0, 1, 3 = 11)",
        ),
        (
            "GUID_TIMEOUT",
            3.0,
            "v: GUID_TIMEOUT = 3 s > 1 s: the vehicle would follow a stale attitude that long",
        ),
        (
            "FS_GCS_ENABLE",
            0,
            "v: FS_GCS_ENABLE = 0: must be 5 (Land), or the vehicle hovers on when flightapp stops",
        ),
        (
            "SYSID_MYGCS",
            255,
            "v: SYSID_MYGCS = 255: the GCS failsafe must watch flightapp's system id 245",
        ),
        ("FS_GCS_TIMEOUT", 6.0, "v: FS_GCS_TIMEOUT = 6 s > 5 s"),
        (
            "GUID_OPTIONS",
            0,
            "v: GUID_OPTIONS=0 reads thrust as a climb rate; set bit 3 (thrust as thrust)",
        ),
    ],
)
def test_each_refusal_names_the_vehicle_the_parameter_and_the_limit(
    name: str, value: float, refusal: str
) -> None:
    assert AP.judge("v", _rule(name), value, CTX) == refusal


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("COM_OF_LOSS_T", 1.0),
        ("COM_OBL_RC_ACT", 1),
        ("COM_OBL_RC_ACT", 4),
        ("EKF2_EV_CTRL", 11),
        ("EKF2_EV_CTRL", 15),
        ("GUID_TIMEOUT", 1.0),
        ("FS_GCS_ENABLE", 5),
        ("SYSID_MYGCS", 245),
        ("FS_GCS_TIMEOUT", 5.0),
        ("GUID_OPTIONS", 8),
        ("GUID_OPTIONS", 9),
    ],
)
def test_values_within_the_limits_pass(name: str, value: float) -> None:
    assert AP.judge("v", _rule(name), value, CTX) is None


def test_a_parameter_that_could_not_be_read_is_a_refusal() -> None:
    assert AP.judge("v", _rule("GUID_TIMEOUT"), None, CTX) == "v: GUID_TIMEOUT could not be read"


def test_the_order_is_the_preflights() -> None:
    assert [r.name for r in AP.rules(Flavour.PX4)] == [
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "EKF2_EV_CTRL",
    ]
    assert [r.name for r in AP.rules(Flavour.ARDUPILOT)] == [
        "GUID_TIMEOUT",
        "FS_GCS_ENABLE",
        "SYSID_MYGCS",
        "FS_GCS_TIMEOUT",
        "GUID_OPTIONS",
    ]


@pytest.mark.parametrize("flavour", list(Flavour))
def test_the_field_kit_values_pass_the_policy(flavour: Flavour) -> None:
    kit = AP.field_kit_values(flavour)
    assert kit  # each flavour sets something
    for r in AP.rules(flavour):
        if r.name in kit:
            assert AP.judge("v", r, kit[r.name], CTX) is None, r.name


def test_the_field_kit_values() -> None:
    assert AP.field_kit_values("px4") == {"COM_OBL_RC_ACT": 4.0}
    assert AP.field_kit_values("ardupilot") == {
        "GUID_TIMEOUT": 0.5,
        "FS_GCS_ENABLE": 5.0,
        "SYSID_MYGCS": 245.0,
        "GUID_OPTIONS": 8.0,
    }
