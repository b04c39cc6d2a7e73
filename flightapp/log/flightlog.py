"""The flight log: one MCAP file per flight, JSON-encoded messages, a JSON Schema per channel
(docs/flight-log.md).

Written incrementally: chunks are flushed at least every `flush_interval` seconds of log time, so a
crash loses at most that much (default 0.5 s). A truncated file (the process killed mid-write) is still
readable up to its last complete chunk by `read_log`.

Channels written by the runtime, each with its typed record (flightapp.log.records):
- /flight      FlightRecord, once at the start (vehicle ids, backends, limits: what a replay needs)
- /control     ControlRecord, one per control cycle
- /event       EventRecord: phase changes, supervisor decisions, operator commands
- /mocap/gate  GateRecord, once at the end: the mocap gate's rejections per body and reason
- /summary     SummaryRecord, once at the end: the flight summary

Logs of schema version 1 (one open schema for every channel) are read; newer versions than this
code knows are refused with LogVersionError.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, is_dataclass
from enum import Enum
from pathlib import Path
from typing import IO, Any

import msgspec
import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel as McapChannel
from mcap.records import Header, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from flightapp.log.records import (
    CHANNELS,
    GATE,
    READABLE_VERSIONS,
    SCHEMA_VERSION,
    Channel,
    GateRecord,
    R,
    Record,
    encode_record,
    json_schema_bytes,
)

__all__ = [
    "SCHEMA_VERSION",
    "FlightLogWriter",
    "LogFormatError",
    "LogRecord",
    "LogVersionError",
    "TlogWriter",
    "mission_name",
    "read_channel",
    "read_log",
    "to_jsonable",
]

LIBRARY_PREFIX = "flightapp-log/"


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


class FlightLogWriter:
    """Synchronous writer; the runtime calls it from one task (off the control loop's hot path).

    Each topic of CHANNELS gets its channel and its record's JSON Schema when first written."""

    def __init__(
        self, path: Path, metadata: dict[str, str] | None = None, flush_interval: float = 0.5
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._fh, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self._w.start(profile="", library=f"{LIBRARY_PREFIX}{SCHEMA_VERSION}")
        self._channels: dict[str, tuple[int, type[Any]]] = {}
        self._flush_interval = flush_interval
        self._last_flush_t: float | None = None
        self._seq = 0
        self.count = 0
        self._closed = False
        self._taps: list[Callable[[str, float, Record | bytes], None]] = []
        self._w.add_metadata(
            "flightapp", {"schema_version": str(SCHEMA_VERSION), **(metadata or {})}
        )

    def add_tap(self, tap: Callable[[str, float, Record | bytes], None]) -> None:
        """Another view of the records, called after each message is written, on the writer's
        thread (flightapp.viz.foxglove_log: the Foxglove channels, into this same file)."""
        self._taps.append(tap)

    @property
    def mcap_writer(self) -> Writer:
        """The MCAP writer, for a tap's own channels (one file per flight)."""
        return self._w

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    # the runtime encodes its per-cycle records itself (on its loop, after the setpoints went out)
    encode = staticmethod(encode_record)

    def _channel(self, topic: str) -> tuple[int, type[Any]]:
        ch = self._channels.get(topic)
        if ch is None:
            spec = CHANNELS.get(topic)
            if spec is None:
                raise ValueError(
                    f"{topic!r} is not a flight-log channel (known: {sorted(CHANNELS)})"
                )
            schema = self._w.register_schema(
                spec.schema_name, "jsonschema", json_schema_bytes(spec)
            )
            ch = (self._w.register_channel(topic, "json", schema), spec.type)
            self._channels[topic] = ch
        return ch

    def write(self, topic: str, t: float, record: Record | bytes) -> None:
        """Append one message at log time t (seconds on the flight's clock): a record of the topic's
        type, or its bytes from `encode` (the /control records, encoded on the control loop)."""
        if self._closed:
            raise RuntimeError("flight log is closed")
        channel_id, rtype = self._channel(topic)
        if type(record) is bytes:
            data = record
        elif type(record) is rtype:
            data = encode_record(record)  # type: ignore[arg-type]
        else:
            raise TypeError(f"{topic} takes a {rtype.__name__}, not a {type(record).__name__}")
        t_ns = max(0, round(t * 1e9))
        self._w.add_message(
            channel_id, log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq
        )
        self._seq += 1
        self.count += 1
        for tap in self._taps:
            tap(topic, t, record)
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


class LogFormatError(ValueError):
    """The file is not a flight log this code can read (not MCAP, not flightapp's, a bad record)."""


class LogVersionError(LogFormatError):
    """A flight log of a schema version this code does not read."""


@dataclass(frozen=True, slots=True)
class LogRecord:
    topic: str
    t: float  # log time: seconds on the flight's clock
    data: Record


def _schema_version(path: Path, header: object) -> int:
    lib = header.library if isinstance(header, Header) else None
    if lib is None or not lib.startswith(LIBRARY_PREFIX):
        raise LogFormatError(f"{path}: not a flightapp flight log (MCAP library {lib!r})")
    tail = lib.removeprefix(LIBRARY_PREFIX)
    if not tail.isdigit() or int(tail) not in READABLE_VERSIONS:
        raise LogVersionError(
            f"{path}: flight-log schema version {tail}; this flightapp reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))} (a log from a newer flightapp?)"
        )
    return int(tail)


def _messages(path: Path) -> Iterator[tuple[int, str, int, bytes]]:
    """(schema version, topic, log time [ns], data) of every message, in file order; stops quietly
    at a truncated tail (a crashed writer never wrote the rest, nor a footer or summary)."""
    with open(path, "rb") as fh:
        records = StreamReader(fh).records
        try:
            version = _schema_version(path, next(records))
        except (McapError, EOFError, OSError, struct.error, StopIteration) as e:
            why = str(e) or type(e).__name__
            raise LogFormatError(
                f"{path}: not an MCAP file, or cut before its header ({why})"
            ) from None
        topics: dict[int, str] = {}
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, OSError, struct.error):
                return  # a truncated tail: the writer never wrote the rest
            if isinstance(rec, McapChannel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message):
                yield version, topics[rec.channel_id], rec.log_time, rec.data


def mission_name(path: Path) -> str | None:
    """The mission named in the log's metadata; None when there is none or the file is truncated
    (its summary section, which indexes the metadata, was never written)."""
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as fh:
            for md in make_reader(fh).iter_metadata():
                if md.name == "flightapp" and "mission" in md.metadata:
                    return str(md.metadata["mission"])
    except Exception:  # (mcap raises assorted errors on a file without a summary)
        return None
    return None


def _decode_v1_gate(data: bytes) -> GateRecord:
    # v1: {body: {reason: n, ..., "reacquired": n}}
    return GateRecord.of_counts(msgspec.json.decode(data, type=dict[str, dict[str, int]]))


def read_log(path: Path, topics: set[str] | None = None) -> Iterator[LogRecord]:
    """Every record of the log's known channels (CHANNELS; others are left out), decoded to its
    type, in log order. Raises LogFormatError naming the file, the channel, the log time and the
    field of a record that does not decode; LogVersionError for a version it does not read."""
    path = Path(path)
    decoders = {topic: ch.decoder() for topic, ch in CHANNELS.items()}
    for version, topic, t_ns, data in _messages(path):
        if topics is not None and topic not in topics:
            continue
        dec = decoders.get(topic)
        if dec is None:
            continue
        try:
            rec = (
                _decode_v1_gate(data) if version == 1 and topic == GATE.topic else dec.decode(data)
            )
        except msgspec.DecodeError as e:
            raise LogFormatError(
                f"{path}: {topic} record at t={t_ns / 1e9:.3f} s (schema v{version}): {e}"
            ) from None
        yield LogRecord(topic, t_ns / 1e9, rec)


def read_channel(path: Path, channel: Channel[R]) -> Iterator[tuple[float, R]]:
    """(log time, record) of one channel, typed."""
    for rec in read_log(path, {channel.topic}):
        assert isinstance(rec.data, channel.type)
        yield rec.t, rec.data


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
