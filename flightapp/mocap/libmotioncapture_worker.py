"""The libmotioncapture worker process (see flightapp.mocap.libmotioncapture): connect, then one record
per frame on stdout until the connection fails.

    python -m flightapp.mocap.libmotioncapture_worker BACKEND OPTIONS_JSON [BODY_NAME ...]

Only the named bodies are sent (all of them without names). The library's own prints (its C++
code writes to stdout) are moved to stderr first, so that stdout carries nothing but records.
The record format lives here, and this module imports nothing heavy: the worker starts fast.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO

RECORD = struct.Struct("<cI")
COUNT = struct.Struct("<I")
NAME_LEN = struct.Struct("<H")
POSE = struct.Struct("<7d")


@dataclass(frozen=True, slots=True)
class RawBody:
    """One body as the library gives it: its name, position [m] and quaternion (w, x, y, z), in the
    source's axes."""

    name: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


def encode_record(kind: bytes, payload: bytes) -> bytes:
    return RECORD.pack(kind, len(payload)) + payload


def encode_bodies(bodies: Sequence[RawBody]) -> bytes:
    parts = [COUNT.pack(len(bodies))]
    for b in bodies:
        name = b.name.encode("utf-8")
        parts.append(NAME_LEN.pack(len(name)) + name + POSE.pack(*b.position, *b.quaternion))
    return encode_record(b"F", b"".join(parts))


def _bodies(rigid_bodies: dict[str, Any], names: frozenset[str]) -> list[RawBody]:
    out = []
    for name, rb in rigid_bodies.items():
        if names and name not in names:
            continue
        p = [float(v) for v in rb.position]
        r = rb.rotation
        out.append(
            RawBody(str(name), (p[0], p[1], p[2]), (float(r.w), float(r.x), float(r.y), float(r.z)))
        )
    return out


def serve(backend: str, options: dict[str, str], names: frozenset[str], out: BinaryIO) -> int:
    try:
        import motioncapture  # type: ignore[import-not-found]
    except ImportError as exc:
        out.write(encode_record(b"E", f"motioncapture not importable: {exc}".encode()))
        out.flush()
        return 3
    try:
        mc = motioncapture.connect(backend, options)
        out.write(encode_record(b"C", backend.encode()))
        out.flush()
        while True:
            mc.waitForNextFrame()
            out.write(encode_bodies(_bodies(mc.rigidBodies, names)))
            out.flush()
    except BrokenPipeError:
        return 0  # the client went away
    except Exception as exc:  # the library raises RuntimeError for every failure
        out.write(encode_record(b"E", f"{type(exc).__name__}: {exc}".encode()))
        out.flush()
        return 1


def _die_with_parent() -> None:
    """Linux: SIGTERM when the flight process dies, even SIGKILLed, so that no worker outlives it
    (a worker blocked in waitForNextFrame() would never notice; Qualisys' SDK holds UDP 6734)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM))


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    _die_with_parent()
    backend, options = argv[0], json.loads(argv[1])
    data = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # the C++ library's prints go to stderr
    with data:
        return serve(
            backend, {str(k): str(v) for k, v in options.items()}, frozenset(argv[2:]), data
        )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
