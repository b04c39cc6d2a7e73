"""The flight log: one MCAP file per flight, JSON-encoded messages with a JSON Schema per channel.

Written incrementally: chunks are flushed at least every `flush_interval` seconds of log time, so a
crash loses at most that much (default 0.5 s). A truncated file (the process killed mid-write) is still
readable up to its last complete chunk by `read_log`.

Channels used by the runtime (see docs/flight-log.md):
- /control   one message per control cycle
- /mocap     raw mocap frames as received
- /event     phase changes, supervisor decisions, operator commands
- /summary   the flight summary, once at the end
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, fields, is_dataclass
from enum import Enum
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

SCHEMA_VERSION = 1
_OPEN_SCHEMA = json.dumps({"type": "object"}).encode()


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, numpy arrays and enums to JSON types; non-finite floats become null."""
    # exact types first (the common case, ~10x cheaper than the isinstance chain below); every
    # other type, and an array holding a non-finite value, takes the general path
    t = type(obj)
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is str or t is int or t is bool or obj is None:
        return obj
    if t is dict:
        return {k if type(k) is str else str(k): to_jsonable(v) for k, v in obj.items()}
    if t is list or t is tuple:
        return [to_jsonable(x) for x in obj]
    if t is np.ndarray and obj.ndim == 1 and obj.dtype.kind in "fiub":
        out = obj.tolist()  # Python floats / ints / bools
        if obj.dtype.kind != "f" or math.isfinite(sum(out)):  # (an overflow just goes below)
            return out
    return _to_jsonable_general(obj)


def _to_jsonable_general(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, np.ndarray):
        return [to_jsonable(x) for x in obj.tolist()]
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(x) for x in obj]
    return obj


class JsonBytes(bytes):
    """A payload already encoded as the log's JSON (`encode_plain`): written as it is."""


def encode_plain(payload: Any) -> JsonBytes:
    """`payload` as the JSON FlightLogWriter.write would store, for a payload built of plain types
    (dict with str keys, list, tuple, str, int, float, bool, None; float subclasses such as
    numpy.float64 are fine): json.dumps without the to_jsonable pass. Anything else, and non-finite
    floats (null in the log), goes through to_jsonable: the bytes are the same either way."""
    try:
        data = _dumps(payload, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        data = _dumps(to_jsonable(payload), separators=(",", ":"), allow_nan=False)
    return JsonBytes(data.encode())


_dumps = json.dumps


class FlightLogWriter:
    """Synchronous writer; the runtime calls it from one task (off the control loop's hot path)."""

    def __init__(
        self, path: Path, metadata: dict[str, str] | None = None, flush_interval: float = 0.5
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._fh, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self._w.start(profile="", library=f"flightapp-log/{SCHEMA_VERSION}")
        self._channels: dict[str, int] = {}
        self._schema = self._w.register_schema("flightapp.Record", "jsonschema", _OPEN_SCHEMA)
        self._flush_interval = flush_interval
        self._last_flush_t: float | None = None
        self._seq = 0
        self.count = 0
        self._closed = False
        self._w.add_metadata(
            "flightapp", {"schema_version": str(SCHEMA_VERSION), **(metadata or {})}
        )

    # the runtime encodes its per-cycle records itself (on its loop, after the setpoints went out)
    encode = staticmethod(encode_plain)

    def _channel(self, topic: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._w.register_channel(topic, "json", self._schema)
            self._channels[topic] = ch
        return ch

    def write(self, topic: str, t: float, payload: Any) -> None:
        """Append one message at log time t (seconds on the flight's clock)."""
        if self._closed:
            raise RuntimeError("flight log is closed")
        if type(payload) is JsonBytes:
            data: bytes = payload
        else:
            data = json.dumps(to_jsonable(payload), separators=(",", ":"), allow_nan=False).encode()
        t_ns = max(0, round(t * 1e9))
        self._w.add_message(
            self._channel(topic), log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq
        )
        self._seq += 1
        self.count += 1
        if self._last_flush_t is None:
            self._last_flush_t = t
        elif t - self._last_flush_t >= self._flush_interval:
            self.flush(t)

    def flush(self, t: float | None = None) -> None:
        self._w.flush()  # type: ignore[no-untyped-call]
        if t is not None:
            self._last_flush_t = t

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._w.finish()  # type: ignore[no-untyped-call]
        self._fh.close()


@dataclass(frozen=True, slots=True)
class LogRecord:
    topic: str
    t: float
    data: Any


def read_log(path: Path, topics: set[str] | None = None) -> Iterator[LogRecord]:
    """All messages in log order; stops quietly at a truncated tail (a crashed writer)."""
    with open(path, "rb") as fh:
        # Sequential reading needs no footer or summary, which a crashed writer never wrote.
        reader = NonSeekingReader(fh)
        try:
            for _schema, channel, message in reader.iter_messages(
                topics=list(topics) if topics else None, log_time_order=False
            ):
                yield LogRecord(channel.topic, message.log_time / 1e9, json.loads(message.data))
        except (McapError, EOFError, ValueError, OSError):
            return


class TlogWriter:
    """MAVLink telemetry log (.tlog): each packet prefixed by its 8-byte big-endian time in microseconds
    since the Unix epoch — the format QGroundControl, MAVProxy and pymavlink's mavlogfile read."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self.count = 0

    def write(self, unix_time_s: float, packet: bytes) -> None:
        self._fh.write(int(unix_time_s * 1e6).to_bytes(8, "big") + packet)
        self.count += 1

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
