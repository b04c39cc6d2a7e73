"""Bad input never crashes the endpoint: random bytes, mutated packets, valid packets with
garbage field values (Hypothesis). Fed straight into handle_datagram (no sockets)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from flightapp.clock import ManualClock
from flightapp.sim.autopilot import AutopilotConfig, MockAutopilot
from flightapp.sim.autopilot.testing import links_for_tests
from flightapp.sim.free_vehicle import FreeVehicle

ENC = M.MAVLink(None, srcSystem=255, srcComponent=190)
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
u8 = st.integers(0, 255)


def make(flavour: str) -> MockAutopilot:
    ap = MockAutopilot(AutopilotConfig(flavour, links=links_for_tests()),  # type: ignore[arg-type]
                       FreeVehicle(), ManualClock())
    ap.attach_offline_links()
    return ap


APS = {"px4": make("px4"), "ardupilot": make("ardupilot")}

messages = st.one_of(
    st.builds(lambda c, t, p: ENC.command_long_encode(t, 1, c, 0, *p),
              st.sampled_from([400, 176, 21, 22, 20, 17, 511, 512, 520, 246, 185, 0, 65535]),
              st.sampled_from([0, 1, 2]), st.lists(floats, min_size=7, max_size=7)),
    st.builds(lambda c, p, x, y: ENC.command_int_encode(1, 1, 0, c, 0, 0, *p, x, y, p[0]),
              st.sampled_from([400, 176, 22, 511]), st.lists(floats, min_size=4, max_size=4),
              st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1)),
    st.builds(lambda m, q, r, t: ENC.set_attitude_target_encode(0, 1, 1, m, q, *r, t),
              u8, st.lists(floats, min_size=4, max_size=4),
              st.lists(floats, min_size=3, max_size=3), floats),
    st.builds(lambda m, f, v: ENC.set_position_target_local_ned_encode(0, 1, 1, f, m, *v),
              st.integers(0, 65535), st.sampled_from([1, 8, 0]),
              st.lists(floats, min_size=11, max_size=11)),
    st.builds(lambda n, v, t: ENC.param_set_encode(1, 1, n, v, t),
              st.sampled_from([b"COM_OF_LOSS_T", b"MAV_SYS_ID", b"GUID_OPTIONS", b"NOPE",
                               b"DISARM_DELAY", b"\xff\x00x"]), floats, u8),
    st.builds(lambda n, i: ENC.param_request_read_encode(1, 1, n, i),
              st.sampled_from([b"COM_OF_LOSS_T", b"", b"zz"]), st.integers(-32768, 32767)),
    st.builds(lambda p, a: ENC.vision_position_estimate_encode(0, *p, *a),
              st.lists(floats, min_size=3, max_size=3), st.lists(floats, min_size=3, max_size=3)),
    st.builds(lambda q, p: ENC.att_pos_mocap_encode(0, q, *p),
              st.lists(floats, min_size=4, max_size=4), st.lists(floats, min_size=3, max_size=3)),
    st.builds(lambda f, c, v: ENC.odometry_encode(0, f, c, *v[:3], v[3:7], *v[7:13],
                                                  [0.0] * 21, [0.0] * 21),
              u8, u8, st.lists(floats, min_size=13, max_size=13)),
    st.builds(lambda b, c: ENC.set_mode_encode(1, b, c), u8, st.integers(0, 2**32 - 1)),
    st.builds(lambda s, r, a, b: ENC.request_data_stream_encode(1, 1, s, r, a % 2), u8,
              st.integers(0, 65535), u8, u8),
)


def packed(msg: object) -> bytes:
    return bytes(msg.pack(ENC))  # type: ignore[attr-defined]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(flavour=st.sampled_from(["px4", "ardupilot"]), msg=messages,
       flips=st.lists(st.tuples(st.integers(0, 400), u8), max_size=4),
       cut=st.integers(0, 400), junk=st.binary(max_size=64))
def test_random_and_mutated_datagrams_never_crash(flavour: str, msg: object,
                                                  flips: list[tuple[int, int]], cut: int,
                                                  junk: bytes) -> None:
    ap = APS[flavour]
    data = bytearray(packed(msg))
    for variant in (bytes(data), bytes(data[:cut]), junk, bytes(data) + junk):
        ap.handle_datagram("api", variant, ("127.0.0.1", 5))
    for pos, val in flips:
        if data:
            data[pos % len(data)] = val
    ap.handle_datagram("gcs", bytes(data), ("127.0.0.1", 6))
    ap.control_step()
    assert ap.counters.handler_errors == 0
    assert np.all(np.isfinite(ap.last_cmd.attitude))
    assert 0.0 <= ap.last_cmd.throttle <= 1.0


def test_fuzz_reached_the_handlers() -> None:
    """The fuzz above is only meaningful if valid packets get through: check the counters."""
    ap = make("px4")
    ap.handle_datagram("api", packed(ENC.command_long_encode(1, 1, 31337, 0, *[0.0] * 7)),
                       ("127.0.0.1", 5))
    ap.handle_datagram("api", b"\xfe\x00garbage", ("127.0.0.1", 5))
    assert ap.counters.cmd_unsupported == 1
    assert ap.counters.rx_bad_data >= 1
