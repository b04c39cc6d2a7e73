"""Protocol decoders (QTM RT, NatNet, Vicon Tracker UDP), frame conventions, the receiver's
ordering rules and the adapter factory. Strictness: malformed input raises ProtocolError only."""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightapp.clock import WallClock
from flightapp.config.loader import load_mission
from flightapp.mocap import natnet, qualisys, vicon
from flightapp.mocap.adapters import MocapConfigError, convention_of, make_mocap_source
from flightapp.mocap.conventions import (
    Y_UP,
    ConventionError,
    SourceConvention,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    matrix_to_quat,
    quat_to_matrix,
)
from flightapp.mocap.receiver import BodyMap, MocapReceiver, ProtocolError
from flightapp.mocap.wire import MocapFrame, RigidBodyPose
from tests.mocap.waiting import wait_for

MM = SourceConvention(unit="mm")
YUP = SourceConvention(Y_UP, "m")
NAMES = ("bar", "astec", "tarot")
Q = (math.cos(0.3), 0.0, math.sin(0.3) * 0.6, math.sin(0.3) * 0.8)


# ---------------------------------------------------------------- conventions
def test_y_up_convention_maps_up_to_z_and_keeps_handedness() -> None:
    assert YUP.position_to_world((1.0, 2.0, 3.0)) == (1.0, -3.0, 2.0)
    assert YUP.right_handed
    assert "y-up right-handed" in YUP.describe()
    # a body lying flat in a y-up system (identity there) is level in ENU too
    assert np.allclose(quat_to_matrix(YUP.quaternion_to_world((1.0, 0.0, 0.0, 0.0))), np.eye(3))
    # yaw about the source's up axis (y) becomes yaw about world z
    yaw = 0.4
    q_src = (math.cos(yaw / 2), 0.0, math.sin(yaw / 2), 0.0)
    w = YUP.quaternion_to_world(q_src)
    assert w == pytest.approx((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), abs=1e-12)


def test_conventions_round_trip_including_left_handed() -> None:
    for conv in (
        MM,
        YUP,
        SourceConvention(("y", "x", "z"), "mm"),
        SourceConvention(("-x", "z", "y")),
    ):
        p = (0.3, -1.2, 2.5)
        assert conv.position_to_world(conv.position_from_world(p)) == pytest.approx(p)
        q = conv.quaternion_to_world(conv.quaternion_from_world(Q))
        assert abs(float(np.dot(q, Q))) == pytest.approx(1.0, abs=1e-12)
    left = SourceConvention(("y", "x", "z"))
    assert not left.right_handed
    assert "LEFT-handed" in left.describe()
    r = quat_to_matrix(left.quaternion_to_world(Q))
    assert np.linalg.det(np.asarray(r)) == pytest.approx(1.0)


@pytest.mark.parametrize("axes", [("x", "x", "z"), ("x", "y"), ("x", "y", "w")])
def test_bad_axes_are_refused(axes: tuple[str, ...]) -> None:
    with pytest.raises(ConventionError):
        SourceConvention(axes)  # type: ignore[arg-type]


def test_vicon_euler_xyz_matches_the_sdk_definition() -> None:
    rx, ry, rz = 0.3, -0.5, 1.1
    r = np.asarray(euler_xyz_to_matrix(rx, ry, rz))

    def rot(axis: int, a: float) -> np.ndarray:  # right-hand rotation about a coordinate axis
        c, s = math.cos(a), math.sin(a)
        m = np.eye(3)
        i, j = (axis + 1) % 3, (axis + 2) % 3
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    assert np.allclose(r, rot(0, rx) @ rot(1, ry) @ rot(2, rz))
    # the SDK's MatrixToEulerXYZ: ry = asin(M[0][2]), rx = atan2(-M[1][2], M[2][2]), rz = atan2(-M[0][1], M[0][0])
    assert (
        math.asin(r[0, 2]),
        math.atan2(-r[1, 2], r[2, 2]),
        math.atan2(-r[0, 1], r[0, 0]),
    ) == pytest.approx((ry, rx, rz))
    assert matrix_to_euler_xyz(euler_xyz_to_matrix(rx, ry, rz)) == pytest.approx((rx, ry, rz))


# ---------------------------------------------------------------- QTM RT
def _qtm(bodies: list[tuple[tuple[float, float, float], object] | None], fnum: int = 7) -> bytes:
    return qualisys.encode_6d_packet(fnum, 123456, bodies)  # type: ignore[arg-type]


def test_qtm_data_packet_decodes_mm_z_up_and_nan_is_not_tracked() -> None:
    r = quat_to_matrix(Q)
    pkt = _qtm([((250.0, -400.0, 900.0), r), None, ((0.0, 0.0, 1.0), r)])
    size, ptype = qualisys.decode_packet_header(pkt[:8])
    assert (size, ptype) == (len(pkt), qualisys.PacketType.DATA)
    f = qualisys.decode_data_payload(pkt[8:], NAMES, MM)
    assert (f.frame_number, f.timestamp_us, f.latency_us) == (7, 123456, 0)
    assert f.bodies[0].position == pytest.approx((0.25, -0.4, 0.9), abs=1e-6)
    assert abs(float(np.dot(f.bodies[0].quaternion, Q))) == pytest.approx(1.0, abs=1e-6)
    assert not f.bodies[1].valid
    assert f.bodies[2].valid


def test_qtm_parameters_xml_round_trip() -> None:
    assert qualisys.body_names_from_xml(qualisys.parameters_xml(NAMES)) == NAMES
    with pytest.raises(ProtocolError):
        qualisys.body_names_from_xml("<QTM_Parameters_Ver_1.25/>")
    with pytest.raises(ProtocolError):
        qualisys.body_names_from_xml("<not xml")


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:-4], "bad_length"),
        (lambda b: b + b"\x00", "bad_length"),
        (lambda b: b[:12], "too_short"),
        (lambda b: b[:12] + struct.pack("<I", 2) + b[16:], "bad_length"),  # component count
        (lambda b: b[:16] + struct.pack("<I", 9) + b[20:], "bad_length"),  # component size
        (lambda b: b[:24] + struct.pack("<I", 2) + b[28:], "bad_length"),  # 6D body count
    ],
)
def test_qtm_malformed_packets_are_rejected(mutate: object, reason: str) -> None:
    r = quat_to_matrix(Q)
    good = _qtm([((1.0, 2.0, 3.0), r)] * 3)[8:]
    assert callable(mutate)
    with pytest.raises(ProtocolError) as e:
        qualisys.decode_data_payload(mutate(good), NAMES, MM)
    assert e.value.reason == reason


def test_qtm_not_a_rotation_and_count_mismatch_are_rejected() -> None:
    skew = ((1.0, 0.2, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    with pytest.raises(ProtocolError, match="bad_rotation"):
        qualisys.decode_data_payload(_qtm([((0, 0, 0), skew)] * 3)[8:], NAMES, MM)
    with pytest.raises(ProtocolError, match="body_count"):
        qualisys.decode_data_payload(_qtm([((0, 0, 0), quat_to_matrix(Q))] * 2)[8:], NAMES, MM)
    inf = float("inf")
    with pytest.raises(ProtocolError, match="non_finite"):
        qualisys.decode_data_payload(_qtm([((inf, 0, 0), quat_to_matrix(Q))] * 3)[8:], NAMES, MM)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 199), st.integers(0, 255))
def test_qtm_decoder_fuzz(noise: bytes, at: int, byte: int) -> None:
    good = bytearray(_qtm([((1.0, 2.0, 3.0), quat_to_matrix(Q))] * 3)[8:])
    good[at % len(good)] = byte
    for data in (noise, bytes(good), bytes(good[: at % len(good)])):
        with contextlib.suppress(ProtocolError):
            qualisys.decode_data_payload(data, NAMES, MM)


# ---------------------------------------------------------------- NatNet
def _nn_frame(version: tuple[int, int], fnum: int = 5, valid: bool = True) -> bytes:
    bodies = [
        natnet.NatNetBody(1, (0.25, 0.9, 0.4), (0.0, 0.0, 0.0, 1.0), valid),
        natnet.NatNetBody(2, (1.0, 2.0, -0.2), (0.0, math.sin(0.2), 0.0, math.cos(0.2)), True),
    ]
    return natnet.encode_frame(fnum, bodies, version, 12.5, 10_000_000, 0.004)


def _nn_decoder(version: tuple[int, int]) -> natnet.NatNetDecoder:
    d = natnet.NatNetDecoder(YUP)
    info = natnet.ServerInfo(
        "Motive", (3, 1, 0, 0), (*version, 0, 0), 10_000_000, 1511, False, "0.0.0.0"
    )
    assert d(natnet.encode_server_info(info)) is None
    assert d(natnet.encode_modeldef([(1, "bar"), (2, "astec")], version)) is None
    return d


@pytest.mark.parametrize("version", natnet.SUPPORTED)
def test_natnet_frame_decodes_y_up_with_names_time_and_latency(version: tuple[int, int]) -> None:
    d = _nn_decoder(version)
    f = d(_nn_frame(version))
    assert f is not None
    assert d.names == {1: "bar", 2: "astec"}
    bar, astec = f.bodies
    assert bar.name == "bar"
    assert bar.position == pytest.approx((0.25, -0.4, 0.9), abs=1e-6)
    assert astec.position == pytest.approx((1.0, 0.2, 2.0), abs=1e-6)
    # rotation about the source's y (up) axis = yaw about world z
    assert astec.quaternion == pytest.approx((math.cos(0.2), 0.0, 0.0, math.sin(0.2)), abs=1e-6)
    assert f.timestamp_us == 12_500_000
    assert f.latency_us == 4000


def test_natnet_strictness() -> None:
    v = (4, 1)
    with pytest.raises(ProtocolError, match="no_server_info"):
        natnet.NatNetDecoder(YUP)(_nn_frame(v))
    d = _nn_decoder(v)
    good = _nn_frame(v)
    with pytest.raises(ProtocolError, match="bad_length"):
        d(good[:-3])  # header size disagrees with the datagram
    truncated = good[:40]
    with pytest.raises(ProtocolError):
        d(struct.pack("<HH", 7, len(truncated) - 4) + truncated[4:])
    with pytest.raises(ProtocolError, match="bad_message_id"):
        d(struct.pack("<HH", 77, 0))
    f = d(_nn_frame(v, valid=False))
    assert f is not None
    assert not f.bodies[0].valid
    # a tracked body with a non-unit quaternion
    bad = natnet.encode_frame(
        1, [natnet.NatNetBody(1, (0, 0, 0), (0.0, 0.0, 0.0, 2.0), True)], v, 0.0, 1, 0.0
    )
    with pytest.raises(ProtocolError, match="bad_quaternion"):
        d(bad)


@settings(max_examples=300, deadline=None)
@given(
    st.binary(max_size=300),
    st.integers(0, 999),
    st.integers(0, 255),
    st.sampled_from(natnet.SUPPORTED),
)
def test_natnet_decoder_fuzz(noise: bytes, at: int, byte: int, version: tuple[int, int]) -> None:
    d = _nn_decoder(version)
    good = bytearray(_nn_frame(version))
    good[4 + at % (len(good) - 4)] = byte
    for data in (noise, bytes(good), bytes(good[: at % len(good)])):
        with contextlib.suppress(ProtocolError):
            d(data)


# ---------------------------------------------------------------- Vicon Tracker UDP
def test_vicon_packet_decodes_and_zero_pose_is_not_tracked() -> None:
    r = quat_to_matrix(Q)
    pkt = vicon.encode_packet(42, [("bar", (250.0, -400.0, 900.0), r), ("astec", (0, 0, 0), None)])
    assert len(pkt) == 5 + 2 * 75
    f = vicon.ViconTrackerDecoder(MM, 200.0)(pkt)
    assert f is not None
    assert f.frame_number == 42
    assert f.timestamp_us == 210_000
    assert f.bodies[0].position == pytest.approx((0.25, -0.4, 0.9))
    assert abs(float(np.dot(f.bodies[0].quaternion, Q))) == pytest.approx(1.0, abs=1e-12)
    assert not f.bodies[1].valid


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"\x01\x00", "too_short"),
        (struct.pack("<IB", 1, 1) + struct.pack("<BH", 0, 60) + b"\x00" * 60, "bad_item_size"),
        (
            struct.pack("<IB", 1, 2) + struct.pack("<BH", 0, 72) + b"a\x00" + b"\x00" * 70,
            "truncated",
        ),
        (struct.pack("<IB", 1, 0) + b"\x00", "bad_length"),
        (
            struct.pack("<IB", 1, 1) + struct.pack("<BH", 0, 72) + b"a" * 24 + b"\x00" * 48,
            "bad_name",
        ),
    ],
)
def test_vicon_malformed_packets_are_rejected(data: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError) as e:
        vicon.ViconTrackerDecoder()(data)
    assert e.value.reason == reason


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 999), st.integers(0, 255))
def test_vicon_decoder_fuzz(noise: bytes, at: int, byte: int) -> None:
    good = bytearray(vicon.encode_packet(3, [("bar", (1.0, 2.0, 3.0), quat_to_matrix(Q))] * 1))
    good[at % len(good)] = byte
    for data in (noise, bytes(good), bytes(good[: at % len(good)])):
        with contextlib.suppress(ProtocolError):
            vicon.ViconTrackerDecoder()(data)


# ---------------------------------------------------------------- receiver ordering, via datagrams
def _vicon_dgram(fnum: int, names: tuple[str, ...] = NAMES) -> bytes:
    return vicon.encode_packet(fnum, [(n, (1.0, 2.0, 3.0), quat_to_matrix(Q)) for n in names])


def _rx() -> MocapReceiver:
    rx = MocapReceiver(
        BodyMap("bar", ("astec", "tarot")), WallClock(), decoder=vicon.ViconTrackerDecoder()
    )
    rx.partial_frames = True
    return rx


def test_out_of_order_duplicate_and_malformed_are_counted_never_raised() -> None:
    rx = _rx()
    addr = ("127.0.0.1", 1)
    for k in (10, 12, 11, 12, 13):
        rx.datagram_received(_vicon_dgram(k), addr)
    rx.datagram_received(b"\x00\x01", addr)
    rx.datagram_received(_vicon_dgram(14)[:-5], addr)
    c = rx.counters
    assert (c.accepted, c.stale, c.missed) == (3, 2, 1)
    assert c.rejected == {"too_short": 1, "truncated": 1}
    # a source restart (frame numbers start again) is accepted, not stale forever
    rx.datagram_received(_vicon_dgram(5000), addr)
    rx.datagram_received(_vicon_dgram(1), addr)
    assert c.restarts == 1
    assert c.accepted == 5
    obs = rx.slot.peek()
    assert obs is not None
    assert obs.frame_number == 1
    assert obs.bar is not None


def test_split_frame_is_merged_and_ids_select_bodies() -> None:
    rx = _rx()
    addr = ("127.0.0.1", 1)
    rx.datagram_received(_vicon_dgram(5, ("bar",)), addr)
    rx.datagram_received(_vicon_dgram(5, ("astec", "tarot")), addr)
    obs = rx.slot.peek()
    assert obs is not None
    assert obs.bar is not None
    assert None not in obs.vehicles
    assert rx.counters.merged == 1
    assert rx.counters.accepted == 1
    # '#N' picks NatNet rigid-body id N
    rx2 = MocapReceiver(BodyMap("#1", ("#2", "#3")), WallClock())
    f = MocapFrame(
        1,
        0,
        0,
        tuple(RigidBodyPose(i, "", (0.0, 0.0, float(i)), (1.0, 0.0, 0.0, 0.0)) for i in (1, 2, 3)),
    )
    rx2.accept(f)
    o = rx2.slot.peek()
    assert o is not None
    assert o.vehicles[1] is not None
    assert float(o.vehicles[1].position[2]) == 3.0


# ---------------------------------------------------------------- the factory
PAPER = "missions/paper_experiment.yaml"


def test_factory_defaults_per_system() -> None:
    m = load_mission(PAPER)
    src = make_mocap_source(m, WallClock(), sim=True, port=0)
    assert src.protocol.startswith("flightapp SITL")
    with pytest.raises(MocapConfigError, match="host"):
        make_mocap_source(m, WallClock())  # qualisys without a host
    q = make_mocap_source(load_mission(PAPER, ["mocap.host=10.0.0.5"]), WallClock())
    assert q.listen is None
    assert "tcp 10.0.0.5:22223" in q.describe[0]
    assert "z-up" in q.describe[1]
    o = make_mocap_source(
        load_mission(PAPER, ["mocap.system=optitrack", "mocap.host=10.0.0.6"]), WallClock()
    )
    assert "multicast 239.255.42.99:1511" in o.describe[0]
    assert "y-up" in o.describe[1]
    v = make_mocap_source(load_mission(PAPER, ["mocap.system=vicon"]), WallClock())
    assert v.listen == ("0.0.0.0", 51001)
    assert v.receiver.partial_frames
    mcfg = load_mission(
        PAPER, ["mocap.system=vicon", "mocap.unit=m", "mocap.axes=[y, -x, z]"]
    ).config.mocap
    assert mcfg is not None
    conv = convention_of(mcfg)
    assert conv is not None
    assert conv.unit == "m"
    assert conv.axes == ("y", "-x", "z")


@pytest.mark.asyncio
async def test_factory_qtm_source_streams_from_the_emulator() -> None:
    from flightapp.sim.mocap_servers import QtmServer

    server = QtmServer("127.0.0.1", 0, NAMES)
    await server.start()
    m = load_mission(
        PAPER, ["mocap.host=127.0.0.1", f"mocap.server_port={server.port}", "mocap.transport=udp"]
    )
    src = make_mocap_source(m, WallClock(), listen="127.0.0.1", port=0)
    await src.open()
    try:
        await wait_for(lambda: any(c.startswith("StreamFrames") for c in server.commands), 3)
        r = quat_to_matrix(Q)
        for k in range(3):
            poses = tuple(
                RigidBodyPose(i + 1, n, (0.1 * i, 0.0, 1.0), matrix_to_quat(r))
                for i, n in enumerate(NAMES)
            )
            server.send(MocapFrame(k, 10_000 * k, 0, poses))
            await asyncio.sleep(0.02)
        server.inject(b"\x10\x00\x00\x00\x03\x00\x00\x00" + b"\x00" * 8)  # a truncated data packet
        await wait_for(
            lambda: src.receiver.counters.accepted >= 3 and bool(src.receiver.counters.rejected), 3
        )
        obs = src.receiver.slot.peek()
        assert obs is not None
        assert obs.vehicles[1] is not None
        assert src.client is not None
        assert isinstance(src.client, qualisys.QtmClient)
        assert "UDP:" in src.client.stream_command()
    finally:
        await src.close()
        await server.close()
