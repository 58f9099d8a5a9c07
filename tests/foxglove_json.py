"""Foxglove messages (protobuf, as the SDK encodes them) against Foxglove's published JSON
Schemas (tests/foxglove_jsonschema, from the npm package @foxglove/schemas): a message that
leaves out a field the JSON schema requires is legal in protobuf and wrong once re-encoded
to JSON, which this re-encoding keeps visible (unset sub-messages are absent)."""
from __future__ import annotations

import base64
import json
from functools import lru_cache
from pathlib import Path

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FieldDescriptor

SCHEMAS = Path(__file__).resolve().parent / "foxglove_jsonschema"
_TIMES = {"google.protobuf.Timestamp", "google.protobuf.Duration"}


def decoder(schema_name: str, schema_data: bytes):
    """A protobuf class for a Foxglove schema from the FileDescriptorSet the SDK sends."""
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def as_json(message) -> dict:
    """A decoded protobuf message as Foxglove's JSON encoding has it."""
    if message.DESCRIPTOR.full_name in _TIMES:
        return {"sec": message.seconds, "nsec": message.nanos}
    out = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        if field.is_repeated:
            out[field.name] = [_value(field, v) for v in value]
        elif field.has_presence and not message.HasField(field.name):
            continue
        else:
            out[field.name] = _value(field, value)
    return out


def _value(field, value):
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        return as_json(value)
    if field.type == FieldDescriptor.TYPE_BYTES:
        return base64.b64encode(value).decode()
    return value


@lru_cache(maxsize=None)
def validator(schema_name: str) -> jsonschema.Draft7Validator:
    return jsonschema.Draft7Validator(json.loads((SCHEMAS / f"{schema_name}.json").read_text()))


def validate(schema_name: str, schema_data: bytes, data: bytes) -> None:
    """Decode one message of a Foxglove channel and validate it against Foxglove's JSON schema."""
    validator(schema_name).validate(as_json(_decoder(schema_name, schema_data).FromString(data)))


@lru_cache(maxsize=None)
def _decoder(schema_name: str, schema_data: bytes):
    return decoder(schema_name, schema_data)
