"""The ident log format, version 1.1 (docs/log-format.md): topics, schema names, JSON Schemas.

An ident log is an MCAP file of JSON messages with JSON Schema schemas. A message's
time is its MCAP ``log_time`` (integer ns). Units are SI.

=====================  ======================  ============================================
topic                  schema name             fields
=====================  ======================  ============================================
``/ship/state``        ``ident.ShipState``     entity; velocity [m/s] and/or position [m];
                                               tick? (1.1: server tick number)
``/ship/command``      ``ident.ShipCommand``   entity; direction; speed_fraction; mode?
``/ship/module``       ``ident.ModuleEvent``   entity; module; active; mass_addition_kg;
                                               thrust_n; speed_factor
``/ship/attributes``   ``ident.ShipAttributes`` entity; type_name?, mass_kg?,
                                               inertia_modifier?, max_velocity_mps?
=====================  ======================  ============================================

Version 1.1 adds the optional integer ``tick`` to ``/ship/state`` (the server's tick
number; simulation time = tick * tick length, exact under time dilation) and the
command mode ``warp``. It is backwards compatible: a 1.0 reader ignores the field, and
1.0 logs (without it) are valid 1.1 logs.

This module holds no I/O; :mod:`ident.write` and :mod:`ident.read` use it.
"""

from __future__ import annotations

import json

FORMAT_VERSION = 1
#: Full version of the format, ``major.minor`` (minor revisions are backwards compatible).
FORMAT_REVISION = "1.1"
PROFILE = "ident"

STATE_TOPIC = "/ship/state"
COMMAND_TOPIC = "/ship/command"
MODULE_TOPIC = "/ship/module"
ATTRIBUTES_TOPIC = "/ship/attributes"

MODES = ("goto", "align", "approach", "orbit", "stop", "keep_range", "warp")

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_ENTITY = {"type": ["string", "integer"], "description": "entity id"}

SCHEMAS: dict[str, tuple[str, dict]] = {
    STATE_TOPIC: (
        "ident.ShipState",
        {
            "type": "object",
            "properties": {
                "entity": _ENTITY,
                "velocity": {**_VEC3, "description": "m/s"},
                "position": {**_VEC3, "description": "m"},
                "tick": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "server tick number (format 1.1); sim time = tick * tick length",
                },
            },
            "required": ["entity"],
            "anyOf": [{"required": ["velocity"]}, {"required": ["position"]}],
        },
    ),
    COMMAND_TOPIC: (
        "ident.ShipCommand",
        {
            "type": "object",
            "properties": {
                "entity": _ENTITY,
                "direction": {**_VEC3, "description": "normalised by the reader; zero = stop"},
                "speed_fraction": {"type": "number", "minimum": 0, "maximum": 1},
                "mode": {"type": "string", "enum": list(MODES)},
            },
            "required": ["entity", "direction", "speed_fraction"],
        },
    ),
    MODULE_TOPIC: (
        "ident.ModuleEvent",
        {
            "type": "object",
            "properties": {
                "entity": _ENTITY,
                "module": {"type": "string"},
                "active": {"type": "boolean"},
                "mass_addition_kg": {"type": "number"},
                "thrust_n": {"type": "number"},
                "speed_factor": {"type": "number", "description": "fraction (speedFactor/100)"},
            },
            "required": [
                "entity",
                "module",
                "active",
                "mass_addition_kg",
                "thrust_n",
                "speed_factor",
            ],
        },
    ),
    ATTRIBUTES_TOPIC: (
        "ident.ShipAttributes",
        {
            "type": "object",
            "properties": {
                "entity": _ENTITY,
                "type_name": {"type": "string"},
                "mass_kg": {"type": "number"},
                "inertia_modifier": {"type": "number"},
                "max_velocity_mps": {"type": "number"},
            },
            "required": ["entity"],
        },
    ),
}

SCHEMA_NAMES = {topic: name for topic, (name, _) in SCHEMAS.items()}


def schema_bytes(topic: str) -> bytes:
    """The JSON Schema of ``topic``, as bytes for an MCAP Schema record."""
    return json.dumps(SCHEMAS[topic][1], sort_keys=True).encode()


def schema_document(name: str | None = None) -> dict:
    """The JSON Schemas of the log format, as ``ident schema [NAME]`` prints them.

    Parameters
    ----------
    name : str, optional
        A schema name (``ident.ShipState``) or a topic (``/ship/state``).

    Returns
    -------
    dict
        With ``name``: that JSON Schema, exactly as the writer registers it. Without:
        ``{"format_version", "profile", "schemas": [{"topic", "name", "encoding",
        "schema"}, ...]}`` for every topic.

    Raises
    ------
    ConfigError
        ``name`` is neither a schema name nor a topic (the message lists them).
    """
    if name is None:
        return {
            "format_version": FORMAT_VERSION,
            "profile": PROFILE,
            "schemas": [
                {
                    "topic": t,
                    "name": n,
                    "encoding": "jsonschema",
                    "schema": json.loads(schema_bytes(t)),
                }
                for t, (n, _) in SCHEMAS.items()
            ],
        }
    for topic, (schema_name, _) in SCHEMAS.items():
        if name in (topic, schema_name):
            return json.loads(schema_bytes(topic))
    from ident.errors import ConfigError

    known = ", ".join(n for n, _ in SCHEMAS.values())
    raise ConfigError(f"schema {name!r}: unknown; the schemas are {known} (or their topics)")
