"""ident.annotate: ``ident fit LOG --annotate OUT.mcap`` -- the recording plus the results.

The annotated copy is read back with the mcap library and with the TypeScript
@mcap/core (``tests/interop/annotate_check.mjs`` and ``read_mcap.mjs``, run with node;
skipped without node, a failure under IDENT_REQUIRE_ALL=1): every original message is
there unchanged, every channel's schema is a valid JSON Schema that its messages
satisfy, and every fitted value, residual and parameter equals the API's.
"""

from __future__ import annotations

import base64
import json
import subprocess
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import ros_fixtures as rf
from conftest import DATA, LOGS
from mcap.reader import make_reader
from test_interop import _node, read_with_mcap_core

import ident
from ident.annotate import TOPICS, annotation_messages, axis_fields, write_annotated
from ident.cli import main
from ident.errors import LogReadError, OutputError, UsageError
from ident.events import detect_events
from ident.mapped import identify_mapped
from ident.results import FileResult

CHECKER = Path(__file__).resolve().parent / "interop" / "annotate_check.mjs"
TOL = 1e-9


# --------------------------------------------------------------------------- helpers
def read_back(path: Path) -> dict:
    """Channels (with schemas), messages, attachments and metadata of ``path`` (mcap).

    Read record by record (CRCs checked), so files without a summary read too; the
    mcap library's indexed reader must agree on the messages where there is one.
    """
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages, attachments, metadata = {}, {}, [], [], []
    profile = None
    with open(path, "rb") as fh:
        for r in StreamReader(fh, validate_crcs=True).records:
            if isinstance(r, Header):
                profile = r.profile
            elif isinstance(r, Schema):
                schemas[r.id] = (r.name, r.encoding, bytes(r.data))
            elif isinstance(r, Channel):
                channels[r.id] = {
                    "topic": r.topic,
                    "message_encoding": r.message_encoding,
                    "metadata": dict(r.metadata),
                    "schema": schemas.get(r.schema_id),
                }
            elif isinstance(r, Message):
                ch = channels[r.channel_id]
                messages.append(
                    {
                        "topic": ch["topic"],
                        "schema": ch["schema"],
                        "message_encoding": ch["message_encoding"],
                        "log_time": r.log_time,
                        "publish_time": r.publish_time,
                        "sequence": r.sequence,
                        "data": bytes(r.data),
                    }
                )
            elif isinstance(r, Attachment):
                attachments.append((r.name, r.media_type, r.log_time, r.create_time, bytes(r.data)))
            elif isinstance(r, Metadata):
                metadata.append((r.name, dict(r.metadata)))
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        if reader.get_summary() is not None:
            indexed = sorted((ch.topic, m.log_time, m.sequence, m.data) for _s, ch, m in
                             reader.iter_messages())  # fmt: skip
            assert indexed == sorted(
                (m["topic"], m["log_time"], m["sequence"], m["data"]) for m in messages
            )
    return {
        "channels": channels,
        "messages": messages,
        "attachments": attachments,
        "metadata": metadata,
        "profile": profile,
    }


def _original_key(m: dict) -> tuple:
    return (
        m["topic"],
        m["schema"],
        m["message_encoding"],
        m["log_time"],
        m["publish_time"],
        m["sequence"],
        m["data"],
    )


def _by_topic(back: dict, topic: str) -> list[tuple[int, dict]]:
    return [(m["log_time"], json.loads(m["data"])) for m in back["messages"] if m["topic"] == topic]


def assert_copy_complete(original: Path, annotated: Path) -> dict:
    """Every original record is in the copy, unchanged; returns the copy read back."""
    src, out = read_back(original), read_back(annotated)
    kept = [m for m in out["messages"] if m["topic"] not in TOPICS]
    assert sorted(map(_original_key, kept)) == sorted(map(_original_key, src["messages"]))
    assert len(kept) == len(src["messages"])
    assert out["attachments"] == src["attachments"]
    assert out["metadata"] == src["metadata"]
    assert out["profile"] == src["profile"]
    src_channels = sorted(
        (c["topic"], c["message_encoding"], tuple(c["metadata"].items()), c["schema"])
        for c in src["channels"].values()
    )
    kept_channels = sorted(
        (c["topic"], c["message_encoding"], tuple(c["metadata"].items()), c["schema"])
        for c in out["channels"].values()
        if c["topic"] not in TOPICS
    )
    assert kept_channels == src_channels
    return out


def assert_schemas_valid(back: dict) -> None:
    """Each JSON-schema channel's schema is a valid JSON Schema its messages satisfy."""
    validators = {}
    for c in back["channels"].values():
        if c["topic"] in TOPICS:
            assert c["message_encoding"] == "json"
            assert c["schema"] is not None and c["schema"][1] == "jsonschema"
        if c["schema"] is None or c["schema"][1] != "jsonschema":
            continue
        schema = json.loads(c["schema"][2])
        cls = jsonschema.validators.validator_for(schema)
        cls.check_schema(schema)
        validators[c["schema"]] = cls(schema)
    assert set(TOPICS) <= {c["topic"] for c in back["channels"].values()}
    for m in back["messages"]:
        if m["schema"] in validators:
            validators[m["schema"]].validate(json.loads(m["data"]))


def assert_fit_matches(back: dict, file_result: FileResult, t0_ns: int) -> None:
    """/ident/fit and /ident/residual equal the result's fitted values, per entity."""
    fits, resids = _by_topic(back, "/ident/fit"), _by_topic(back, "/ident/residual")
    fitted = [e for e in file_result.entities if e.fit is not None]
    assert fitted
    assert len(fits) == len(resids) == sum(e.fit.experiment.t.size for e in fitted)
    for e in fitted:
        fields = axis_fields(e)
        t = np.asarray(e.fit.experiment.t)
        order = np.argsort(t, kind="stable")
        for topic_msgs, values in ((fits, e.fit.fittedvalues), (resids, e.fit.resid)):
            mine = [(lt, m) for lt, m in topic_msgs if m["entity"] == e.entity]
            mine.sort(key=lambda x: x[1]["t_s"])
            assert len(mine) == t.size
            got_t = np.array([m["t_s"] for _lt, m in mine])
            np.testing.assert_allclose(got_t, t[order], rtol=0, atol=TOL)
            got = np.array([[m[f] for f in fields] for _lt, m in mine], dtype=float)
            np.testing.assert_allclose(got, np.asarray(values)[order], rtol=0, atol=TOL)
            lts = np.array([lt for lt, _m in mine], dtype=np.int64)
            np.testing.assert_array_equal(lts, t0_ns + np.round(t[order] * 1e9).astype(np.int64))


def assert_parameters_match(back: dict, file_result: FileResult) -> None:
    params = _by_topic(back, "/ident/parameters")
    for e in file_result.entities:
        rows = e.rows()
        mine = [m for _lt, m in params if m["entity"] == e.entity]
        assert len(mine) == len(rows) * (2 if e.fit is not None else 1)
        for row in rows:
            got = [m for m in mine if m["configuration"] == row["configuration"]]
            assert got
            for key, value in row.items():
                if key in ("file", "entity", "configuration", "timing"):
                    continue
                for m in got:
                    if isinstance(value, float) and np.isnan(value):
                        assert m[key] is None, key
                    else:
                        assert m[key] == pytest.approx(value, abs=TOL, rel=0), key


# --------------------------------------------------------------------------- ident logs
@pytest.fixture(scope="module")
def rifter(tmp_path_factory):
    out = tmp_path_factory.mktemp("annotate") / "rifter_ab.annotated.mcap"
    src = LOGS / "rifter_ab.mcap"
    assert main(["fit", str(src), "--annotate", str(out), "-o", str(out) + ".txt"]) == 0
    return src, out


def test_ident_log_copy_is_complete_and_results_match(rifter):
    src, out = rifter
    back = assert_copy_complete(src, out)
    assert_schemas_valid(back)
    result = ident.identify(src).files[0]
    with open(src, "rb") as fh:
        t0 = min(m.log_time for _s, _c, m in make_reader(fh).iter_messages())
    assert_fit_matches(back, result, t0)
    assert_parameters_match(back, result)
    (entity,) = result.entities
    assert axis_fields(entity) == ("vx", "vy", "vz")
    # every fitted sample sits at the log time of the /ship/state message it was fitted to
    states = {m["log_time"] for m in back["messages"] if m["topic"] == "/ship/state"}
    fit_times = {lt for lt, _m in _by_topic(back, "/ident/fit")}
    assert fit_times <= states and len(fit_times) == entity.fit.experiment.t.size
    # the segments, one message each at its start, with its status and samples
    segs = _by_topic(back, "/ident/segments")
    assert [m["status"] for _lt, m in segs] == [s.status for s in entity.segments]
    assert [m["n_samples"] for _lt, m in segs] == [s.n_samples for s in entity.segments]
    assert [lt for lt, _m in segs] == [t0 + round(s.t_start_s * 1e9) for s in entity.segments]
    # both configurations (hull, afterburner) with tau and VMAX and their errors
    names = {m["configuration"] for _lt, m in _by_topic(back, "/ident/parameters")}
    assert names == {c.name for c in entity.configurations} and len(names) == 2


def test_mcap_core_reads_the_annotated_copy(rifter):
    _, out = rifter
    node = _node()
    proc = subprocess.run(
        [node, str(CHECKER), str(out)], capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    back = read_back(out)
    by_topic = {}
    for c in doc["channels"]:
        by_topic[c["topic"]] = c
        assert c["schema_encoding"] == "jsonschema", c["topic"]
        schema = json.loads(c["schema_data"])
        jsonschema.validators.validator_for(schema).check_schema(schema)
    assert set(TOPICS) <= set(by_topic)
    for topic in TOPICS:
        assert by_topic[topic]["message_encoding"] == "json"
    counts = {}
    for m in back["messages"]:
        counts[m["topic"]] = counts.get(m["topic"], 0) + 1
    assert doc["message_counts"] == counts
    # and message by message, both of @mcap/core's readers agree with the mcap library
    ours = sorted((m["topic"], m["log_time"], m["sequence"], m["data"]) for m in back["messages"])
    for mode in ("stream", "indexed"):
        theirs = sorted(
            (m["topic"], int(m["log_time"]), m["sequence"], base64.b64decode(m["data_b64"]))
            for m in read_with_mcap_core(out, mode)
        )
        assert theirs == ours


def test_fleet_log_every_entity(tmp_path):
    src = LOGS / "seed_fleet.mcap"
    result = ident.identify(src).files[0]
    out = tmp_path / "fleet.mcap"
    n = write_annotated(src, out, result)
    back = assert_copy_complete(src, out)
    assert n == sum(1 for m in back["messages"] if m["topic"] in TOPICS)
    assert_schemas_valid(back)
    with open(src, "rb") as fh:
        t0 = min(m.log_time for _s, _c, m in make_reader(fh).iter_messages())
    assert_fit_matches(back, result, t0)
    assert_parameters_match(back, result)
    assert {m["entity"] for _lt, m in _by_topic(back, "/ident/fit")} == {
        e.entity for e in result.entities if e.fit is not None
    }


# --------------------------------------------------------------------------- mapped
def test_ros2_recording_by_preset(tmp_path):
    robot = rf.random_robot(0, np.random.default_rng(1))
    src = tmp_path / "diff_drive.mcap"
    rf.write_ros2(src, [robot])
    out = tmp_path / "annotated.mcap"
    argv = ["fit", str(src), "--preset", "ros2-diff-drive", "--annotate", str(out)]
    assert main([*argv, "-o", str(tmp_path / "fit.txt")]) == 0
    back = assert_copy_complete(src, out)
    assert_schemas_valid(back)
    result = identify_mapped(src, preset="ros2-diff-drive").files[0]
    assert [e.entity for e in result.entities] == ["linear.x", "angular.z"]
    from ident.mapping import read_mapped, resolve_preset

    commands, states, t = resolve_preset("ros2-diff-drive", None, None, None)
    t0 = read_mapped(src, command=commands, state=states, time=t).t0_ns
    assert_fit_matches(back, result, t0)
    assert_parameters_match(back, result)
    for e in result.entities:
        assert axis_fields(e) == ("output",)
    # each fitted sample lands on the log time of its /odom message
    odom = {m["log_time"] for m in back["messages"] if m["topic"] == "/odom"}
    assert {lt for lt, _m in _by_topic(back, "/ident/fit")} <= odom
    gains = {m["entity"]: m["gain"] for _lt, m in _by_topic(back, "/ident/parameters")}
    assert gains["linear.x"] == pytest.approx(result.entities[0].hull.gain.value, abs=TOL)
    assert abs(gains["linear.x"] - robot.linear.gain) < 0.05


# --------------------------------------------------------------------------- events
class _WithEvents:
    """An EntityResult that carries ``events`` (as the events branch's results will)."""

    def __init__(self, result, events):
        self._result = result
        self.events = events

    def __getattr__(self, name):
        return getattr(self._result, name)


def test_events_are_written_when_the_result_has_them(tmp_path):
    src = LOGS / "rifter_ab.mcap"
    result = ident.identify(src).files[0]
    (entity,) = result.entities
    t = np.arange(0.0, 20.0, 0.1)
    v = np.zeros((t.size, 3))
    v[100:, 0] = 50.0 * np.exp(-(t[100:] - 10.0) / 2.0)  # a kick that relaxes back
    v += np.random.default_rng(3).normal(0.0, 0.05, v.shape)
    events = detect_events(t, velocity=v)
    assert events, "the kick should be found"
    wrapped = FileResult(path=result.path, entities=(_WithEvents(entity, tuple(events)),))
    out = tmp_path / "events.mcap"
    write_annotated(src, out, wrapped)
    back = read_back(out)
    assert_schemas_valid(back)
    got = _by_topic(back, "/ident/events")
    assert [m["kind"] for _lt, m in got] == [
        e.kind for e in sorted(events, key=lambda e: e.t_start_s)
    ]
    for lt, m in got:
        assert m["entity"] == entity.entity
        assert lt == 1_000_000_000 + round(m["t_start_s"] * 1e9)
    # without events the channel exists (schema registered) and holds nothing
    assert _by_topic(read_back(rifter_copy(tmp_path, src, result)), "/ident/events") == []


def rifter_copy(tmp_path, src, result):
    out = tmp_path / "plain.mcap"
    write_annotated(src, out, result)
    return out


# --------------------------------------------------------------------------- records
@pytest.mark.parametrize("name", ["OneAttachment", "OneMetadata", "OneSchemalessMessage"])
def test_attachments_metadata_and_schemaless_channels_copied(tmp_path, name):
    src = next((DATA / "mcap-conformance" / name).glob("*.mcap"))
    out = tmp_path / "copy.mcap"
    assert write_annotated(src, out, FileResult(path=str(src), entities=())) == 0
    assert_copy_complete(src, out)


# --------------------------------------------------------------------------- bad input
def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_bad_inputs_exit_2_and_write_nothing(tmp_path, capsys):
    src = LOGS / "rifter_ab.mcap"
    once = tmp_path / "once.mcap"
    assert main(["fit", str(src), "--annotate", str(once), "-o", str(tmp_path / "f.txt")]) == 0
    capsys.readouterr()
    cases = [
        (["fit", str(once), "--annotate", str(tmp_path / "twice.mcap")], "already holds topic"),
        (
            ["fit", str(src), str(LOGS / "orbit.mcap"), "--annotate", str(tmp_path / "x.mcap")],
            "--annotate takes one MCAP recording",
        ),
        (["fit", str(src), "--annotate", str(tmp_path / "no" / "x.mcap")], "cannot write"),
    ]
    for argv, message in cases:
        before = _leftovers(tmp_path)
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
        assert _leftovers(tmp_path) == before


def test_table_cannot_be_annotated(tmp_path, capsys):
    csv = DATA / "tclab" / "validation.csv"
    head = csv.read_text().splitlines()[0].split(",")
    argv = ["fit", str(csv), "--time-col", head[0], "--input-col", head[1]]
    argv += ["--output-col", head[2], "--annotate", str(tmp_path / "x.mcap")]
    assert main(argv) == 2
    assert "--annotate takes one MCAP recording" in capsys.readouterr().err
    assert _leftovers(tmp_path) == []


def test_unreadable_and_corrupt_sources(tmp_path):
    src = LOGS / "rifter_ab.mcap"
    result = ident.identify(src).files[0]
    out = tmp_path / "out.mcap"
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogReadError, match=r"bad\.mcap: not an MCAP file"):
        write_annotated(bad, out, result)
    data = bytearray(src.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = bytes(64)  # inside the first chunk
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=r"corrupt\.mcap"):
        write_annotated(corrupt, out, result)
    with pytest.raises(LogReadError, match=r"missing\.mcap: cannot read"):
        write_annotated(tmp_path / "missing.mcap", out, result)
    with pytest.raises(UsageError, match="not the recording itself"):
        write_annotated(bad, bad, result)
    with pytest.raises(OutputError, match="cannot write"):
        write_annotated(src, tmp_path / "none" / "out.mcap", result)
    assert _leftovers(tmp_path) == ["bad.mcap", "corrupt.mcap"]


def test_annotation_messages_are_in_log_time_order():
    result = ident.identify(LOGS / "rifter_ab.mcap").files[0]
    msgs = annotation_messages(result, 5)
    times = [lt for lt, _topic, _m in msgs]
    assert times == sorted(times) and min(times) >= 5
    assert {topic for _lt, topic, _m in msgs} == set(TOPICS) - {"/ident/events"}
