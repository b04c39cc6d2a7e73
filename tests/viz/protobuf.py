"""Decode a protobuf message with nothing but the schema its channel declares (a FileDescriptorSet),
as Foxglove does: no generated code, no knowledge of the SDK."""

from __future__ import annotations

from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory


@cache
def _message_class(schema_name: str, schema_data: bytes) -> Any:
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode(schema_name: str, schema_data: bytes, data: bytes) -> dict[str, Any]:
    """The message as a dict (proto3 JSON mapping, field names as declared, defaults included)."""
    msg = _message_class(schema_name, schema_data).FromString(data)
    out: dict[str, Any] = json_format.MessageToDict(
        msg, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
    )
    return out
