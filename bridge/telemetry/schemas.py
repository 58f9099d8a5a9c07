"""JSON Schemas of the telemetry payloads: one per kind, typed, with units.

Built from the field tables beside the payload code in `bridge.link.wire` (ENVELOPE_FIELDS,
KIND_FIELDS, and the MAVLink dialect for kinds that keep their MAVLink fields), and for the
bridge's own payloads (stats, manifest) from the tables here. msv-log writes them into the
MCAP (one schema per channel, encoding `jsonschema`); `msv-hil view` advertises them to
Foxglove; tests validate every logged message against them (docs/telemetry.md, "Schemas").
"""
from __future__ import annotations

import json
from functools import lru_cache

from bridge.link.wire import ENVELOPE_FIELDS, KIND_FIELDS, TRACKING_VALUES, mavlink_fields, sample_kind

DRAFT = "https://json-schema.org/draft/2020-12/schema"
_COUNTS = {"type": "object", "additionalProperties": {"type": "integer"}}
STATS_FIELDS = {
    "seq": ("integer", "", "sequence number of this stats key"),
    "t_wall": ("number", "s", "when the bridge sent it, Unix time"),
    "final": ("boolean", "", "the last stats of this bridge, sent at exit"),
    "datagrams": ("integer", "", "datagrams decoded"),
    "dropped": ("integer", "", "datagrams dropped by the full receive queue (drop-oldest)"),
    "queue_high_water": ("integer", "", "most datagrams queued at once"),
    "queue_capacity": ("integer", "", "the receive queue's size"),
    "published": (_COUNTS, "", "samples published per key so far (the next seq)"),
    "rejected": (_COUNTS, "", "datagrams that are not MAVLink, by cause"),
    "refused": (_COUNTS, "", "valid frames not published, by cause"),
    "ignored": (_COUNTS, "", "frames that are not telemetry, by message"),
    "peak_rss_kib": ("integer", "KiB", "the bridge's peak resident memory"),
}
_KEY_COUNT = {"type": "object", "required": ["published", "last_seq"], "properties": {
    "published": {"type": "integer", "description": "samples published on this key"},
    "last_seq": {"type": "integer", "description": "seq of the last sample published (published - 1)"}}}
MANIFEST_FIELDS = {
    "sysid": ("integer", "", "the vessel"),
    "bridge": ("string", "", "the bridge's name"),
    "final": ("boolean", "", "sent at the bridge's exit: nothing more will be published"),
    "t_wall": ("number", "s", "when it was made, Unix time"),
    "endpoints": ({"type": "array", "items": {"type": "string"}}, "", "zenoh endpoints the bridge listens on"),
    "keys": ({"type": "object", "additionalProperties": _KEY_COUNT}, "", "per key of the vessel"),
}


def _property(spec: tuple) -> dict:
    kind, unit, meaning = spec
    p = dict(kind) if isinstance(kind, dict) else {"type": kind}
    if p.get("type") == "array" and isinstance(p.get("items"), str):
        n = p.pop("length")
        p.update(items={"type": p["items"]}, minItems=n, maxItems=n)
    p["description"] = f"{meaning} [{unit}]" if unit else meaning
    if unit:
        p["unit"] = unit
    return p


def object_schema(title: str, fields: dict, description: str) -> dict:
    return {"$schema": DRAFT, "title": title, "description": description, "type": "object",
            "properties": {k: _property(v) for k, v in fields.items()}, "required": list(fields)}


@lru_cache(maxsize=None)
def payload_schema(kind: str) -> dict:
    """The schema of samples on <prefix>/<sysid>/<kind> (`tracking/<NAME>`: `msv.tracking.<NAME>`,
    its value's unit, for the names the autopilot sends; `msv.tracking` for others).
    KeyError for a kind that is neither ours nor a MAVLink message."""
    base = sample_kind(kind)
    name = kind.partition("/")[2]
    if base == "tracking" and name in TRACKING_VALUES:
        return _schema(f"msv.tracking.{name}", {**ENVELOPE_FIELDS, "value": TRACKING_VALUES[name]}, True)
    fields = KIND_FIELDS.get(base)
    if fields is None:
        try:
            fields = mavlink_fields(base)
        except AttributeError:
            raise KeyError(kind) from None
    return _schema(f"msv.{base}", {**ENVELOPE_FIELDS, **fields}, base in KIND_FIELDS)


def _schema(title: str, fields: dict, ours: bool) -> dict:
    schema = object_schema(title, fields, f"msv-hil telemetry sample {title} (docs/telemetry.md)")
    # t_sim is filled only for MAVLink messages that carry a time; t_plant_wall only on the plant's
    optional = ("t_plant_wall",) if ours else ("t_sim", "t_plant_wall")
    schema["required"] = [k for k in schema["required"] if k not in optional]
    return schema


STATS_SCHEMA = object_schema("msv.bridge_stats", STATS_FIELDS, "msv-bridge's counters (docs/telemetry.md)")
MANIFEST_SCHEMA = object_schema("msv.manifest", MANIFEST_FIELDS,
                          "what a bridge published for one vessel: per key count and last seq (docs/telemetry.md)")


def schema_for_key(key: str) -> dict | None:
    """The schema of a key's JSON payloads: `<p>/<sysid>/<kind...>`, `<p>/<sysid>/manifest`,
    `<p>-bridge/<name>/stats`; None for a key of none of these forms (raw frames, others' keys)."""
    parts = key.split("/")
    if len(parts) == 3 and parts[0].endswith("-bridge") and parts[2] == "stats":
        return STATS_SCHEMA
    if len(parts) >= 3 and parts[1].isdigit():
        if parts[2:] == ["manifest"]:
            return MANIFEST_SCHEMA
        try:
            return payload_schema("/".join(parts[2:]))
        except KeyError:
            return None
    return None


def encoded(schema: dict) -> bytes:
    return json.dumps(schema, sort_keys=True).encode()
