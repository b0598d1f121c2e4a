"""read: MCAP conformance, ident logs, cut and corrupt files, bad input."""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import DATA
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, IndexType, Writer

from ident.errors import (
    CorruptLogError,
    DataLossWarning,
    EntityNotFoundError,
    IdentError,
    LogReadError,
    SchemaMismatchError,
    TopicNotFoundError,
)
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
    schema_bytes,
)
from ident.read import (
    EntityLog,
    LogInfo,
    inspect,
    read_log,
    read_messages,
    require_topic,
)
from ident.write import LogWriter

CONFORMANCE = DATA / "mcap-conformance"
CONFORMANCE_FILES = sorted(
    p.relative_to(CONFORMANCE).as_posix() for p in CONFORMANCE.glob("*/*.mcap")
)
ROS2 = DATA / "ros2"


# --------------------------------------------------------------------------- helpers
def sample_records(n: int = 1500, seed: int = 7) -> list[tuple[str, int, dict]]:
    """A flight of three entities with interleaved topics (one entity has an int id)."""
    rng = np.random.default_rng(seed)
    entities = ("rifter-1", "merlin-2", 7)
    records: list[tuple[str, int, dict]] = []
    for e in entities:
        records.append(
            (ATTRIBUTES_TOPIC, 0, {"entity": e, "type_name": "Rifter", "mass_kg": 1.067e6})
        )
    for i in range(n):
        t = i * 100_000_000
        for k, e in enumerate(entities):
            if i % 100 == 0:
                go = (i // 100) % 2 == 0
                records.append(
                    (
                        COMMAND_TOPIC,
                        t,
                        {
                            "entity": e,
                            "direction": [3.0, 4.0, 0.0] if go else [0.0, 0.0, 0.0],
                            "speed_fraction": 1.0 if go else 0.0,
                            **({"mode": "goto"} if go else {}),
                        },
                    )
                )
            if i % 500 == 250:
                records.append(
                    (
                        MODULE_TOPIC,
                        t,
                        {
                            "entity": e,
                            "module": "AB",
                            "active": (i // 500) % 2 == 0,
                            "mass_addition_kg": 5e5,
                            "thrust_n": 1.5e6,
                            "speed_factor": 1.35,
                        },
                    )
                )
            v = (rng.normal(size=3) * 50 + [100.0 * k, 0, 0]).tolist()
            msg: dict = {"entity": e, "velocity": v}
            if k != 1:  # merlin-2 reports velocity only
                msg["position"] = (rng.normal(size=3) * 1e5).tolist()
            records.append((STATE_TOPIC, t + 5 + k, msg))
    return records


def write_ident(path: Path, records, *, compression="zstd", chunk_size=64 * 1024) -> Path:
    with LogWriter(path, compression=compression, chunk_size=chunk_size) as log:
        for topic, t, msg in records:
            log.write(topic, t, msg)
    return path


def write_mcap(path: Path, records, *, encoding: str = "json", **writer_options) -> Path:
    """Write with mcap's own Writer: any layout; payloads may be raw bytes."""
    with open(path, "wb") as f:
        writer = Writer(f, **writer_options)
        writer.start(profile="ident", library="test_read")
        channels: dict[str, int] = {}
        for seq, (topic, t, msg) in enumerate(records, 1):
            if topic not in channels:
                name = SCHEMA_NAMES.get(topic, "other.Thing")
                sdata = schema_bytes(topic) if topic in SCHEMA_NAMES else b"{}"
                sid = writer.register_schema(name=name, encoding="jsonschema", data=sdata)
                channels[topic] = writer.register_channel(
                    topic=topic, message_encoding=encoding, schema_id=sid
                )
            data = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
            writer.add_message(channels[topic], log_time=t, data=data, publish_time=t, sequence=seq)
        writer.finish()
    return path


def mcap_messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    """(topic, sequence, log_time, publish_time, data) by mcap's streaming reader."""
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        return [
            (c.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _, c, m in reader.iter_messages(log_time_order=True)
        ]


def as_tuples(messages) -> list[tuple[str, int, int, int, bytes]]:
    return list(
        zip(
            messages.topic.tolist(),
            messages.sequence.tolist(),
            messages.log_time_ns.tolist(),
            messages.publish_time_ns.tolist(),
            messages.data,
            strict=True,
        )
    )


def chunk_indexes(path: Path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def read_quietly(path, **kwargs):
    """read_messages, returning (messages, warnings caught)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        messages = read_messages(path, **kwargs)
    return messages, caught


@pytest.fixture(scope="session")
def records():
    return sample_records()


@pytest.fixture(scope="session")
def logs(tmp_path_factory, records) -> dict[str, Path]:
    """The sample flight written by LogWriter with each compression."""
    root = tmp_path_factory.mktemp("logs")
    return {
        c: write_ident(root / f"flight-{c}.mcap", records, compression=c)
        for c in ("zstd", "lz4", "none")
    }


@pytest.fixture(scope="session")
def big_chunk_logs(tmp_path_factory, records) -> dict[str, Path]:
    """The same flight in 200 KiB chunks: two zstd blocks (128 KiB), four lz4 blocks each."""
    root = tmp_path_factory.mktemp("big")
    return {
        c: write_ident(root / f"flight-{c}.mcap", records, compression=c, chunk_size=200 * 1024)
        for c in ("zstd", "lz4", "none")
    }


# --------------------------------------------------------------------------- conformance
def expected_conformance(path: Path):
    with open(path.with_suffix(".json")) as f:
        listing = json.load(f)["records"]
    schemas, channels, messages = {}, {}, []
    for record in listing:
        fields = dict(record["fields"])
        if record["type"] == "Schema":
            schemas.setdefault(int(fields["id"]), fields["name"])
        elif record["type"] == "Channel":
            channels.setdefault(int(fields["id"]), (fields["topic"], int(fields["schema_id"])))
        elif record["type"] == "Message":
            messages.append(
                (
                    channels[int(fields["channel_id"])][0],
                    int(fields["sequence"]),
                    int(fields["log_time"]),
                    int(fields["publish_time"]),
                    bytes(int(b) for b in fields["data"]),
                )
            )
    messages.sort(key=lambda m: m[2])  # stable: equal log times keep file order
    counts: dict[str, tuple[str, int]] = {}
    for topic, sid in channels.values():
        n = sum(1 for m in messages if m[0] == topic)
        counts[topic] = (schemas.get(sid, "") if sid else "", n)
    return messages, counts


def test_conformance_suite_is_complete(data_dir):
    assert len(CONFORMANCE_FILES) == 416
    assert len(list((data_dir / "mcap-conformance").glob("*/*.json"))) == 416


@pytest.mark.parametrize("name", CONFORMANCE_FILES)
def test_conformance(data_dir, name):
    path = data_dir / "mcap-conformance" / name
    expected, counts = expected_conformance(path)
    messages = read_messages(path)
    assert as_tuples(messages) == expected
    assert messages.warnings == ()
    info = inspect(path)
    assert {t.topic: (t.schema, t.messages) for t in info.topics} == counts
    assert info.entities == ()


# --------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_logwriter_log_reads_as_mcap_reads_it(logs, records, compression):
    path = logs[compression]
    messages = read_messages(path)
    assert len(messages) == len(records)
    with open(path, "rb") as f:
        indexed = [
            (c.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _, c, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=True)
        ]
    assert as_tuples(messages) == indexed == mcap_messages(path)
    assert not messages.log_time_ns.flags.writeable
    assert set(messages.message_encoding.tolist()) == {"json"}
    assert set(messages.schema_name.tolist()) == set(SCHEMA_NAMES.values())


LAYOUTS = {
    "unchunked": dict(use_chunking=False),
    "unchunked-bare": dict(
        use_chunking=False, use_statistics=False, use_summary_offsets=False, enable_crcs=False
    ),
    "chunked-no-summary-channels": dict(
        compression=CompressionType.ZSTD,
        chunk_size=8192,
        repeat_channels=False,
        repeat_schemas=False,
    ),
    "chunked-no-index": dict(
        compression=CompressionType.LZ4,
        chunk_size=8192,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_statistics=False,
        use_summary_offsets=False,
    ),
    "chunked-data-crc": dict(
        compression=CompressionType.NONE, chunk_size=4096, enable_data_crcs=True
    ),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_other_layouts(tmp_path, records, layout):
    part = records[:900]
    path = write_mcap(tmp_path / "f.mcap", part, **LAYOUTS[layout])
    messages = read_messages(path)
    assert len(messages) == 900
    assert as_tuples(messages) == mcap_messages(path)
    assert read_log(path).entities.keys() == {"rifter-1", "merlin-2", "7"}


def decoded_by_mcap(path: Path) -> dict[str, dict[str, list]]:
    """Per entity and topic: (t_s, message) by the plain mcap library and json.loads."""
    with open(path, "rb") as f:
        items = [
            (c.topic, m.log_time, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()
        ]
    t0 = min(t for _, t, _ in items)
    out: dict[str, dict[str, list]] = {}
    for topic, t, msg in items:
        out.setdefault(str(msg["entity"]), {}).setdefault(topic, []).append(((t - t0) / 1e9, msg))
    return out


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_read_log_matches_plain_decoding(logs, compression):
    path = logs[compression]
    log = read_log(path)
    reference = decoded_by_mcap(path)
    assert list(log.entities) == ["rifter-1", "merlin-2", "7"]  # first appearance
    assert log.t0_ns == 0
    assert log.warnings == ()
    assert {t.topic: t.messages for t in log.topics} == {
        ATTRIBUTES_TOPIC: 3,
        COMMAND_TOPIC: 45,
        MODULE_TOPIC: 9,
        STATE_TOPIC: 4500,
    }
    nan3 = [math.nan] * 3
    for name, entity in log.entities.items():
        assert isinstance(entity, EntityLog) and entity.entity == name
        ref = reference[name]
        states = pd.DataFrame(
            [[t, *m["velocity"], *m.get("position", nan3)] for t, m in ref[STATE_TOPIC]],
            columns=["t_s", "vx", "vy", "vz", "x", "y", "z"],
        )
        pd.testing.assert_frame_equal(entity.states, states)
        rows = []
        for t, m in ref[COMMAND_TOPIC]:
            d = np.array(m["direction"])
            norm = np.linalg.norm(d)
            d = d / norm if norm > 0 else d
            rows.append([t, *d, m["speed_fraction"], m.get("mode")])
        columns = ["t_s", "dx", "dy", "dz", "speed_fraction"]
        commands = pd.DataFrame([r[:5] for r in rows], columns=columns)
        commands["mode"] = pd.Series([r[5] for r in rows], dtype=object)
        pd.testing.assert_frame_equal(entity.commands, commands)
        modules = pd.DataFrame(
            [
                [
                    t,
                    m["module"],
                    m["active"],
                    m["mass_addition_kg"],
                    m["thrust_n"],
                    m["speed_factor"],
                ]
                for t, m in ref[MODULE_TOPIC]
            ],
            columns=["t_s", "module", "active", "mass_addition_kg", "thrust_n", "speed_factor"],
        )
        modules["module"] = modules["module"].astype(object)
        pd.testing.assert_frame_equal(entity.modules, modules)
        assert entity.attributes == {"type_name": "Rifter", "mass_kg": 1.067e6}
    merlin = log.entities["merlin-2"].states
    assert merlin[["x", "y", "z"]].isna().all().all() and merlin["vx"].notna().all()
    # a zero direction stays zero (stop); mode is None where the message has none
    stop = log.entities["7"].commands.iloc[1]
    assert (stop.dx, stop.dy, stop.dz, stop.speed_fraction, stop["mode"]) == (0, 0, 0, 0, None)
    go = log.entities["7"].commands.iloc[0]
    assert (go.dx, go.dy, go.dz) == pytest.approx((0.6, 0.8, 0.0), abs=1e-15)


def test_inspect_ident_log(logs):
    info = inspect(logs["zstd"])
    assert isinstance(info, LogInfo)
    d = info.to_dict()
    assert list(d) == ["path", "topics", "entities"]
    assert d["path"] == str(logs["zstd"])
    assert sorted(d["topics"], key=lambda t: t["topic"]) == [
        {"topic": ATTRIBUTES_TOPIC, "schema": "ident.ShipAttributes", "messages": 3},
        {"topic": COMMAND_TOPIC, "schema": "ident.ShipCommand", "messages": 45},
        {"topic": MODULE_TOPIC, "schema": "ident.ModuleEvent", "messages": 9},
        {"topic": STATE_TOPIC, "schema": "ident.ShipState", "messages": 4500},
    ]
    assert d["entities"] == [
        {"entity": "rifter-1", "samples": 1500, "t_start_s": 5e-9, "t_end_s": 149.900000005},
        {"entity": "merlin-2", "samples": 1500, "t_start_s": 6e-9, "t_end_s": 149.900000006},
        {"entity": "7", "samples": 1500, "t_start_s": 7e-9, "t_end_s": 149.900000007},
    ]
    json.dumps(d)  # JSON-safe
    text = info.summary()
    assert STATE_TOPIC in text and "rifter-1" in text and "4500" in text
    assert str(info) == text


# --------------------------------------------------------------------------- ROS 2 and other files
def test_ros2_files(data_dir):
    one = inspect(data_dir / "ros2" / "cmd_vel_only.mcap")
    assert [(t.topic, t.messages) for t in one.topics] == [("/vehicle/cmd_vel", 51)]
    assert one.topics[0].schema == "geometry_msgs/msg/TwistStamped"
    two = inspect(data_dir / "ros2" / "cmd_vel_only_2.mcap")
    assert sorted((t.topic, t.messages) for t in two.topics) == [
        ("/scaled/cmd_vel", 50),
        ("/vehicle/cmd_vel", 50),
    ]
    assert one.entities == two.entities == ()
    log = read_log(data_dir / "ros2" / "cmd_vel_only_2.mcap")
    assert log.entities == {}
    with pytest.raises(
        TopicNotFoundError, match=r"cmd_vel_only_2\.mcap: no '/ship/state' topic"
    ) as exc:
        require_topic(log, STATE_TOPIC)
    assert "/scaled/cmd_vel (50)" in str(exc.value)
    assert require_topic(log, "/scaled/cmd_vel").messages == 50
    messages = read_messages(data_dir / "ros2" / "cmd_vel_only.mcap")
    assert set(messages.message_encoding.tolist()) == {"cdr"}
    assert np.all(np.diff(messages.log_time_ns.astype(np.int64)) >= 0)


def test_non_ident_topics_are_listed_and_ignored(tmp_path):
    path = write_mcap(
        tmp_path / "mixed.mcap",
        [
            ("/camera/info", 1, b"\x00\x01binary"),
            (STATE_TOPIC, 2, {"entity": "a", "velocity": [1, 2, 3], "extra": {"x": [1]}}),
        ],
    )
    log = read_log(path)
    assert [(t.topic, t.messages) for t in log.topics] == [("/camera/info", 1), (STATE_TOPIC, 1)]
    assert list(log.entities) == ["a"]
    # times count from the file's first message, whatever its topic
    assert log.entities["a"].states.iloc[0].tolist()[:4] == [1e-9, 1.0, 2.0, 3.0]
    assert log.t0_ns == 1
    with pytest.raises(EntityNotFoundError, match=r"mixed\.mcap: no entity 'b' \(entities: 'a'\)"):
        log.entity("b")
    assert log.entity("a") is log.entities["a"]


# --------------------------------------------------------------------------- cut files
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_cut_at_every_4k(tmp_path, logs, compression):
    data = logs[compression].read_bytes()
    full = read_messages(logs[compression])
    if compression == "zstd":
        assert 200_000 < len(data) < 500_000
    cut_path = tmp_path / "cut.mcap"
    previous = -1
    for cut in range(4096, len(data), 4096):
        cut_path.write_bytes(data[:cut])
        messages, caught = read_quietly(cut_path)
        assert [w.category for w in caught] == [DataLossWarning], cut
        assert str(cut_path) in str(caught[0].message)
        assert len(messages) >= previous, cut
        previous = len(messages)
        # what comes back is exactly the first messages written (sequence 1..k)
        assert sorted(messages.sequence.tolist()) == list(range(1, len(messages) + 1))
    assert len(full) >= previous > 0.9 * len(full)
    cut_path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogReadError, match="cut short") as exc:
        read_messages(cut_path, strict=True)
    assert not isinstance(exc.value, CorruptLogError)
    with pytest.raises(LogReadError, match="cut short"):
        read_log(cut_path, strict=True)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_messages_inside_a_cut_chunk_are_recovered(tmp_path, big_chunk_logs, compression):
    path = big_chunk_logs[compression]
    full = read_messages(path)
    chunks = chunk_indexes(path)
    assert len(chunks) >= 3
    chunk = chunks[1]
    cut = chunk.chunk_start_offset + chunk.chunk_length * 3 // 4
    in_complete_chunks = int(np.sum(full.offset < chunk.chunk_start_offset))
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(path.read_bytes()[:cut])
    with pytest.warns(DataLossWarning, match=f"cut short at {cut} bytes") as caught:
        messages = read_messages(cut_path)
    recovered = len(messages) - in_complete_chunks
    assert 0 < recovered < int(np.sum(full.offset == chunk.chunk_start_offset))
    assert f"recovered {recovered} complete messages" in str(caught[0].message)
    assert f"from offset {chunk.chunk_start_offset}" in str(caught[0].message)
    assert sorted(messages.sequence.tolist()) == list(range(1, len(messages) + 1))
    # read_log gives the same rows as the complete file, up to where it was cut
    with pytest.warns(DataLossWarning):
        log = read_log(cut_path)
    assert len(log.warnings) == 1 and "cut short" in log.warnings[0]
    whole = read_log(path)
    for name, entity in log.entities.items():
        n = len(entity.states)
        pd.testing.assert_frame_equal(entity.states, whole.entities[name].states.iloc[:n])


def test_cut_in_summary_loses_no_messages(tmp_path, logs):
    data = logs["zstd"].read_bytes()
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(data[:-100])
    with pytest.warns(DataLossWarning, match="no messages lost"):
        messages = read_messages(cut_path)
    assert len(messages) == len(read_messages(logs["zstd"]))


def test_cut_inside_magic(tmp_path):
    path = tmp_path / "tiny.mcap"
    path.write_bytes(b"\x89MCA")
    with pytest.warns(DataLossWarning, match="inside its opening magic"):
        assert len(read_messages(path)) == 0
    with pytest.raises(LogReadError):
        read_messages(path, strict=True)


# --------------------------------------------------------------------------- corrupt files
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_corrupt_chunk_is_named_and_can_be_skipped(tmp_path, logs, compression):
    path = logs[compression]
    full = read_messages(path)
    chunk = chunk_indexes(path)[2]
    data = bytearray(path.read_bytes())
    start = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size
    middle = start + chunk.compressed_size // 2
    data[middle : middle + 4] = bytes(b ^ 0x5A for b in data[middle : middle + 4])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    where = rf"bad\.mcap: corrupt chunk at offset {chunk.chunk_start_offset} \(.*/ship/state.*\)"
    with pytest.raises(CorruptLogError, match=where):
        read_messages(bad)
    with pytest.raises(CorruptLogError, match=where):
        read_log(bad)
    with pytest.warns(
        DataLossWarning, match=f"skipped corrupt chunk at offset {chunk.chunk_start_offset}"
    ) as caught:
        messages = read_messages(bad, skip_corrupt=True)
    kept = full.offset != chunk.chunk_start_offset
    assert 0 < int(np.sum(~kept)) < len(full)
    assert f"; {int(np.sum(~kept))} messages lost" in str(caught[0].message)
    assert as_tuples(messages) == [m for m, k in zip(as_tuples(full), kept, strict=True) if k]
    with pytest.raises(CorruptLogError):
        read_messages(bad, skip_corrupt=True, strict=True)


def test_broken_chunk_length_resyncs_from_the_index(tmp_path, logs):
    path = logs["zstd"]
    full = read_messages(path)
    chunk = chunk_indexes(path)[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + 1 : chunk.chunk_start_offset + 9] = (2**60).to_bytes(
        8, "little"
    )
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(
        CorruptLogError, match=f"malformed chunk record .* at offset {chunk.chunk_start_offset}"
    ):
        read_messages(bad)
    with pytest.warns(DataLossWarning, match="resumed at the chunk at offset"):
        messages = read_messages(bad, skip_corrupt=True)
    assert len(messages) == int(np.sum(full.offset != chunk.chunk_start_offset))


def test_lying_uncompressed_size_is_not_an_allocation(tmp_path, logs):
    for compression in ("zstd", "none"):
        path = logs[compression]
        chunk = chunk_indexes(path)[0]
        data = bytearray(path.read_bytes())
        at = chunk.chunk_start_offset + 9 + 16  # start, end times, then uncompressed size
        data[at : at + 8] = (2**62).to_bytes(8, "little")
        bad = tmp_path / f"bad-{compression}.mcap"
        bad.write_bytes(bytes(data))
        with pytest.raises(CorruptLogError, match=f"offset {chunk.chunk_start_offset}"):
            read_messages(bad)


def test_unsupported_compression(tmp_path, logs):
    path = logs["zstd"]
    chunk = chunk_indexes(path)[0]
    data = bytearray(path.read_bytes())
    at = data.index(b"zstd", chunk.chunk_start_offset)
    data[at : at + 4] = b"brot"
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match="unsupported compression 'brot'") as exc:
        read_messages(bad)
    assert not isinstance(exc.value, CorruptLogError)


def test_channel_table(logs):
    messages = read_messages(logs["lz4"])
    state = next(c for c in messages.channels if c.topic == STATE_TOPIC)
    assert (state.message_encoding, state.schema_name, state.schema_encoding) == (
        "json",
        "ident.ShipState",
        "jsonschema",
    )
    assert messages.channel(state.id) is state
    assert int(np.sum(messages.topic == STATE_TOPIC)) == 4500
    assert int(np.sum(messages.channel_id == state.id)) == 4500


def test_summary_crc_is_checked(tmp_path, logs):
    data = bytearray(logs["none"].read_bytes())
    data[-51] ^= 0xFF  # a group_start inside the last summary offset record
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError, match="summary section CRC mismatch"):
        read_messages(bad)
    with pytest.warns(DataLossWarning, match="summary section CRC mismatch"):
        assert len(read_messages(bad, skip_corrupt=True)) == 4557


def test_data_section_crc_is_checked(tmp_path, records):
    path = write_mcap(tmp_path / "f.mcap", records[:300], use_chunking=False, enable_data_crcs=True)
    data = bytearray(path.read_bytes())
    at = data.index(b'"velocity"') + 2
    data[at] = ord("V")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError, match="data section CRC mismatch"):
        read_messages(bad)


def test_mutated_files_only_raise_ident_errors(tmp_path, records):
    """Random byte flips and cuts: a result, a DataLossWarning, or an IdentError; nothing else."""
    source = write_ident(tmp_path / "small.mcap", records[:200], chunk_size=2048).read_bytes()
    rng = np.random.default_rng(3)
    bad = tmp_path / "m.mcap"
    outcomes = {"read": 0, "error": 0}
    for _ in range(300):
        data = bytearray(source)
        for at in rng.integers(0, len(data), size=rng.integers(1, 5)):
            data[at] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            data = data[: int(rng.integers(1, len(data)))]
        bad.write_bytes(bytes(data))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                read_log(bad, skip_corrupt=bool(rng.random() < 0.5))
                outcomes["read"] += 1
            except IdentError:
                outcomes["error"] += 1
        assert {w.category for w in caught} <= {DataLossWarning}
    assert outcomes["read"] > 0 and outcomes["error"] > 0


def test_hostile_string_length(tmp_path):
    path = write_mcap(
        tmp_path / "f.mcap",
        [(STATE_TOPIC, 1, {"entity": "a", "velocity": [1, 2, 3]})],
        use_chunking=False,
    )
    data = bytearray(path.read_bytes())
    at = data.index(STATE_TOPIC.encode()) - 4  # the topic's length prefix
    data[at : at + 4] = (2**32 - 1).to_bytes(4, "little")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError, match=r"bad\.mcap: .*string of 4294967295 bytes"):
        read_messages(bad)


# --------------------------------------------------------------------------- bad input
def test_missing_empty_and_not_mcap(tmp_path):
    missing = tmp_path / "nope.mcap"
    with pytest.raises(LogReadError, match=re.escape(f"{missing}: no such file")):
        read_messages(missing)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match=re.escape(f"{empty}: empty file")):
        read_log(empty)
    text = tmp_path / "notes.mcap"
    text.write_text("time,speed\n0,1\n")
    with pytest.raises(
        LogReadError, match=re.escape(f"{text}: not an MCAP file (invalid magic b'time,spe')")
    ):
        inspect(text)
    with pytest.raises(LogReadError, match="is a directory"):
        read_messages(tmp_path)


BAD_MESSAGES = [
    (STATE_TOPIC, b'{"entity": "a", "velocity": [1, 2', "not valid JSON"),
    (STATE_TOPIC, b"[1, 2, 3]", "not a JSON object"),
    (STATE_TOPIC, b'{"velocity": [1, 2, 3]}', "lacks the required field 'entity'"),
    (
        STATE_TOPIC,
        b'{"entity": 1.5, "velocity": [1, 2, 3]}',
        "'entity' must be a string or an integer",
    ),
    (STATE_TOPIC, b'{"entity": "a"}', "has neither 'velocity' nor 'position'"),
    (
        STATE_TOPIC,
        b'{"entity": "a", "velocity": [1, 2]}',
        "'velocity' is not 3 numbers: \\[1, 2\\]",
    ),
    (STATE_TOPIC, b'{"entity": "a", "position": [1, "2", 3]}', "'position' is not 3 numbers"),
    (STATE_TOPIC, b'{"entity": "a", "velocity": [1, true, 3]}', "'velocity' is not 3 numbers"),
    (
        COMMAND_TOPIC,
        b'{"entity": "a", "direction": [1, 0, 0]}',
        "lacks the required field 'speed_fraction'",
    ),
    (
        COMMAND_TOPIC,
        b'{"entity": "a", "speed_fraction": 1}',
        "lacks the required field 'direction'",
    ),
    (
        COMMAND_TOPIC,
        b'{"entity": "a", "direction": [1, 0, 0], "speed_fraction": "1"}',
        "'speed_fraction' is not a number",
    ),
    (
        COMMAND_TOPIC,
        b'{"entity": "a", "direction": [1, 0, 0], "speed_fraction": 1, "mode": 3}',
        "'mode' is not a string",
    ),
    (
        MODULE_TOPIC,
        b'{"entity": "a", "module": "AB", "active": 1, "mass_addition_kg": 1, "thrust_n": 1, "speed_factor": 1}',
        "'active' is not true or false",
    ),
    (
        MODULE_TOPIC,
        b'{"entity": "a", "module": "AB", "active": true, "thrust_n": 1, "speed_factor": 1}',
        "lacks the required field 'mass_addition_kg'",
    ),
    (ATTRIBUTES_TOPIC, b'{"entity": "a", "mass_kg": "heavy"}', "'mass_kg' is not a number"),
]


@pytest.mark.parametrize(
    ("topic", "payload", "what"), BAD_MESSAGES, ids=[w[:30] for *_, w in BAD_MESSAGES]
)
def test_schema_mismatch_names_file_topic_and_message(tmp_path, topic, payload, what):
    good = {
        STATE_TOPIC: {"entity": "a", "velocity": [0, 0, 0]},
        COMMAND_TOPIC: {"entity": "a", "direction": [1, 0, 0], "speed_fraction": 1},
        MODULE_TOPIC: {
            "entity": "a",
            "module": "AB",
            "active": True,
            "mass_addition_kg": 1,
            "thrust_n": 1,
            "speed_factor": 1,
        },
        ATTRIBUTES_TOPIC: {"entity": "a"},
    }[topic]
    path = write_mcap(
        tmp_path / "bad.mcap",
        [(topic, 1_000, good), (topic, 2_000, payload), (topic, 3_000, good)],
        use_chunking=False,
    )
    pattern = rf"bad\.mcap: {re.escape(topic)} message 1 \(log_time 2000 ns, sequence 2\): {what}"
    with pytest.raises(SchemaMismatchError, match=pattern):
        read_log(path)
    info = inspect(path)  # info still lists the topics, and says why there are no entities
    assert info.entities == () and info.topics[0].messages == 3
    assert "entities not listed" in info.warnings[-1]


def test_ident_topic_with_another_encoding(tmp_path):
    path = write_mcap(
        tmp_path / "cdr.mcap", [(STATE_TOPIC, 1, b"\x00\x01\x00\x00")], encoding="cdr"
    )
    with pytest.raises(
        SchemaMismatchError, match=r"cdr\.mcap: topic /ship/state has message encoding 'cdr'"
    ):
        read_log(path)


def test_values_are_kept_for_the_fit_to_judge(tmp_path):
    """NaN/inf, repeated and out-of-order times are not read errors; rows are kept, sorted."""
    path = write_mcap(
        tmp_path / "odd.mcap",
        [
            (STATE_TOPIC, 3_000_000_000, b'{"entity": 12, "velocity": [NaN, Infinity, -Infinity]}'),
            (
                STATE_TOPIC,
                1_000_000_000,
                b'{"entity": 12, "velocity": [1, 2, 3], "position": null}',
            ),
            (
                STATE_TOPIC,
                1_000_000_000,
                b'{"entity": 12, "position": [4, 5, 6], "velocity": null}',
            ),
            (
                COMMAND_TOPIC,
                1_000_000_000,
                b'{"entity": "12", "direction": [0, 0, 2], "speed_fraction": 0.5}',
            ),
            (ATTRIBUTES_TOPIC, 0, b'{"entity": 12, "type_name": "Rifter", "mass_kg": 1}'),
            (ATTRIBUTES_TOPIC, 5, b'{"entity": 12, "mass_kg": 2, "note": "later wins"}'),
        ],
        use_chunking=False,
    )
    log = read_log(path)
    assert log.t0_ns == 0
    entity = log.entities["12"]
    states = entity.states.to_numpy()
    np.testing.assert_array_equal(
        states,
        [
            [1.0, 1, 2, 3, np.nan, np.nan, np.nan],
            [1.0, np.nan, np.nan, np.nan, 4, 5, 6],
            [3.0, np.nan, np.inf, -np.inf, np.nan, np.nan, np.nan],
        ],
    )
    assert entity.commands[["dx", "dy", "dz", "speed_fraction"]].iloc[0].tolist() == [0, 0, 1, 0.5]
    assert entity.attributes == {"type_name": "Rifter", "mass_kg": 2.0}
    assert entity.modules.empty and list(entity.modules.columns) == [
        "t_s",
        "module",
        "active",
        "mass_addition_kg",
        "thrust_n",
        "speed_factor",
    ]


def test_numbers_beyond_float_range(tmp_path):
    """An integer literal beyond any float reads as inf (as 1e400 does); a huge
    direction still normalises."""
    big = b"1" + b"0" * 400
    path = write_mcap(
        tmp_path / "big.mcap",
        [
            (STATE_TOPIC, 1, b'{"entity": "a", "velocity": [' + big + b", -" + big + b", 1e400]}"),
            (STATE_TOPIC, 2, b'{"entity": "a", "velocity": [1, 2, 3]}'),
            (
                COMMAND_TOPIC,
                1,
                b'{"entity": "a", "direction": [1e308, 1e308, 0], "speed_fraction": ' + big + b"}",
            ),
            (ATTRIBUTES_TOPIC, 1, b'{"entity": "a", "mass_kg": ' + big + b"}"),
        ],
        use_chunking=False,
    )
    entity = read_log(path).entities["a"]
    assert entity.states[["vx", "vy", "vz"]].iloc[0].tolist() == [math.inf, -math.inf, math.inf]
    command = entity.commands.iloc[0]
    assert (command.dx, command.dy, command.dz) == pytest.approx((0.5**0.5, 0.5**0.5, 0))
    assert command.speed_fraction == math.inf
    assert entity.attributes == {"mass_kg": math.inf}
