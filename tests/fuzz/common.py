"""Shared pieces of the fuzzers: byte-level and structure-aware mutations, volume counting.

A builder returns a valid packet and a `Layout`: where its typed fields are (counts, sizes, floats),
so that mutations can hit them with the values that break decoders (NaN, inf, huge counts, off by
one) instead of only random bytes.
"""

from __future__ import annotations

import math
import random
import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

from hypothesis import strategies as st

FED: Counter[str] = Counter()  # inputs fed to each target (checked by the tests' volume asserts)
MIN_VOLUME = 10_000

FMT = {"u8": "<B", "u16": "<H", "i16": "<h", "u32": "<I", "i32": "<i", "u64": "<Q", "i64": "<q"}
FLOAT_FMT = {"f32": "<f", "f64": "<d"}

SPECIAL_FLOATS = (
    math.nan,
    -math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    1.0,
    -1.0,
    5e-324,
    1e-310,
    3.4e38,
    -3.4e38,
    1.7976931348623157e308,
    -1.7976931348623157e308,
    1e305,
    1e30,
    2.0,
    0.5,
)


@dataclass(slots=True)
class Layout:
    """Offsets of typed fields in a packet: kind ("u16", "f64", ...) -> offsets."""

    fields: dict[str, list[int]] = field(default_factory=dict)

    def add(self, kind: str, *offsets: int) -> None:
        self.fields.setdefault(kind, []).extend(offsets)

    def kinds(self) -> list[str]:
        return sorted(k for k, v in self.fields.items() if v)


def special_ints(kind: str) -> list[int]:
    bits = struct.calcsize(FMT[kind]) * 8
    signed = kind.startswith("i")
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    vals = {lo, hi, 0, 1, 2, 3, 7, 16, 17, 255, 256, 1023, 1024, 65535, 65536, 2**31 - 1, 2**31}
    if signed:
        vals |= {-1, -2, -(2**31)}
    return sorted(v for v in vals if lo <= v <= hi)


# one mutation: (op, a, b, blob); the meaning of a and b depends on op
Mutation = tuple[str, int, int, bytes]

_OPS = (
    "flip",
    "set",
    "cut",
    "grow",
    "delete",
    "dup",
    "typed_int",
    "typed_int_delta",
    "typed_float",
)


def mutations(n: int) -> st.SearchStrategy[list[Mutation]]:
    """Exactly n mutations (so each example feeds a fixed number of variants)."""
    one = st.tuples(
        st.sampled_from(_OPS),
        st.integers(0, 2**16),
        st.integers(0, 2**16),
        st.binary(max_size=16),
    )
    return st.lists(one, min_size=n, max_size=n)


class SeededRandom(random.Random):
    """A stdlib Random whose repr is its seed (so a failing example can be replayed)."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        self.seed_value = seed

    def __repr__(self) -> str:
        return f"SeededRandom({self.seed_value})"


def seeded() -> st.SearchStrategy[random.Random]:
    """A Random seeded by Hypothesis: cheap volume on top of the drawn (shrinkable) values. Not
    st.randoms(): its draws go through Hypothesis one by one (slow) and may be extreme (gauss ->
    1e308), which is not what the generators built on it expect."""
    return st.integers(0, 2**64 - 1).map(SeededRandom)


def random_mutations(rnd: random.Random, n: int) -> list[Mutation]:
    return [
        (
            rnd.choice(_OPS),
            rnd.randrange(2**16),
            rnd.randrange(2**16),
            rnd.randbytes(rnd.randrange(17)),
        )
        for _ in range(n)
    ]


def apply(data: bytes, layout: Layout, m: Mutation) -> bytes:
    op, a, b, blob = m
    buf = bytearray(data)
    if op == "flip":
        if buf:
            buf[a % len(buf)] ^= 1 << (b % 8)
    elif op == "set":
        if buf:
            buf[a % len(buf)] = b % 256
    elif op == "cut":
        del buf[a % (len(buf) + 1) :]
    elif op == "grow":
        buf += blob or b"\x00"
    elif op == "delete":
        if buf:
            i = a % len(buf)
            del buf[i : i + 1 + b % 16]
    elif op == "dup":
        if buf:
            i = a % len(buf)
            buf[i:i] = buf[i : i + 1 + b % 96]
    else:
        ints = [k for k in layout.kinds() if k in FMT]
        floats = [k for k in layout.kinds() if k in FLOAT_FMT]
        if op.startswith("typed_int") and ints:
            kind = ints[a % len(ints)]
            offs = layout.fields[kind]
            off = offs[(a // len(ints)) % len(offs)]
            fmt = FMT[kind]
            if op == "typed_int":
                cands = special_ints(kind)
                val = cands[b % len(cands)]
            else:  # a count or size off by a little
                (old,) = (
                    struct.unpack_from(fmt, buf, off)
                    if off + struct.calcsize(fmt) <= len(buf)
                    else (0,)
                )
                bits = struct.calcsize(fmt) * 8
                lo = -(2 ** (bits - 1)) if kind.startswith("i") else 0
                val = min(max(old + (b % 7) - 3, lo), lo + 2**bits - 1)
            _pack_into(buf, fmt, off, val)
        elif op == "typed_float" and floats:
            kind = floats[a % len(floats)]
            offs = layout.fields[kind]
            off = offs[(a // len(floats)) % len(offs)]
            fval = SPECIAL_FLOATS[b % len(SPECIAL_FLOATS)]
            if kind == "f32" and math.isfinite(fval) and abs(fval) > 3.4e38:
                fval = math.copysign(math.inf, fval)
            _pack_into(buf, FLOAT_FMT[kind], off, fval)
    return bytes(buf)


def _pack_into(buf: bytearray, fmt: str, off: int, val: float | int) -> None:
    size = struct.calcsize(fmt)
    if off + size <= len(buf):
        struct.pack_into(fmt, buf, off, val)


def variants(
    data: bytes, layout: Layout, muts: Sequence[Mutation], extra: Sequence[Mutation] = ()
) -> Iterator[bytes]:
    """The packet itself, each mutation alone, all of them one after the other; then each of the
    `extra` ones alone and in pairs (2 + len(muts) + len(extra) + len(extra) // 2 inputs)."""
    yield data
    for m in muts:
        yield apply(data, layout, m)
    cum = data
    for m in muts:
        cum = apply(cum, layout, m)
    yield cum
    for m in extra:
        yield apply(data, layout, m)
    for m1, m2 in zip(extra[::2], extra[1::2], strict=False):
        yield apply(apply(data, layout, m1), layout, m2)


def unit_quaternions() -> st.SearchStrategy[tuple[float, float, float, float]]:
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    return (
        st.tuples(comp, comp, comp, comp)
        .filter(lambda q: sum(c * c for c in q) > 1e-3)
        .map(_normalized)
    )


def _normalized(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(x * x for x in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def positions(scale: float = 10.0) -> st.SearchStrategy[tuple[float, float, float]]:
    c = st.floats(-scale, scale, allow_nan=False)
    return st.tuples(c, c, c)
