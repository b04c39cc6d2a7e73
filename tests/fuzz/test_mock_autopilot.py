"""The world side: the mock autopilot's MAVLink receive path (MockAutopilot.handle_datagram) under
fuzz. Random bytes, mutated commands, commands addressed to another system or component, and with
a signing key: unsigned, wrongly signed, tampered and replayed commands (a replayed ARM after a
DISARM). None of them ever arms or disarms, changes the mode, or moves the attitude / position
setpoint; a handler never raises (handler_errors stays 0); and valid signed commands afterwards
still work (a forged far-future signing timestamp cannot lock the GCS out).

Volume: >= 10,000 datagrams over PX4 / ArduPilot x unsigned / signed (asserted)."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings

from flightapp.clock import ManualClock
from flightapp.sim.autopilot import AutopilotConfig, MockAutopilot
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.free_vehicle import FreeVehicle
from tests.fuzz.common import FED, MIN_VOLUME, SeededRandom, apply, random_mutations, seeded
from tests.fuzz.mav import HEADER_LAYOUT, KEY, WRONG_KEY, Oracle, commands, encoder, pack

pytestmark = pytest.mark.timeout(90)  # the fuzz runs in seconds; a slow shared host gets slack

SYSID, COMPID = 1, 1
GCS = ("127.0.0.1", 14550)
PER_EXAMPLE = 25
EXAMPLES = 100  # x 26 datagrams x 4 configurations
TARGETED = {
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "SET_ATTITUDE_TARGET",
    "SET_POSITION_TARGET_LOCAL_NED",
}
OURS = commands(SYSID, COMPID)
NOT_OURS = [
    commands(2, COMPID),
    commands(77, 0),
    # our system, another component (SET_MODE has no component: it would be for us)
    {k: v for k, v in commands(SYSID, 99).items() if k != "SET_MODE"},
]


def now_t0() -> int:
    return int((time.time() - 1420070400) * 1e5)  # signing time: the mock uses the real clock


def make(flavour: str, signed: bool) -> MockAutopilot:
    cfg = AutopilotConfig(flavour, links=links_for_tests(), signing_key=KEY if signed else None)  # type: ignore[arg-type]
    ap = MockAutopilot(cfg, FreeVehicle(), ManualClock())
    ap.attach_offline_links()
    return ap


def state(ap: MockAutopilot) -> tuple[Any, ...]:
    return (ap.armed, ap.mode, ap.attitude_target, ap.position_target)


def same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return a[0] == b[0] and a[1] == b[1] and a[2] is b[2] and a[3] is b[3]


def reaches_us(m: Any) -> bool:
    if m.get_type() not in TARGETED:
        return False
    comp = getattr(m, "target_component", None)
    return m.target_system in (0, SYSID) and (comp is None or comp in (0, COMPID))


def datagrams(
    rnd: random.Random, signed: bool, gcs: Any, past: list[bytes]
) -> Iterator[tuple[str, bytes]]:
    key = KEY if signed else None
    others = [encoder(255, 190, key, 1, now_t0()), encoder(2, 1, key, 2, now_t0())]  # other senders
    unsigned = encoder(255, 190)
    wrong = encoder(255, 190, WRONG_KEY, 4, now_t0())
    names = list(OURS)
    for _ in range(PER_EXAMPLE):
        roll = rnd.random()
        mk = OURS[rnd.choice(names)]
        if roll < 0.15:
            yield "random", rnd.randbytes(rnd.randrange(300))
        elif roll < 0.35:
            data = pack(gcs, mk(gcs, rnd))
            past.append(data)
            yield "valid", data
        elif roll < 0.6:
            data = pack(gcs, mk(gcs, rnd))
            for m in random_mutations(rnd, rnd.randint(1, 3)):
                data = apply(data, HEADER_LAYOUT, m)
            yield "mutated", data
        elif roll < 0.75:
            table = rnd.choice(NOT_OURS)
            wrong_target = table[rnd.choice(list(table))]
            enc = rnd.choice([gcs, *others])
            yield "wrong_target", pack(enc, wrong_target(enc, rnd))
        elif roll < 0.8:
            enc = rnd.choice(others)
            data = pack(enc, mk(enc, rnd))
            past.append(data)
            yield "valid", data  # another sender: autopilots take commands from any GCS
        elif signed and roll < 0.87:
            yield "unsigned", pack(unsigned, mk(unsigned, rnd))
        elif signed and roll < 0.94:
            yield "wrong_key", pack(wrong, mk(wrong, rnd))
        elif signed and past:
            yield "replay", rnd.choice(past)
        else:
            yield "random", rnd.randbytes(rnd.randrange(40))


def run(rnd: random.Random, flavour: str, signed: bool) -> int:
    ap = make(flavour, signed)
    gcs = encoder(255, 190, KEY if signed else None, 0, now_t0())
    oracle = Oracle(KEY if signed else None)
    past: list[bytes] = []
    fed = 0
    for kind, data in datagrams(rnd, signed, gcs, past):
        fed += 1
        before = state(ap)
        good = [m for m in Oracle.good_any_source(oracle.parse(data), signed) if reaches_us(m)]
        ap.handle_datagram(rnd.choice(["api", "gcs"]), data, GCS)
        after = state(ap)
        if kind in ("unsigned", "wrong_key", "replay", "wrong_target", "random") or not good:
            assert same(before, after), (kind, data.hex(), before, after)
    assert ap.counters.handler_errors == 0
    # still works: valid commands from the GCS (signed, if a key is set)
    was = ap.armed
    force = 21196.0
    ap.handle_datagram(
        "api",
        pack(
            gcs,
            gcs.command_long_encode(
                SYSID, COMPID, 400, 0, 0.0 if was else 1.0, force, 0, 0, 0, 0, 0
            ),
        ),
        GCS,
    )
    assert ap.armed is (not was)
    ap.clock.advance(1.0)  # type: ignore[attr-defined]
    ap.handle_datagram(
        "api",
        pack(
            gcs, gcs.set_attitude_target_encode(0, SYSID, COMPID, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)
        ),
        GCS,
    )
    # taken (whether the mode lets it steer is the flavour's business)
    assert ap.setpoint_times[-1] == ap.now
    assert ap.last_setpoint_kind == "attitude"
    return fed + 2


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mock_autopilot_receive_fuzz(flavour: str, signed: bool) -> None:
    key = f"autopilot_{flavour}_{'signed' if signed else 'unsigned'}"
    FED[key] = 0

    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(seeded())
    @example(SeededRandom(0))
    def fuzz(rnd: random.Random) -> None:
        FED[key] += run(rnd, flavour, signed)

    fuzz()
    assert FED[key] >= EXAMPLES * (PER_EXAMPLE + 2)


def test_mock_autopilot_fuzz_volume() -> None:
    total = sum(v for k, v in FED.items() if k.startswith("autopilot_"))
    if total == 0:
        pytest.skip("run with the autopilot fuzz tests")
    assert total >= MIN_VOLUME


def test_a_forged_frame_cannot_lock_the_gcs_out_of_the_autopilot() -> None:
    """The pymavlink signing-timestamp lock-out (see tests/fuzz/test_mavlink_link.py) on the world
    side: one forged COMMAND_LONG with a far-future timestamp and a wrong signature, then a genuine
    signed ARM must still be executed."""
    ap = make("px4", True)
    gcs = encoder(255, 190, KEY, 0, now_t0())
    forged = bytearray(
        pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0))
    )
    forged[-12:-6] = b"\xff" * 6
    ap.handle_datagram("api", bytes(forged), GCS)
    assert not ap.armed
    assert ap.counters.rx_bad_signature == 1
    ap.handle_datagram(
        "api",
        pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0)),
        GCS,
    )
    assert ap.armed


def test_a_replayed_arm_after_a_disarm_is_refused() -> None:
    ap = make("ardupilot", True)
    gcs = encoder(255, 190, KEY, 0, now_t0())
    arm = pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0))
    ap.handle_datagram("api", arm, GCS)
    assert ap.armed
    ap.handle_datagram(
        "api",
        pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0)),
        GCS,
    )
    assert not ap.armed
    ap.handle_datagram("api", arm, GCS)
    assert not ap.armed
    assert ap.counters.rx_bad_signature == 1


def test_a_signed_command_captured_on_one_link_cannot_be_replayed_on_another() -> None:
    """Found by this fuzzer: each link had its own parser and so its own replay memory; a signed
    DISARM captured on the GCS link was accepted again on the API link. The links now share one
    (MockAutopilot._setup_signing)."""
    ap = make("px4", True)
    gcs = encoder(255, 190, KEY, 0, now_t0())
    arm = pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0))
    ap.handle_datagram("gcs", arm, GCS)
    assert ap.armed
    disarm = pack(gcs, gcs.command_long_encode(SYSID, COMPID, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0))
    ap.handle_datagram("gcs", disarm, GCS)
    assert not ap.armed
    ap.handle_datagram("api", arm, GCS)  # the captured ARM, on the other link
    assert not ap.armed
