"""MAVLink 2 frames for the fuzzers: encoders per source (system, component, signing key),
messages with random (also NaN / inf / extreme) field values, and an independent oracle."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from tests.fuzz.common import Layout

KEY = bytes(range(1, 33))  # the configured 32-byte signing key
WRONG_KEY = bytes(range(101, 133))
UNIX_TIME = 1.75e9  # fixed "now" for the links' and encoders' signing timestamps
SIGN_T0 = int((UNIX_TIME - 1420070400) * 1e5)

# MAVLink 2 header: magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
HEADER_LAYOUT = Layout({"u8": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]})


def encoder(
    sysid: int, compid: int, key: bytes | None = None, link_id: int = 0, t0: int = SIGN_T0
) -> Any:
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enc.signing.secret_key = key
        enc.signing.sign_outgoing = True
        enc.signing.link_id = link_id
        enc.signing.timestamp = t0
    return enc


def pack(enc: Any, msg: Any) -> bytes:
    data = bytes(msg.pack(enc))
    enc.seq = (enc.seq + 1) % 256
    return data


SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45)


def rfloat(rnd: random.Random) -> float:
    return rnd.choice(SPECIAL) if rnd.random() < 0.3 else rnd.uniform(-10.0, 10.0)


def rint(rnd: random.Random, bits: int, signed: bool = False) -> int:
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    return rnd.choice((lo, hi, 0, 1)) if rnd.random() < 0.3 else rnd.randint(lo, hi)


def rtext(rnd: random.Random, n: int) -> bytes:
    return rnd.randbytes(rnd.randrange(n + 1)).replace(b"\x00", b"")


# ------------------------------------------------------------------ telemetry (autopilot -> app)
TELEMETRY: dict[str, Callable[[Any, random.Random], Any]] = {
    "HEARTBEAT": lambda e, r: e.heartbeat_encode(
        rint(r, 8), rint(r, 8), rint(r, 8), rint(r, 32), rint(r, 8)
    ),
    "ATTITUDE": lambda e, r: e.attitude_encode(rint(r, 32), *(rfloat(r) for _ in range(6))),
    "COMMAND_ACK": lambda e, r: e.command_ack_encode(
        r.choice((400, 176, 511, rint(r, 16))),
        rint(r, 8),
        rint(r, 8),
        rint(r, 32, True),
        rint(r, 8),
        rint(r, 8),
    ),
    "PARAM_VALUE": lambda e, r: e.param_value_encode(
        r.choice((b"COM_OF_LOSS_T", b"GUID_OPTIONS", rtext(r, 16))),
        rfloat(r),
        rint(r, 8),
        rint(r, 16),
        rint(r, 16),
    ),
    "SYS_STATUS": lambda e, r: e.sys_status_encode(
        rint(r, 32),
        rint(r, 32),
        rint(r, 32),
        rint(r, 16),
        rint(r, 16),
        rint(r, 16, True),
        rint(r, 8, True),
        rint(r, 16),
        rint(r, 16),
        rint(r, 16),
        rint(r, 16),
        rint(r, 16),
        rint(r, 16),
    ),
    "STATUSTEXT": lambda e, r: e.statustext_encode(
        rint(r, 8), rtext(r, 50), rint(r, 16), rint(r, 8)
    ),
    "LOCAL_POSITION_NED": lambda e, r: e.local_position_ned_encode(
        rint(r, 32), *(rfloat(r) for _ in range(6))
    ),
    "EXTENDED_SYS_STATE": lambda e, r: e.extended_sys_state_encode(rint(r, 8), rint(r, 8)),
}


# ------------------------------------------------------------------ commands (app -> autopilot)
def _q(r: random.Random) -> list[float]:
    return [rfloat(r) for _ in range(4)] if r.random() < 0.5 else [1.0, 0.0, 0.0, 0.0]


def commands(target: int, target_comp: int) -> dict[str, Callable[[Any, random.Random], Any]]:
    """Everything that could arm, change the mode or move a setpoint, addressed to target."""
    arm = (1.0, 21196.0, *([0.0] * 5))
    return {
        "ARM": lambda e, r: e.command_long_encode(target, target_comp, 400, 0, *arm),
        "DISARM": lambda e, r: e.command_long_encode(
            target, target_comp, 400, 0, 0.0, 21196.0, *([0.0] * 5)
        ),
        "SET_MODE_CMD": lambda e, r: e.command_long_encode(
            target,
            target_comp,
            176,
            0,
            1.0,
            float(r.choice((6, 4, 20, 9, 5))),
            float(r.choice((0, 3, 6))),
            *([0.0] * 4),
        ),
        "COMMAND_LONG": lambda e, r: e.command_long_encode(
            target,
            target_comp,
            r.choice((400, 176, 21, 22, 20, 246, 185, 511, rint(r, 16))),
            rint(r, 8),
            *(rfloat(r) for _ in range(7)),
        ),
        "COMMAND_INT": lambda e, r: e.command_int_encode(
            target,
            target_comp,
            rint(r, 8),
            r.choice((400, 176, 22)),
            0,
            0,
            *(rfloat(r) for _ in range(4)),
            rint(r, 32, True),
            rint(r, 32, True),
            rfloat(r),
        ),
        "SET_MODE": lambda e, r: e.set_mode_encode(
            target, r.choice((1, 129, rint(r, 8))), r.choice((6 << 16, 4, 20, rint(r, 32)))
        ),
        "SET_ATTITUDE_TARGET": lambda e, r: e.set_attitude_target_encode(
            rint(r, 32),
            target,
            target_comp,
            r.choice((7, 0, rint(r, 8))),
            _q(r),
            rfloat(r),
            rfloat(r),
            rfloat(r),
            r.choice((0.6, rfloat(r))),
        ),
        "SET_POSITION_TARGET_LOCAL_NED": lambda e, r: e.set_position_target_local_ned_encode(
            rint(r, 32),
            target,
            target_comp,
            r.choice((1, 8)),
            rint(r, 16),
            *(rfloat(r) for _ in range(11)),
        ),
    }


# ------------------------------------------------------------------ an independent parser
class Oracle:
    """What a fresh parser with the same key makes of a datagram (no replay memory: it may accept a
    replayed signed frame the real receiver rejects, so it only ever errs towards "valid")."""

    def __init__(self, key: bytes | None) -> None:
        self.key = key

    def parse(self, data: bytes) -> list[Any]:
        p = M.MAVLink(None)
        p.robust_parsing = True
        if self.key is not None:
            p.signing.secret_key = self.key
            p.signing.timestamp = 0
        try:
            return list(p.parse_buffer(data) or [])
        except Exception:  # the oracle only classifies
            return []

    @staticmethod
    def good(msgs: list[Any], sysid: int, compid: int | None, signed: bool) -> list[Any]:
        out = []
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA" or t.startswith("UNKNOWN"):
                continue
            if m.get_srcSystem() != sysid or (
                compid is not None and m.get_srcComponent() != compid
            ):
                continue
            if signed and not getattr(m, "_signed", False):
                continue
            out.append(m)
        return out

    @staticmethod
    def good_any_source(msgs: list[Any], signed: bool) -> list[Any]:
        """Valid messages from anyone (signed, if a key is set; RADIO_STATUS may be unsigned)."""
        return [
            m
            for m in msgs
            if m.get_type() != "BAD_DATA"
            and not m.get_type().startswith("UNKNOWN")
            and (not signed or getattr(m, "_signed", False) or m.get_type() == "RADIO_STATUS")
        ]
