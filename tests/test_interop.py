"""Interop: ident's logs through a second MCAP implementation, and others' logs through ident.

- A log written by :class:`ident.write.LogWriter` (zstd, lz4 and uncompressed chunks;
  several entities, all four topics, log times out of order across chunks) is read by
  the TypeScript ``@mcap/core`` (``tests/interop/read_mcap.mjs``, run with node), with
  both its streaming and its indexed reader, and by :func:`ident.read.read_messages`;
  every message (topic, schema, sequence, log_time, publish_time, data bytes) must
  agree between the two and with what was written.
- ROS 2 logs written by libmcap / mcap-go (``tests/data/ros2``): ``ident info``
  lists their topics and counts, the CDR payloads that ident returns decode with
  mcap-ros2-support, and ``ident fit`` refuses them (exit 2) naming ``/ship/state``.

The node side needs Node.js >= 18 and ``npm install`` in ``tests/interop`` (``.ci/run``
does both); without them the node tests skip, saying so, and fail under
``IDENT_REQUIRE_ALL=1``.
"""

from __future__ import annotations

import base64
import json
import math
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import require

from ident.cli import main
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
)
from ident.read import read_messages
from ident.write import LogWriter

INTEROP = Path(__file__).resolve().parent / "interop"
READER = INTEROP / "read_mcap.mjs"
ENTITIES = ("rifter-1", "merlin-2", "1042")


# --------------------------------------------------------------------------- helpers
def _node() -> str:
    node = shutil.which("node")
    require(
        node is not None,
        "node is not on PATH: this test reads ident's logs with Node's @mcap/core; "
        "install Node.js >= 18, then `npm ci` in tests/interop",
    )
    require(
        (INTEROP / "node_modules" / "@mcap" / "core").is_dir(),
        "@mcap/core is not installed: run `npm ci` in tests/interop to enable this test",
    )
    return node


def read_with_mcap_core(path: Path, mode: str = "stream") -> list[dict]:
    """Every message of ``path`` as read by @mcap/core (``mode`` stream or indexed)."""
    proc = subprocess.run(
        [_node(), str(READER), "--mode", mode, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    if proc.returncode != 0:
        raise AssertionError(
            f"@mcap/core ({mode}) could not read {path} (exit {proc.returncode}): "
            f"{proc.stderr.strip()}"
        )
    return [json.loads(line) for line in proc.stdout.splitlines()]


def _key(m: dict) -> tuple:
    """What must agree between two readers for one message."""
    return (
        m["topic"],
        m["schema"],
        m["message_encoding"],
        m["channel_id"],
        m["sequence"],
        m["log_time"],
        m["publish_time"],
        m["data"],
    )


def from_mcap_core(rows: list[dict]) -> list[tuple]:
    return [
        _key({**r, "log_time": int(r["log_time"]), "publish_time": int(r["publish_time"]),
              "data": base64.b64decode(r["data_b64"])})
        for r in rows
    ]  # fmt: skip


def from_ident(path: Path) -> list[tuple]:
    m = read_messages(path)
    topic, schema, encoding = m.topic, m.schema_name, m.message_encoding
    return [
        (
            topic[i],
            schema[i],
            encoding[i],
            int(m.channel_id[i]),
            int(m.sequence[i]),
            int(m.log_time_ns[i]),
            int(m.publish_time_ns[i]),
            m.data[i],
        )
        for i in range(len(m))
    ]


def by_log_time(rows: list[tuple]) -> list[tuple]:
    """Stable sort on log time: file order among equal times (as ident returns them)."""
    return sorted(rows, key=lambda r: r[5])


# --------------------------------------------------------------------------- a sample log
def write_sample(path: Path, compression: str) -> list[dict]:
    """A multi-entity log with all four topics; returns what was written, in order.

    Small chunks (many of them), and log times that are not in file order: each
    entity's attributes are written last with log_time 0, and one entity's module
    events arrive late, as a recorder that flushes topics separately would write them.
    """
    written: list[dict] = []

    def note(topic: str, t_ns: int, msg: dict) -> None:
        written.append({"topic": topic, "log_time": t_ns, "sequence": len(written) + 1, **msg})

    t0 = 1_700_000_000_000_000_000  # a realistic epoch time, ns
    with LogWriter(path, compression=compression, chunk_size=2048) as log:
        late = []
        for k, entity in enumerate(ENTITIES):
            t = t0 + 1_300_000_000 + k * 10_000_000
            direction = (1.0, -0.5 * k, 0.25)
            log.command(t, entity, direction=direction, speed_fraction=1.0, mode="goto")
            note(
                COMMAND_TOPIC,
                t,
                dict(entity=entity, direction=list(direction), speed_fraction=1.0, mode="goto"),
            )
        for i in range(120):
            for k, entity in enumerate(ENTITIES):
                t = t0 + i * 100_000_000 + k * 1_000
                tau = 2.3 + k
                v = (300.0 * (1 - math.exp(-max(0.0, i / 10 - 2) / tau)), 0.1 * k, -1e-9 * i)
                x = (1.5 * i, -2.0 * k, 3.0e7 + 0.5)
                if k == 1:
                    log.state(t, entity, position=x)
                    note(STATE_TOPIC, t, dict(entity=entity, position=list(x)))
                else:
                    log.state(t, entity, velocity=v, position=x)
                    note(STATE_TOPIC, t, dict(entity=entity, velocity=list(v), position=list(x)))
            if i == 60:
                entity = ENTITIES[0]
                t = t0 + i * 100_000_000 + 500
                kw = dict(
                    module="Afterburner II",
                    active=True,
                    mass_addition_kg=5e5,
                    thrust_n=1.5e6,
                    speed_factor=1.35,
                )
                late.append((t, entity, kw))
            if i == 80:
                stop = t0 + i * 100_000_000 + 7
                log.command(stop, ENTITIES[2], direction=(0, 0, 0), speed_fraction=0.0)
                note(
                    COMMAND_TOPIC,
                    stop,
                    dict(entity=ENTITIES[2], direction=[0.0, 0.0, 0.0], speed_fraction=0.0),
                )
        for t, entity, kw in late:  # module events flushed late
            log.module(t, entity, **kw)
            note(MODULE_TOPIC, t, dict(entity=entity, **kw))
        for k, entity in enumerate(ENTITIES):
            declared = dict(type_name="Rifter", mass_kg=1067000.0 + k, inertia_modifier=2.15)
            if k == 2:
                declared["max_velocity_mps"] = 441.0
            log.attributes(t0, entity, **declared)
            note(ATTRIBUTES_TOPIC, t0, dict(entity=entity, **declared))
    return written


def expected_rows(written: list[dict]) -> list[dict]:
    return [
        {
            "topic": w["topic"],
            "schema": SCHEMA_NAMES[w["topic"]],
            "message_encoding": "json",
            "sequence": w["sequence"],
            "log_time": w["log_time"],
            "publish_time": w["log_time"],
            "body": {k: v for k, v in w.items() if k not in ("topic", "log_time", "sequence")},
        }
        for w in written
    ]


@pytest.fixture(scope="module", params=["zstd", "lz4", "none"])
def sample(request, tmp_path_factory) -> tuple[Path, list[dict]]:
    path = tmp_path_factory.mktemp("interop") / f"sample_{request.param}.mcap"
    return path, write_sample(path, request.param)


# --------------------------------------------------------------------------- ident -> @mcap/core
def test_sample_log_has_many_chunks_and_unordered_times(sample):
    path, written = sample
    times = [w["log_time"] for w in written]
    assert times != sorted(times)
    assert {w["topic"] for w in written} == set(SCHEMA_NAMES)
    assert len({w["entity"] for w in written}) == len(ENTITIES)
    assert len(set(read_messages(path).offset.tolist())) >= 10  # messages in >= 10 chunks


@pytest.mark.parametrize("mode", ["stream", "indexed"])
def test_mcap_core_reads_ident_log_identically(sample, mode):
    path, written = sample
    theirs = read_with_mcap_core(path, mode)
    ours = from_ident(path)
    assert len(ours) == len(theirs) == len(written)

    # every message agrees byte for byte
    if mode == "stream":  # file order; ident returns a stable sort on log time
        assert by_log_time(from_mcap_core(theirs)) == ours
    else:  # log-time order; ties may come in any order
        assert sorted(from_mcap_core(theirs)) == sorted(ours)

    # and both are what was written
    for row in theirs:
        assert row["schema_encoding"] == "jsonschema"
        assert row["data_utf8"] is not None
    got = sorted(
        (r["sequence"], r["topic"], r["schema"], r["message_encoding"], int(r["log_time"]),
         int(r["publish_time"]), json.loads(r["data_utf8"]))
        for r in theirs
    )  # fmt: skip
    want = [
        (e["sequence"], e["topic"], e["schema"], e["message_encoding"], e["log_time"],
         e["publish_time"], e["body"])
        for e in expected_rows(written)
    ]  # fmt: skip
    assert got == want


def test_node_reader_detects_a_corrupt_chunk(tmp_path):
    """The second reader really checks what it reads (a pass above means something)."""
    path = tmp_path / "bad.mcap"
    write_sample(path, "none")
    buf = bytearray(path.read_bytes())
    at = buf.index(b'"velocity":[') + 14  # a digit inside a chunk's records
    buf[at] ^= 0x01
    path.write_bytes(bytes(buf))
    with pytest.raises(AssertionError, match="(?i)crc"):
        read_with_mcap_core(path, "stream")


# --------------------------------------------------------------------------- others -> ident
ROS2 = {
    "cmd_vel_only.mcap": {"/vehicle/cmd_vel": 51},
    "cmd_vel_only_2.mcap": {"/scaled/cmd_vel": 50, "/vehicle/cmd_vel": 50},
}
TWIST = "geometry_msgs/msg/TwistStamped"


@pytest.fixture(scope="module")
def ros2_dir(data_dir) -> Path:
    return data_dir / "ros2"


@pytest.mark.parametrize("name", sorted(ROS2))
def test_info_lists_ros2_topics_and_counts(ros2_dir, name, capsys):
    path = ros2_dir / name
    assert main(["info", "--format", "json", str(path)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    (info,) = json.loads(out)["files"]
    assert {t["topic"]: t["messages"] for t in info["topics"]} == ROS2[name]
    assert {t["schema"] for t in info["topics"]} == {TWIST}
    assert info["entities"] == []


@pytest.mark.parametrize("name", sorted(ROS2))
def test_info_text_names_ros2_topics(ros2_dir, name, capsys):
    assert main(["info", str(ros2_dir / name)]) == 0
    out = capsys.readouterr().out
    for topic, n in ROS2[name].items():
        assert any(topic in line and TWIST in line and str(n) in line for line in out.splitlines())


@pytest.mark.parametrize("name", sorted(ROS2))
def test_ros2_messages_agree_with_mcap_core(ros2_dir, name):
    """Logs from libmcap / mcap-go: ident and @mcap/core return the same messages."""
    path = ros2_dir / name
    ours = from_ident(path)
    assert len(ours) == sum(ROS2[name].values())
    assert by_log_time(from_mcap_core(read_with_mcap_core(path, "stream"))) == ours
    assert sorted(from_mcap_core(read_with_mcap_core(path, "indexed"))) == sorted(ours)


def _ros2_schemas(path: Path) -> dict:
    """Schema records (with their msg definitions) by id, from the mcap library."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return dict(make_reader(f).get_summary().schemas)


def test_ros2_cdr_payloads_come_back_intact(ros2_dir):
    """Decoding ident's bytes with mcap-ros2-support: linear.x steps 0 -> 1.0."""
    from mcap_ros2.decoder import DecoderFactory

    path = ros2_dir / "cmd_vel_only_2.mcap"
    m = read_messages(path)
    schemas = _ros2_schemas(path)
    factory = DecoderFactory()
    for topic in ("/scaled/cmd_vel", "/vehicle/cmd_vel"):
        rows = [i for i in range(len(m)) if m.topic[i] == topic]
        assert len(rows) == 50
        xs = []
        for i in rows:
            channel = m.channel(int(m.channel_id[i]))
            assert (channel.schema_name, channel.message_encoding) == (TWIST, "cdr")
            decode = factory.decoder_for(channel.message_encoding, schemas[channel.schema_id])
            msg = decode(m.data[i])
            assert msg.header.frame_id == "base_link"
            assert (msg.twist.linear.y, msg.twist.linear.z) == (0.0, 0.0)
            xs.append(msg.twist.linear.x)
        step = xs.index(1.0)
        assert 0 < step < len(xs) - 1
        assert set(xs[:step]) == {0.0} and set(xs[step:]) == {1.0}
        stamps = [int(m.log_time_ns[i]) for i in rows]
        assert stamps == sorted(stamps)


def test_ros2_all_zero_commands_decode(ros2_dir):
    from mcap_ros2.decoder import DecoderFactory

    path = ros2_dir / "cmd_vel_only.mcap"
    m = read_messages(path)
    schemas = _ros2_schemas(path)
    factory = DecoderFactory()
    xs = set()
    for i in range(len(m)):
        channel = m.channel(int(m.channel_id[i]))
        msg = factory.decoder_for("cdr", schemas[channel.schema_id])(m.data[i])
        xs.add((msg.twist.linear.x, msg.twist.angular.z))
    assert xs == {(0.0, 0.0)}


@pytest.mark.parametrize("name", sorted(ROS2))
def test_fit_on_ros2_log_names_the_missing_state_topic(ros2_dir, name, capsys):
    path = ros2_dir / name
    assert main(["fit", "-q", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and "/ship/state" in lines[0]
    assert "Traceback" not in err


# --------------------------------------------------------------------------- optional tools
def test_a_missing_tool_skips_or_fails_under_require_all(monkeypatch):
    import conftest

    monkeypatch.setattr(conftest, "REQUIRE_ALL", False)
    with pytest.raises(pytest.skip.Exception, match="how to enable"):
        conftest.require(False, "how to enable")
    monkeypatch.setattr(conftest, "REQUIRE_ALL", True)
    with pytest.raises(pytest.fail.Exception, match="IDENT_REQUIRE_ALL=1"):
        conftest.require(False, "how to enable")
    conftest.require(True, "present: neither")
