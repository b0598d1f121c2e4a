"""logformat: the schemas ``ident schema`` prints are the ones the writer registers."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from ident.cli import main
from ident.errors import ConfigError
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    FORMAT_VERSION,
    MODULE_TOPIC,
    PROFILE,
    SCHEMAS,
    STATE_TOPIC,
    schema_document,
)
from ident.write import LogWriter

_MESSAGES = {
    STATE_TOPIC: {"entity": "a", "velocity": [0.0, 0.0, 0.0]},
    COMMAND_TOPIC: {"entity": "a", "direction": [1.0, 0.0, 0.0], "speed_fraction": 1.0},
    MODULE_TOPIC: {
        "entity": "a",
        "module": "ab",
        "active": True,
        "mass_addition_kg": 5e5,
        "thrust_n": 1.5e6,
        "speed_factor": 1.35,
    },
    ATTRIBUTES_TOPIC: {"entity": "a", "mass_kg": 1.0e6},
}


def _registered(path) -> dict[str, tuple[str, str, dict]]:
    """topic -> (schema name, schema encoding, schema) as written in an MCAP file."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    out = {}
    for ch in summary.channels.values():
        sc = summary.schemas[ch.schema_id]
        out[ch.topic] = (sc.name, sc.encoding, json.loads(sc.data))
    return out


def test_schema_without_name_lists_what_the_writer_registers(tmp_path, capsys):
    assert main(["schema"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format_version"] == FORMAT_VERSION and doc["profile"] == PROFILE
    printed = {s["topic"]: (s["name"], s["encoding"], s["schema"]) for s in doc["schemas"]}
    assert list(printed) == list(SCHEMAS)
    path = tmp_path / "log.mcap"
    with LogWriter(path) as w:  # one message per topic registers every schema
        for i, topic in enumerate(SCHEMAS):
            w.write(topic, i, _MESSAGES[topic])
    registered = _registered(path)
    assert set(registered) == set(SCHEMAS)
    assert registered == printed


@pytest.mark.parametrize("topic", list(SCHEMAS))
def test_schema_by_name_or_topic(topic, capsys):
    name = SCHEMAS[topic][0]
    assert main(["schema", name]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["schema", topic]) == 0
    assert json.loads(capsys.readouterr().out) == by_name == SCHEMAS[topic][1]


def test_unknown_schema_is_a_usage_error(capsys):
    assert main(["schema", "ident.Nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'ident.Nope'" in err and "ident.ShipState" in err
    with pytest.raises(ConfigError, match="ident.Nope"):
        schema_document("ident.Nope")
