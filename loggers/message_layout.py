"""Protobuf schemas of the recorded channels and the fixed byte layout of their messages.

A loop channel's message has one ``double`` field per quantity, numbered 1, 2, ... in order. Written
with every field present, each message has the same bytes at the same places: field ``n`` is its tag
(``n << 3 | 1``, one byte up to 15, two up to 2047) followed by the 8-byte little-endian value. So a
block of messages, and the MCAP message records around them, is one numpy structured array
(:func:`message_record_dtype`), built and parsed without a per-message loop. Any protobuf reader
decodes these bytes; a reader built from the schema inside the file needs nothing from this module.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopSchema", "loop_schema", "event_schema", "fixed_layout_of", "message_record_dtype",
           "expected_tag", "quantity_of",
           "MESSAGE_RECORD_HEADER_BYTES", "EVENT_TOPIC", "EVENT_SCHEMA_NAME"]

#: opcode (1) + record length (8) + channel id (2) + sequence (4) + log time (8) + publish time (8)
MESSAGE_RECORD_HEADER_BYTES = 31
MAX_FIELDS = 2047
EVENT_TOPIC = "events"
EVENT_SCHEMA_NAME = "workbench.Event"
_IDENTIFIER = re.compile(r"[a-z][a-z0-9_]*\Z")
_DOUBLE = 1  # FieldDescriptorProto.TYPE_DOUBLE
_STRING = 9  # FieldDescriptorProto.TYPE_STRING


@dataclass(frozen=True)
class LoopSchema:
    """The protobuf schema of one loop channel: ``name`` (full message name), ``data`` (a serialized
    FileDescriptorSet) and the ``fields`` (quantities) in field-number order."""

    name: str
    data: bytes
    fields: tuple


def quantity_of(topic: str, signal: str) -> str:
    """The protobuf field name of ``signal`` (``x/pos`` on topic ``x/position_loop`` -> ``pos``)."""
    axis = topic.split("/", 1)[0]
    prefix = axis + "/"
    if not signal.startswith(prefix):
        raise ValueError(f"signal {signal!r} does not belong on topic {topic!r}: its name must start with {prefix!r}")
    quantity = signal[len(prefix):]
    if not _IDENTIFIER.match(quantity):
        raise ValueError(f"signal {signal!r}: the quantity {quantity!r} must be lower case letters, digits and _, "
                         "starting with a letter")
    return quantity


def _message_name(topic: str) -> str:
    loop = topic.split("/")[-1]
    words = re.split(r"[^A-Za-z0-9]+", loop)
    name = "".join(word[:1].upper() + word[1:] for word in words if word) or "Loop"
    return name if name[0].isalpha() else "Loop" + name


def _file_descriptor_set(package: str, message: str, fields: list) -> bytes:
    from google.protobuf import descriptor_pb2

    files = descriptor_pb2.FileDescriptorSet()
    proto = files.file.add()
    proto.name = f"{package.replace('.', '/')}/{message}.proto"
    proto.package = package
    proto.syntax = "proto3"
    descriptor = proto.message_type.add()
    descriptor.name = message
    for number, (name, kind) in enumerate(fields, start=1):
        field = descriptor.field.add()
        field.name = name
        field.number = number
        field.type = kind
        field.label = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
    return files.SerializeToString()


def loop_schema(topic: str, signals) -> LoopSchema:
    """The schema of a loop channel on ``topic`` carrying ``signals`` (``axis/quantity`` names)."""
    quantities = [quantity_of(topic, signal) for signal in signals]
    if len(set(quantities)) != len(quantities):
        raise ValueError(f"topic {topic!r}: a signal is named twice")
    if not 1 <= len(quantities) <= MAX_FIELDS:
        raise ValueError(f"topic {topic!r}: a channel holds 1 to {MAX_FIELDS} signals, got {len(quantities)}")
    axis = topic.split("/", 1)[0]
    package = "workbench" if not _IDENTIFIER.match(axis) else f"workbench.{axis}"
    message = _message_name(topic)
    data = _file_descriptor_set(package, message, [(name, _DOUBLE) for name in quantities])
    return LoopSchema(name=f"{package}.{message}", data=data, fields=tuple(quantities))


def event_schema() -> LoopSchema:
    """The schema of the ``events`` channel: ``axis``, ``kind``, ``detail`` (strings)."""
    data = _file_descriptor_set("workbench", "Event", [("axis", _STRING), ("kind", _STRING), ("detail", _STRING)])
    return LoopSchema(name=EVENT_SCHEMA_NAME, data=data, fields=("axis", "kind", "detail"))


def _tag_bytes(number: int) -> int:
    return 1 if number < 16 else 2


def message_record_dtype(field_count: int) -> np.dtype:
    """The packed dtype of one MCAP message record whose message has ``field_count`` doubles.

    Fields ``opcode``, ``length``, ``channel_id``, ``sequence``, ``log_time``, ``publish_time``, then
    ``tag{n}`` and ``v{n}`` for n = 1 .. field_count (``tag{n}`` is u1 or little-endian u2).
    """
    names = ["opcode", "length", "channel_id", "sequence", "log_time", "publish_time"]
    formats = ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"]
    offsets = [0, 1, 9, 11, 15, 23]
    offset = MESSAGE_RECORD_HEADER_BYTES
    for number in range(1, field_count + 1):
        width = _tag_bytes(number)
        names += [f"tag{number}", f"v{number}"]
        formats += ["u1" if width == 1 else "<u2", "<f8"]
        offsets += [offset, offset + width]
        offset += width + 8
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": offset})


def expected_tag(number: int) -> int:
    """The tag of double field ``number`` as the integer its tag bytes read as (little-endian)."""
    key = (number << 3) | 1
    if number < 16:
        return key
    return (key & 0x7F | 0x80) | ((key >> 7) << 8)


def fixed_layout_of(schema_name: str, schema_data: bytes):
    """The quantities of a schema whose message is only doubles numbered 1..k in order, else ``None``.

    Such messages can be decoded with :func:`message_record_dtype`; any other schema goes through the
    protobuf library.
    """
    from google.protobuf import descriptor_pb2

    files = descriptor_pb2.FileDescriptorSet()
    try:
        files.ParseFromString(schema_data)
    except Exception:  # noqa: BLE001 - any parse failure means "not a layout we know"
        return None
    for proto in files.file:
        for descriptor in proto.message_type:
            full_name = f"{proto.package}.{descriptor.name}" if proto.package else descriptor.name
            if full_name != schema_name:
                continue
            fields = sorted(descriptor.field, key=lambda field: field.number)
            if not fields or any(field.number != index or field.type != _DOUBLE or field.label == 3
                                 for index, field in enumerate(fields, start=1)):
                return None
            return tuple(field.name for field in fields)
    return None
