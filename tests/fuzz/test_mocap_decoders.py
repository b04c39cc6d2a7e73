"""Mocap decoders under fuzz: random bytes and structure-aware mutations of valid packets (bit
flips, truncations, wrong lengths and counts, NaN / inf / huge floats) never raise anything but the
module's rejection (MocapDecodeError for the SITL wire format, ProtocolError for QTM, NatNet and
Vicon), and a frame that does come out is clean: finite positions, unit quaternions, int times.

Each decoder gets >= 10,000 inputs (26 per example; the volume is asserted)."""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flightapp.clock import ManualClock
from flightapp.mocap import natnet, qualisys, vicon, wire
from flightapp.mocap.conventions import Y_UP, SourceConvention, quat_to_matrix
from flightapp.mocap.receiver import BodyMap, MocapReceiver, ProtocolError
from flightapp.mocap.wire import (
    DecodeErrorReason,
    LengthUnit,
    MocapDecodeError,
    MocapFrame,
    RigidBodyPose,
    UpAxis,
    WireConvention,
)
from tests.fuzz.common import (
    FED,
    MIN_VOLUME,
    Layout,
    Mutation,
    mutations,
    positions,
    random_mutations,
    seeded,
    unit_quaternions,
    variants,
)
from tests.fuzz.packets import (
    NATNET_MODELDEF_LAYOUT,
    NATNET_SERVER_INFO_LAYOUT,
    natnet_frame_layout,
    qtm_layout,
    vicon_layout,
    wire_layout,
)

pytestmark = pytest.mark.timeout(90)  # the fuzz runs in seconds; a slow shared host gets slack

EXAMPLES = 400  # x 26 inputs each
N_MUT = 4  # drawn by Hypothesis (shrinkable)
N_EXTRA = 12  # from a Random that Hypothesis seeds (cheap volume)
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

names = st.text(st.characters(min_codepoint=32, max_codepoint=126), min_size=1, max_size=12)


def check_frame(f: Any) -> None:
    """What the receiver and the estimator may rely on."""
    assert isinstance(f, MocapFrame)
    for v in (f.frame_number, f.timestamp_us, f.latency_us):
        assert isinstance(v, int)
    assert f.latency_us >= 0
    assert math.isfinite(f.timestamp_s)
    assert math.isfinite(f.latency_s)
    for b in f.bodies:
        assert isinstance(b, RigidBodyPose)
        assert isinstance(b.id, int)
        assert isinstance(b.name, str)
        assert len(b.position) == 3
        assert len(b.quaternion) == 4
        assert all(isinstance(c, float) and math.isfinite(c) for c in (*b.position, *b.quaternion))
        assert abs(math.sqrt(sum(c * c for c in b.quaternion)) - 1.0) < 1e-6


def feed(
    target: str,
    decode: Callable[[bytes], MocapFrame | None],
    data: bytes,
    rejection: type[Exception],
) -> MocapFrame | None:
    FED[target] += 1
    try:
        f = decode(data)
    except rejection as exc:
        reason = exc.reason  # type: ignore[attr-defined]
        assert isinstance(reason, str)
        assert reason
        if isinstance(exc, MocapDecodeError):
            assert isinstance(reason, DecodeErrorReason)
        return None
    if f is not None:
        check_frame(f)
    return f


def run_volume(target: str, fuzz: Callable[[], None]) -> None:
    FED[target] = 0
    fuzz()
    assert FED[target] >= MIN_VOLUME, FED


# ------------------------------------------------------------------ SITL wire format
@st.composite
def wire_packets(draw: st.DrawFn) -> tuple[bytes, Layout]:
    n = draw(st.integers(0, 4))
    ids = draw(st.lists(st.integers(0, 65535), min_size=n, max_size=n, unique=True))
    bodies = [
        RigidBodyPose(
            i, draw(names), draw(positions(1e4)), draw(unit_quaternions()), draw(st.booleans())
        )
        for i in ids
    ]
    conv = WireConvention(draw(st.sampled_from(UpAxis)), draw(st.sampled_from(LengthUnit)))
    frame = wire.make_frame(
        draw(st.integers(0, 2**32 - 1)),
        draw(st.integers(0, 2**64 - 1)),
        bodies,
        draw(st.integers(0, 2**32 - 1)),
        conv,
    )
    return wire.encode_frame(frame), wire_layout(n)


@FUZZ
@given(wire_packets(), mutations(N_MUT), seeded(), st.binary(max_size=400), st.binary(max_size=200))
def _fuzz_wire(
    pkt: tuple[bytes, Layout], muts: list[Mutation], rnd: random.Random, noise: bytes, tail: bytes
) -> None:
    data, lay = pkt
    for v in variants(data, lay, muts, random_mutations(rnd, N_EXTRA)):
        feed("wire", wire.decode_frame, v, MocapDecodeError)
    feed("wire", wire.decode_frame, noise, MocapDecodeError)
    feed("wire", wire.decode_frame, data[: wire.HEADER_SIZE] + tail, MocapDecodeError)


def test_wire_decoder_fuzz() -> None:
    run_volume("wire", _fuzz_wire)


# ------------------------------------------------------------------ Qualisys QTM RT
_QTM_RX = MocapReceiver(BodyMap("a", ("b", "c")), ManualClock())
QTM = qualisys.QtmClient(_QTM_RX, "127.0.0.1", udp_port=1)


@st.composite
def qtm_packets(draw: st.DrawFn) -> tuple[bytes, Layout, tuple[str, ...]]:
    n = draw(st.integers(0, 4))
    bodies = [
        None
        if draw(st.integers(0, 5)) == 0
        else (draw(positions(1e5)), quat_to_matrix(draw(unit_quaternions())))
        for _ in range(n)
    ]
    residual = draw(st.booleans())
    data = qualisys.encode_6d_packet(
        draw(st.integers(0, 2**32 - 1)), draw(st.integers(-(2**63), 2**63 - 1)), bodies, residual
    )
    lay = qtm_layout(n, residual)
    return data, lay, tuple(f"body{k}" for k in range(n))


@FUZZ
@given(qtm_packets(), mutations(N_MUT), seeded(), st.binary(max_size=400), st.binary(max_size=200))
def _fuzz_qtm(
    pkt: tuple[bytes, Layout, tuple[str, ...]],
    muts: list[Mutation],
    rnd: random.Random,
    noise: bytes,
    tail: bytes,
) -> None:
    data, lay, body_names = pkt
    QTM._names = body_names
    for v in variants(data, lay, muts, random_mutations(rnd, N_EXTRA)):
        feed("qualisys", QTM.decode_datagram, v, ProtocolError)
    feed("qualisys", QTM.decode_datagram, noise, ProtocolError)
    feed("qualisys", QTM.decode_datagram, data[:40] + tail, ProtocolError)


def test_qualisys_decoder_fuzz() -> None:
    run_volume("qualisys", _fuzz_qtm)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), mutations(3))
def test_qualisys_parameters_xml_fuzz(noise: bytes, muts: list[Mutation]) -> None:
    """The 6D parameters (XML, from the TCP stream): only ProtocolError("bad_xml")."""
    good = qualisys.parameters_xml(["bar", "astec", "tarot"]).encode("ascii") + b"\x00"
    for raw in (noise, *variants(good, Layout(), muts)):
        text = qualisys.parse_string(raw)
        reason = None
        try:
            out = qualisys.body_names_from_xml(text)
        except ProtocolError as exc:
            reason = exc.reason
        else:
            assert all(isinstance(n, str) for n in out)
        assert reason in (None, "bad_xml")


# ------------------------------------------------------------------ NatNet
CLOCKS = (0, 1, 1000, 10_000_000, 2**64 - 1)


@st.composite
def natnet_inputs(draw: st.DrawFn) -> dict[str, Any]:
    version = draw(st.sampled_from(natnet.SUPPORTED))
    clock_hz = draw(st.sampled_from(CLOCKS))
    n = draw(st.integers(0, 4))
    ids = draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=n, max_size=n, unique=True))
    bodies = [
        natnet.NatNetBody(
            i,
            draw(positions(1e3)),
            (lambda q: (q[1], q[2], q[3], q[0]))(draw(unit_quaternions())),
            draw(st.booleans()),
            draw(st.floats(0.0, 1.0)),
        )
        for i in ids
    ]
    ts = draw(st.floats(0.0, 1e4))
    enc_clock = 10_000_000 if clock_hz > 10**9 else clock_hz
    frame = natnet.encode_frame(
        draw(st.integers(-(2**31), 2**31 - 1)),
        bodies,
        version,
        ts,
        enc_clock,
        draw(st.floats(0.0, 0.1)),
    )
    info = natnet.ServerInfo(
        draw(names),
        (3, 1, 0, 0),
        (*version, 0, 0),
        clock_hz,
        1511,
        draw(st.booleans()),
        "239.255.42.99",
    )
    modeldef = natnet.encode_modeldef([(i, f"rb{i}") for i in ids], version)
    return {
        "version": version,
        "frame": frame,
        "layout": natnet_frame_layout(version, n),
        "info": natnet.encode_server_info(info),
        "modeldef": modeldef,
    }


# found by this fuzzer: a frame whose server clock is unknown (0) falls back on the f64 timestamp;
# one > 1.8e302 s overflowed ts * 1e6 to inf and round() raised OverflowError (fixed in natnet.py)
REGRESSION_NATNET_TS: dict[str, Any] = {
    "version": (3, 1),
    "frame": natnet.encode_frame(1, [], (3, 1), 1e305, 0, 0.0),
    "layout": natnet_frame_layout((3, 1), 0),
    "info": natnet.encode_server_info(
        natnet.ServerInfo("Motive", (3, 1, 0, 0), (3, 1, 0, 0), 0, 1511, False, "0.0.0.0")
    ),
    "modeldef": natnet.encode_modeldef([], (3, 1)),
}


@FUZZ
@given(
    natnet_inputs(),
    mutations(N_MUT),
    seeded(),
    mutations(2),
    st.binary(max_size=400),
    st.binary(max_size=200),
)
@example(REGRESSION_NATNET_TS, [], random.Random(0), [], b"", b"")
def _fuzz_natnet(
    inp: dict[str, Any],
    muts: list[Mutation],
    rnd: random.Random,
    meta_muts: list[Mutation],
    noise: bytes,
    tail: bytes,
) -> None:
    d = natnet.NatNetDecoder(SourceConvention(Y_UP, "m"))
    # server info and model definitions first (mutated copies too: they change the decoder's state)
    for v in variants(inp["info"], NATNET_SERVER_INFO_LAYOUT, meta_muts):
        feed("natnet", d, v, ProtocolError)
    feed("natnet", d, inp["info"], ProtocolError)
    for v in variants(inp["modeldef"], NATNET_MODELDEF_LAYOUT, meta_muts):
        feed("natnet", d, v, ProtocolError)
    for v in variants(inp["frame"], inp["layout"], muts, random_mutations(rnd, N_EXTRA)):
        feed("natnet", d, v, ProtocolError)
    feed("natnet", d, noise, ProtocolError)
    feed("natnet", d, inp["frame"][:8] + tail, ProtocolError)


def test_natnet_decoder_fuzz() -> None:
    run_volume("natnet", _fuzz_natnet)


def test_natnet_huge_timestamp_without_a_clock_regression() -> None:
    d = natnet.NatNetDecoder(SourceConvention())
    assert d(REGRESSION_NATNET_TS["info"]) is None
    f = d(REGRESSION_NATNET_TS["frame"])
    assert f is not None
    assert f.timestamp_us == 0  # unknown rather than a crash


# ------------------------------------------------------------------ Vicon Tracker UDP
@st.composite
def vicon_packets(draw: st.DrawFn) -> tuple[bytes, Layout]:
    n = draw(st.integers(0, 4))
    objs = draw(
        st.lists(
            names.filter(lambda s: len(s) < vicon.NAME_LEN), min_size=n, max_size=n, unique=True
        )
    )
    objects = [
        (
            o,
            draw(positions(1e5)),
            None if draw(st.integers(0, 5)) == 0 else quat_to_matrix(draw(unit_quaternions())),
        )
        for o in objs
    ]
    data = vicon.encode_packet(draw(st.integers(0, 2**32 - 1)), objects)
    lay = vicon_layout(n)
    return data, lay


VICON = vicon.ViconTrackerDecoder(SourceConvention(unit="mm"), rate_hz=100.0)


@FUZZ
@given(
    vicon_packets(), mutations(N_MUT), seeded(), st.binary(max_size=400), st.binary(max_size=200)
)
def _fuzz_vicon(
    pkt: tuple[bytes, Layout], muts: list[Mutation], rnd: random.Random, noise: bytes, tail: bytes
) -> None:
    data, lay = pkt
    for v in variants(data, lay, muts, random_mutations(rnd, N_EXTRA)):
        feed("vicon", VICON, v, ProtocolError)
    feed("vicon", VICON, noise, ProtocolError)
    feed("vicon", VICON, data[:8] + tail, ProtocolError)


def test_vicon_decoder_fuzz() -> None:
    run_volume("vicon", _fuzz_vicon)


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e308])
def test_typed_float_mutations_reach_the_pose_fields(value: float) -> None:
    """The structure-aware mutator really lands on the floats: a wire frame with one body whose x
    is set to NaN / inf is rejected as non_finite, and a huge finite x still decodes finite."""
    frame = wire.make_frame(1, 0, [RigidBodyPose(3, "bar", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))])
    data = bytearray(wire.encode_frame(frame))
    struct.pack_into("<d", data, wire.HEADER_SIZE + 24, value)
    if math.isfinite(value):
        f = wire.decode_frame(bytes(data))
        check_frame(f)
    else:
        with pytest.raises(MocapDecodeError) as e:
            wire.decode_frame(bytes(data))
        assert e.value.reason is DecodeErrorReason.NON_FINITE
