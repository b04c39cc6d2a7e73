"""The mocap receiver under fuzz: each protocol's decoder behind `datagram_received`, valid frames
interleaved with mutated copies (of past and future frames), random bytes and valid frames from a
source not on the allowlist. Nothing raises; every datagram is counted exactly once; rejections
are counted by the decoder's reason; and the newest valid frame wins (unless a mutated copy that
still decodes claimed that frame number first: then it is the one held, never an older frame)."""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightapp.clock import ManualClock
from flightapp.mocap import natnet, qualisys, vicon, wire
from flightapp.mocap.conventions import SourceConvention, quat_to_matrix
from flightapp.mocap.receiver import RESTART_GAP, BodyMap, MocapReceiver, ProtocolError
from flightapp.mocap.wire import MocapDecodeError, MocapFrame, RigidBodyPose
from tests.fuzz.common import FED, MIN_VOLUME, Layout, apply, random_mutations, seeded
from tests.fuzz.packets import natnet_frame_layout, qtm_layout, vicon_layout, wire_layout
from tests.fuzz.test_mocap_decoders import check_frame

pytestmark = pytest.mark.timeout(90)  # the fuzz runs in seconds; a slow shared host gets slack

NAMES = ("bar", "astec", "tarot")
ALLOWED, FOREIGN = ("127.0.0.1", 5000), ("10.9.8.7", 5000)
VALID_PER_EXAMPLE = 6
FUZZ_PER_VALID = 4
EXAMPLES = 110  # per protocol: 4 x 110 x (6 + 6 x 4) = 13,200 datagrams
Q = (math.cos(0.2), 0.0, 0.0, math.sin(0.2))


def bar_x(k: int) -> float:
    return 0.1 + 0.001 * k  # identifies valid frame k


@dataclass
class Protocol:
    name: str
    decoder: Callable[[], Callable[[bytes], MocapFrame | None]]
    encode: Callable[[int, int], bytes]  # (frame number, k) -> datagram
    layout: Layout
    partial: bool = False


def _wire(fn: int, k: int) -> bytes:
    bodies = [
        RigidBodyPose(i, n, (bar_x(k) if i == 0 else 1.0, 0.5, 1.0), Q) for i, n in enumerate(NAMES)
    ]
    return wire.encode_frame(wire.make_frame(fn, 1000 * fn, bodies))


def _vicon(fn: int, k: int) -> bytes:
    r = quat_to_matrix(Q)
    objs = [
        (n, (1000 * bar_x(k) if i == 0 else 1000.0, 500.0, 1000.0), r) for i, n in enumerate(NAMES)
    ]
    return vicon.encode_packet(fn, objs)


NN_VERSION = (4, 1)


def _natnet(fn: int, k: int) -> bytes:
    bodies = [
        natnet.NatNetBody(
            i + 1, (bar_x(k) if i == 0 else 1.0, 0.5, 1.0), (Q[1], Q[2], Q[3], Q[0]), True
        )
        for i in range(3)
    ]
    return natnet.encode_frame(fn, bodies, NN_VERSION, 0.01 * k, 10_000_000, 0.002)


def _natnet_decoder() -> Callable[[bytes], MocapFrame | None]:
    d = natnet.NatNetDecoder(SourceConvention())
    info = natnet.ServerInfo(
        "Motive", (3, 1, 0, 0), (*NN_VERSION, 0, 0), 10_000_000, 1511, False, "0.0.0.0"
    )
    d(natnet.encode_server_info(info))
    d(natnet.encode_modeldef([(i + 1, n) for i, n in enumerate(NAMES)], NN_VERSION))
    return d


def _qtm(fn: int, k: int) -> bytes:
    r = quat_to_matrix(Q)
    bodies = [((1000 * bar_x(k) if i == 0 else 1000.0, 500.0, 1000.0), r) for i in range(3)]
    return qualisys.encode_6d_packet(fn, 1000 * fn, bodies)


def _qtm_decoder() -> Callable[[bytes], MocapFrame | None]:
    client = qualisys.QtmClient(
        MocapReceiver(BodyMap(*NAMES[:1], NAMES[1:]), ManualClock()), "h", udp_port=1
    )
    client._names = NAMES
    return client.decode_datagram


PROTOCOLS = {
    "wire": Protocol("wire", lambda: wire.decode_frame, _wire, wire_layout(3)),
    "vicon": Protocol(
        "vicon",
        lambda: vicon.ViconTrackerDecoder(SourceConvention(unit="mm")),
        _vicon,
        vicon_layout(3),
        partial=True,
    ),
    "natnet": Protocol("natnet", _natnet_decoder, _natnet, natnet_frame_layout(NN_VERSION, 3)),
    "qualisys": Protocol("qualisys", _qtm_decoder, _qtm, qtm_layout(3, False)),
}


class Spy:
    """Wraps the decoder: what it rejected (by reason) and which frame numbers it let through."""

    def __init__(self, inner: Callable[[bytes], MocapFrame | None]) -> None:
        self.inner = inner
        self.rejected: Counter[str] = Counter()
        self.calls = 0
        self.last: MocapFrame | None = None
        self.decoded_fns: list[int] = []

    def __call__(self, data: bytes) -> MocapFrame | None:
        self.calls += 1
        self.last = None
        try:
            f = self.inner(data)
        except MocapDecodeError as exc:
            self.rejected[exc.reason.value] += 1
            raise
        except ProtocolError as exc:
            self.rejected[exc.reason] += 1
            raise
        if f is not None:
            check_frame(f)
            self.last = f
        return f


def run(proto: Protocol, base: int, rnd: random.Random, drawn: list[tuple[int, int]]) -> None:
    spy = Spy(proto.decoder())
    rx = MocapReceiver(
        BodyMap(NAMES[0], NAMES[1:]), ManualClock(), allow_from=frozenset({ALLOWED[0]}), decoder=spy
    )
    rx.partial_frames = proto.partial
    fns = [base + 5 * k for k in range(VALID_PER_EXAMPLE)]
    packets = [proto.encode(fn, k) for k, fn in enumerate(fns)]
    fed = 0
    fuzz_fns: list[int] = []  # frame numbers a fuzzed datagram got accepted with

    def send(data: bytes, addr: tuple[str, int], fuzz: bool) -> None:
        nonlocal fed
        fed += 1
        before = rx.counters.accepted + rx.counters.merged
        rx.datagram_received(data, addr)
        if fuzz and spy.last is not None and rx.counters.accepted + rx.counters.merged > before:
            fuzz_fns.append(spy.last.frame_number)

    for k in range(VALID_PER_EXAMPLE):
        for j in range(FUZZ_PER_VALID):
            roll = rnd.random()
            if j == 0 and k < len(drawn):  # one mutation Hypothesis drew (and can shrink)
                src, m = drawn[k]
                send(
                    apply(
                        packets[src % len(packets)],
                        proto.layout,
                        random_mutations(random.Random(m), 1)[0],
                    ),
                    ALLOWED,
                    True,
                )
            elif roll < 0.65:
                data = packets[rnd.randrange(len(packets))]  # past or future frame
                for mut in random_mutations(rnd, rnd.randint(1, 3)):
                    data = apply(data, proto.layout, mut)
                send(data, ALLOWED, True)
            elif roll < 0.85:
                send(rnd.randbytes(rnd.randrange(300)), ALLOWED, True)
            else:  # a newer valid frame, from a source not on the allowlist
                send(packets[min(k + 1, len(packets) - 1)], FOREIGN, True)
        fuzz_before_valid = list(fuzz_fns)
        send(packets[k], ALLOWED, False)
        held = rx.slot.peek()
        assert held is not None
        if spy.last is None:
            continue  # only a mutated server message could have changed a stateful decoder
        fn = fns[k]
        blocked = any(fn <= f <= fn + RESTART_GAP for f in fuzz_before_valid)
        if not blocked:
            assert held.frame_number == fn
            assert held.bar is not None
            assert float(held.bar.position[0]) == pytest.approx(bar_x(k), abs=1e-6)
        else:
            assert held.frame_number >= fn or fn - held.frame_number > RESTART_GAP
    c = rx.counters
    assert c.datagrams == fed
    assert c.foreign + c.rejected_total + c.control + c.stale + c.accepted + c.merged == fed
    assert c.rejected == spy.rejected
    assert spy.calls == fed - c.foreign
    FED[f"receiver_{proto.name}"] += fed


@pytest.mark.parametrize("name", list(PROTOCOLS))
def test_receiver_fuzz_newest_valid_frame_wins(name: str) -> None:
    proto = PROTOCOLS[name]
    key = f"receiver_{name}"
    FED[key] = 0

    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(
        st.integers(2000, 2**31 - 10_000),
        seeded(),
        st.lists(st.tuples(st.integers(0, 5), st.integers(0, 2**32)), max_size=VALID_PER_EXAMPLE),
    )
    def fuzz(base: int, rnd: random.Random, drawn: list[tuple[int, int]]) -> None:
        run(proto, base, rnd, drawn)

    fuzz()
    assert FED[key] >= EXAMPLES * VALID_PER_EXAMPLE * (FUZZ_PER_VALID + 1)


def test_receiver_fuzz_volume_over_all_protocols() -> None:
    """>= 10,000 datagrams through the receiver in total (when the four tests above ran)."""
    total = sum(v for k, v in FED.items() if k.startswith("receiver_"))
    if total == 0:
        pytest.skip("run with the receiver fuzz tests")
    assert total >= MIN_VOLUME
