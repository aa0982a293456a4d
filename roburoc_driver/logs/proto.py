"""Protobuf on the logs' channels: schemas of the project's own compact records (built as a
FileDescriptorSet, as MCAP and Foxglove expect), the Foxglove SDK's well-known schemas, and
one decoder per channel (protobuf with the channel's own schema, or JSON).

Readers decode a protobuf channel with the schema the file carries, so they read through
the same definitions the writer used (the SDK's classes for the well-known ones)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from roburoc_driver.errors import ConfigError

Decoder = Callable[[bytes], Any]
_F = descriptor_pb2.FieldDescriptorProto
TYPES = {"double": _F.TYPE_DOUBLE, "bytes": _F.TYPE_BYTES, "uint32": _F.TYPE_UINT32}


def file_descriptor_set(
    package: str, messages: dict[str, list[tuple[str, int, str, bool]]], root: str
) -> bytes:
    """A FileDescriptorSet (proto3) of ``messages``: name -> [(field, number, type, repeated)],
    where type is a scalar of :data:`TYPES` or another message's name."""
    fd = descriptor_pb2.FileDescriptorProto(name=f"{package}/{root}.proto", package=package)
    fd.syntax = "proto3"
    for name, fields in messages.items():
        m = fd.message_type.add(name=name)
        for fname, number, ftype, repeated in fields:
            f = m.field.add(name=fname, number=number, json_name=fname)
            f.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
            if ftype in TYPES:
                f.type = TYPES[ftype]
            else:
                f.type, f.type_name = _F.TYPE_MESSAGE, f".{package}.{ftype}"
    return descriptor_pb2.FileDescriptorSet(file=[fd]).SerializeToString()


def sdk_schema(cls: Any) -> tuple[str, bytes]:
    """(name, FileDescriptorSet) of a ``foxglove.messages`` class."""
    s = cls.get_schema()
    return s.name, bytes(s.data)


def _repeated(f: Any) -> bool:
    rep = getattr(f, "is_repeated", None)  # protobuf >= 6.31; before it, the label
    return bool(rep) if rep is not None else f.label == _F.LABEL_REPEATED


def _to_dict(msg: Any) -> dict[str, Any]:
    """Every field (also those at their default), ints as ints, bytes as bytes."""
    out: dict[str, Any] = {}
    for f in msg.DESCRIPTOR.fields:
        v = getattr(msg, f.name)
        if f.message_type is not None:
            if _repeated(f):
                out[f.name] = [_to_dict(x) for x in v]
            else:
                out[f.name] = _to_dict(v) if msg.HasField(f.name) else None
        elif f.enum_type is not None:
            out[f.name] = list(v) if _repeated(f) else int(v)
        else:
            out[f.name] = list(v) if _repeated(f) else v
    return out


def protobuf_class(schema_name: str, schema_data: bytes) -> Any:
    """The message class of ``schema_name`` from a FileDescriptorSet (a pool per schema)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decoder(message_encoding: str, schema_name: str = "", schema_data: bytes = b"") -> Decoder:
    """bytes -> a dict, for one channel."""
    if message_encoding == "json":
        return json.loads
    if message_encoding == "protobuf":
        try:
            cls = protobuf_class(schema_name, schema_data)
        except Exception as exc:  # a schema this file cannot give a class for
            raise ConfigError(f"cannot decode protobuf schema {schema_name!r}: {exc}") from None
        return lambda data: _to_dict(cls.FromString(data))
    raise ConfigError(f"unsupported message encoding {message_encoding!r}")
