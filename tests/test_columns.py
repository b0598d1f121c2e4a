"""columns: the streaming columnar path of read_log gives exactly the general path's Log."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.writer import CompressionType, IndexType, Writer
from test_read import sample_records, write_mcap

from ident.columns import Fallback, stream_columns
from ident.errors import CorruptLogError, SchemaMismatchError
from ident.logformat import ATTRIBUTES_TOPIC, COMMAND_TOPIC, STATE_TOPIC
from ident.read import _log_from_columns, _log_from_messages, read_log, read_messages


def general(path, **kwargs):
    return _log_from_messages(read_messages(path, **kwargs))


def fast(path, **kwargs):
    kwargs = {"strict": False, "skip_corrupt": False, **kwargs}
    return _log_from_columns(stream_columns(path, **kwargs))


def assert_same_log(a, b):
    assert a.path == b.path
    assert a.t0_ns == b.t0_ns
    assert a.topics == b.topics
    assert a.warnings == b.warnings
    assert list(a.entities) == list(b.entities)
    for name in a.entities:
        ea, eb = a.entities[name], b.entities[name]
        assert ea.entity == eb.entity
        for table in ("states", "commands", "modules"):
            pd.testing.assert_frame_equal(getattr(ea, table), getattr(eb, table))
        assert ea.attributes == eb.attributes


def shuffled_records(seed: int = 3):
    """The sample flight with times out of order across chunks and a non-ident topic."""
    records = sample_records(n=800, seed=seed)
    # a late-written block of earlier states, and equal log times across topics
    records = records[400:] + records[:400]
    records.append(("/other/thing", 5, {"entity": "not-ident", "x": [1, 2]}))
    records.append((STATE_TOPIC, 5, {"entity": 12, "velocity": [1, 2, 3], "extra": {"a": []}}))
    records.append((STATE_TOPIC, 5, {"entity": "12", "position": [4, 5, 6]}))
    records.append(
        (COMMAND_TOPIC, 5, {"entity": "12", "direction": [0, 0, 0], "speed_fraction": 0})
    )
    records.append((ATTRIBUTES_TOPIC, 7, {"entity": "solo", "mass_kg": 2, "type_name": None}))
    return records


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("chunk_size", [1024, 64 * 1024, 4 << 20])
def test_streamed_log_equals_the_general_path(tmp_path, compression, chunk_size):
    kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    path = write_mcap(
        tmp_path / "f.mcap",
        shuffled_records(),
        compression=kind[compression],
        chunk_size=chunk_size,
    )
    assert_same_log(fast(path), general(path))
    assert_same_log(read_log(path), general(path))


@pytest.mark.parametrize(
    "layout",
    [
        {"use_chunking": False},
        {"index_types": IndexType.NONE, "repeat_channels": False, "repeat_schemas": False},
        {"compression": CompressionType.NONE, "chunk_size": 300},
    ],
)
def test_other_layouts_stream(tmp_path, layout):
    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), **layout)
    assert_same_log(fast(path), general(path))


def test_batches_and_huge_messages(tmp_path, monkeypatch):
    """Batches cut by count and by bytes give the same tables."""
    import ident.columns

    path = write_mcap(tmp_path / "f.mcap", shuffled_records())
    expected = general(path)
    monkeypatch.setattr(ident.columns, "BATCH", 7)
    assert_same_log(fast(path), expected)
    monkeypatch.setattr(ident.columns, "BATCH", 1 << 15)
    monkeypatch.setattr(ident.columns, "BATCH_BYTES", 500)
    assert_same_log(fast(path), expected)


def test_cut_file_streams_with_the_same_warning(tmp_path):
    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), chunk_size=16 * 1024)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with warnings.catch_warnings(record=True) as fast_warnings:
        warnings.simplefilter("always")
        a = fast(cut)
    with warnings.catch_warnings(record=True) as general_warnings:
        warnings.simplefilter("always")
        b = general(cut)
    assert [str(w.message) for w in fast_warnings] == [str(w.message) for w in general_warnings]
    assert len(fast_warnings) == 1 and "cut short" in str(fast_warnings[0].message)
    assert_same_log(a, b)
    assert sum(len(e.states) for e in a.entities.values()) > 0


def test_corrupt_chunk_raises_the_same_error(tmp_path):
    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), chunk_size=16 * 1024)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError) as general_error:
        general(bad)
    with pytest.raises(CorruptLogError) as fast_error:
        fast(bad)
    assert str(fast_error.value) == str(general_error.value)


@pytest.mark.parametrize(
    "payload",
    [
        b'{"entity": "a", "velocity": [NaN, 1, 2]}',  # Python's json accepts NaN
        b'{"entity": "a", "velocity": [1e400, 1, 2]}',  # beyond float: inf
        b'{"entity": "a", "velocity": [true, 1, 2]}',  # a schema error, named
        b'{"entity": "a"}',  # neither velocity nor position: named
        b"[1, 2, 3]",  # not an object: named
    ],
)
def test_what_the_fast_decoder_refuses_goes_the_general_way(tmp_path, payload):
    records = sample_records(n=50)
    records.insert(20, (STATE_TOPIC, 1_000_000_050, payload))
    path = write_mcap(tmp_path / "f.mcap", records)
    with pytest.raises(Fallback):
        fast(path)
    try:
        expected = general(path)
    except SchemaMismatchError as exc:
        with pytest.raises(SchemaMismatchError) as error:
            read_log(path)
        assert str(error.value) == str(exc)
    else:
        assert_same_log(read_log(path), expected)


def test_channel_defined_only_in_the_summary(tmp_path):
    """Channels only in the summary (112 conformance files): the general path reads it."""
    path = tmp_path / "f.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library="t")
        sid = writer.register_schema(name="ident.ShipState", encoding="jsonschema", data=b"{}")
        cid = writer.register_channel(topic=STATE_TOPIC, message_encoding="json", schema_id=sid)
        for i in range(10):
            body = json.dumps({"entity": "a", "velocity": [i, 0, 0]}).encode()
            writer.add_message(cid, log_time=i, data=body, publish_time=i)
        writer.finish()
    assert_same_log(read_log(path), general(path))


def test_reads_a_log_larger_than_its_memory_limit(tmp_path):
    """A log that decompresses to 3x the address space left to the process still reads:
    chunks are decoded one at a time, the file is mapped, never loaded."""
    message = 1 << 20  # 1 MiB states (an unknown padding field), 1 MiB chunks
    n = 600  # 600 MiB decompressed; the limit leaves 200 MiB
    path = tmp_path / "huge.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=message)
        writer.start(profile="", library="t")
        sid = writer.register_schema(name="ident.ShipState", encoding="jsonschema", data=b"{}")
        cid = writer.register_channel(topic=STATE_TOPIC, message_encoding="json", schema_id=sid)
        pad = b"x" * message
        for i in range(n):
            head = b'{"entity": "ship-%d", "velocity": [%d, 0, 0], "pad": "' % (i % 3, i)
            writer.add_message(cid, log_time=i * 10**9, data=head + pad + b'"}', publish_time=0)
        writer.finish()
    assert path.stat().st_size < 50 << 20
    script = textwrap.dedent(
        f"""
        import resource
        import numpy, pandas, msgspec
        from ident.read import read_log
        def vm():
            for line in open("/proc/self/status"):
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
        limit = vm() + (200 << 20)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        try:
            bytearray({n} << 20)  # the decompressed size cannot be held
        except MemoryError:
            pass
        else:
            raise SystemExit("the limit does not bind")
        log = read_log({str(path)!r})
        states = [len(e.states) for e in log.entities.values()]
        v = sorted(x for e in log.entities.values() for x in e.states["vx"])
        print(states, v[0], v[-1])
        """
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parents[1]), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["[200,", "200,", "200]", "0.0", f"{n - 1}.0"]


@pytest.mark.parametrize("shift", [1, -1, 10**6])
def test_a_lying_message_index_is_checked_not_trusted(tmp_path, shift):
    """The walker takes message offsets from the message indexes only where they tile
    the chunk exactly; a wrong offset makes it walk the chunk record by record."""
    from mcap.reader import make_reader

    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), chunk_size=4096)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[3]
    data = bytearray(path.read_bytes())
    at = min(chunk.message_index_offsets.values()) + 9 + 6 + 8  # first entry's offset
    value = int.from_bytes(data[at : at + 8], "little") + shift
    data[at : at + 8] = max(value, 0).to_bytes(8, "little")
    lying = tmp_path / "lying.mcap"
    lying.write_bytes(bytes(data))
    a, b = read_messages(lying), read_messages(path)
    assert a.data == b.data
    assert np.array_equal(a.log_time_ns, b.log_time_ns)
    assert_same_log(read_log(lying), dataclasses.replace(general(path), path=str(lying)))


def test_sound_chunks_take_the_indexed_walk(tmp_path, monkeypatch):
    import ident.mcapfile

    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), chunk_size=4096)
    expected = general(path)

    def no_full_walk(*args, **kwargs):
        raise AssertionError("walked record by record")

    monkeypatch.setattr(ident.mcapfile, "_walk_chunk", no_full_walk)
    assert_same_log(read_log(path), expected)


# --------------------------------------------------------------------------- tick (format 1.1)
def _ticked_records(n=60):
    """States with the optional server tick on some messages (none on entity 'b')."""
    records = []
    for k in range(n):
        t = 1_000_000_000 + k * 1_000_000_000
        state = {"entity": "a", "velocity": [k, 0, 0]}
        if k % 7:
            state["tick"] = 100 + k
        records.append((STATE_TOPIC, t, state))
        records.append((STATE_TOPIC, t, {"entity": "b", "velocity": [0, k, 0]}))
    records.append(
        (COMMAND_TOPIC, 1_500_000_000, {"entity": "a", "direction": [1, 0, 0], "speed_fraction": 1})
    )
    return records


def test_tick_column_is_read_identically_by_both_paths(tmp_path):
    path = write_mcap(tmp_path / "t.mcap", _ticked_records(), chunk_size=2048)
    a, b = fast(path), general(path)
    assert_same_log(a, b)
    tick = a.entities["a"].states["tick"].to_numpy()
    assert np.array_equal(np.isnan(tick), np.arange(60) % 7 == 0)
    assert np.array_equal(tick[~np.isnan(tick)], (100 + np.arange(60))[np.arange(60) % 7 != 0])
    assert np.isnan(a.entities["b"].states["tick"].to_numpy()).all()


def test_no_tick_no_column(tmp_path):
    path = write_mcap(tmp_path / "f.mcap", sample_records(n=50))
    assert "tick" not in read_log(path).entities[next(iter(read_log(path).entities))].states
    assert_same_log(fast(path), general(path))


def test_an_escaped_tick_key_is_read(tmp_path):
    """The tick is found whatever the spelling of its key: a JSON escape for every
    letter (so the batch text holds no 'k') gives the same column as the plain key."""
    escaped = '{"entity": "a", "velocity": [1, 2, 3], "\\u0074\\u0069\\u0063\\u006b": 7}'
    records = [
        (STATE_TOPIC, 1_000_000_000, escaped.encode()),
        (STATE_TOPIC, 2_000_000_000, {"entity": "a", "velocity": [1, 2, 3]}),
    ]
    path = write_mcap(tmp_path / "e.mcap", records)
    a = fast(path)
    assert_same_log(a, general(path))
    tick = a.entities["a"].states["tick"].to_numpy()
    assert tick[0] == 7 and np.isnan(tick[1])


@pytest.mark.parametrize("tick", ["1.5", "-3", "true", '"7"', "3.0"])
def test_a_bad_tick_is_named(tmp_path, tick):
    records = _ticked_records(20)
    records.insert(
        9,
        (
            STATE_TOPIC,
            5_500_000_000,
            f'{{"entity": "a", "velocity": [1, 2, 3], "tick": {tick}}}'.encode(),
        ),
    )
    path = write_mcap(tmp_path / "f.mcap", records)
    with pytest.raises(Fallback):
        fast(path)
    with pytest.raises(
        SchemaMismatchError,
        match=r"f\.mcap: /ship/state message \d+ .*'tick' is not a non-negative integer",
    ):
        read_log(path)


@pytest.mark.parametrize(
    "case", ["full", "later ticks", "first ticked", "a vector missing", "missing and ticks"]
)
def test_state_batch_decodes_to_the_payload_values(case):
    """decode_batch's states (packed by msgspec, read back at a fixed stride; anything
    else by the tuples) give the payloads' numbers. "missing and ticks": one state
    without a velocity (27 bytes shorter packed) and ticks that pack 27 bytes longer,
    so the packed size is that of states with both vectors and no tick."""
    from ident.jsonbatch import decode_batch

    rng = np.random.default_rng(11)
    n = 40
    vel, pos = rng.normal(size=(n, 3)) * 50, rng.normal(size=(n, 3)) * 1e4
    vel[3] = [1, -2, 0]  # integers in the text: read as floats
    ticks = [None] * n
    if case in ("later ticks", "first ticked"):
        ticks[0 if case == "first ticked" else 5] = 0
        ticks[9] = 1 << 53
    if case == "missing and ticks":
        ticks[7:12] = [1 << 40, 1 << 41, 1 << 42, 300, 200]  # 8 + 8 + 8 + 2 + 1 bytes more
    missing = 20 if case in ("a vector missing", "missing and ticks") else None
    texts = []
    for i in range(n):
        state = {"entity": f"s{i % 3}", "position": pos[i].tolist()}
        if i != missing:
            state["velocity"] = [int(x) for x in vel[i]] if i == 3 else vel[i].tolist()
        if ticks[i] is not None:
            state["tick"] = ticks[i]
        texts.append(json.dumps(state))
    batch = decode_batch(STATE_TOPIC, ("[" + ",".join(texts) + "]").encode(), n)
    rows = batch.fields["rows"]
    expected_vel = vel.copy()
    if missing is not None:
        expected_vel[missing] = np.nan
    assert np.array_equal(rows[:, 1:4], expected_vel, equal_nan=True)
    assert np.array_equal(rows[:, 4:7], pos)
    assert batch.keys == ["s0", "s1", "s2"]
    assert np.array_equal(batch.codes, np.arange(n) % 3)
    if all(t is None for t in ticks):
        assert "tick" not in batch.fields
    else:
        expected = np.array([np.nan if t is None else float(t) for t in ticks])
        assert np.array_equal(batch.fields["tick"], expected, equal_nan=True)


def test_joined_payloads_are_the_json_array_of_the_payloads():
    """The in-place join (headers blanked, commas before payloads) reads as the
    payloads joined by commas, whatever lies between them."""
    from ident.jsonbatch import _HEADER, _joined

    rng = np.random.default_rng(5)
    buf, starts, ends, values = bytearray(), [], [], []
    for i in range(300):
        gap = _HEADER if rng.random() < 0.7 else int(rng.integers(1, 90))
        buf += bytes(rng.integers(0, 256, gap, dtype=np.uint8))  # binary junk
        value = {"i": i, "v": [float(x) for x in rng.normal(size=3)]}
        payload = json.dumps(value).encode()
        starts.append(len(buf))
        buf += payload
        ends.append(len(buf))
        values.append(value)
    buf += b"\x00" * 5
    raw = np.frombuffer(bytes(buf), np.uint8)
    for a, b in ((0, 300), (17, 18), (40, 211)):
        s, e = np.array(starts[a:b]), np.array(ends[a:b])
        out = np.zeros(int(e[-1] - s[0]) + 1, np.uint8)
        _joined(raw, s, e, out)
        out[0] = ord("[")
        assert json.loads(out.tobytes() + b"]") == values[a:b]


@pytest.mark.parametrize("case", ["sound", "two frames", "no content size", "lying size"])
def test_one_call_inflate_agrees_with_the_bounded_stream(case):
    import zstandard

    from ident.mcaprecords import _Bad, _inflate, _inflate_whole

    data = bytes(range(256)) * 4000
    if case == "two frames":
        raw = zstandard.ZstdCompressor().compress(data[:5000])
        raw += zstandard.ZstdCompressor().compress(data[5000:])
    elif case == "no content size":
        raw = zstandard.ZstdCompressor(write_content_size=False).compress(data)
    else:
        raw = zstandard.ZstdCompressor().compress(data)
    usize = len(data) - 1 if case == "lying size" else len(data)
    whole = _inflate_whole("zstd", raw, usize)
    assert whole == (data if case == "sound" else None)
    if case == "lying size":  # the streaming path reveals the lie, as before
        assert len(_inflate("zstd", raw, usize, partial=False)) == usize + 1
    else:
        assert _inflate("zstd", raw, usize, partial=False) == data
    with pytest.raises(_Bad):
        _inflate("zstd", raw[:-3] + b"\xff\xff\xff", len(data), partial=False)


@pytest.fixture(scope="module")
def pool():
    """The pool of ``--jobs 2`` (ident.parallel), as ``ident check --jobs 2`` reads with it."""
    from ident import parallel

    return parallel._pool(2)


def pooled(path, pool, **kwargs):
    """read_log with the payload batches decoded in worker processes."""
    kwargs = {"strict": False, "skip_corrupt": False, **kwargs}
    return _log_from_columns(stream_columns(path, pool=pool, **kwargs))


@pytest.mark.parametrize("batch", [7, 1 << 15])
def test_decoding_in_worker_processes_gives_the_same_log(tmp_path, pool, monkeypatch, batch):
    """Shuffled times, int and str entity ids, ticks, a non-ident topic, several chunks
    per batch and several batches per chunk: the same Log as in one process."""
    import ident.columns

    monkeypatch.setattr(ident.columns, "BATCH", batch)
    records = shuffled_records() + _ticked_records()
    path = write_mcap(tmp_path / "f.mcap", records, chunk_size=4096)
    assert_same_log(pooled(path, pool), general(path))
    assert "tick" in pooled(path, pool).entities["a"].states


def test_decoding_in_workers_keeps_warnings_and_fallbacks(tmp_path, pool, monkeypatch):
    path = write_mcap(tmp_path / "f.mcap", shuffled_records(), chunk_size=16 * 1024)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with warnings.catch_warnings(record=True) as pooled_warnings:
        warnings.simplefilter("always")
        a = pooled(cut, pool)
    with warnings.catch_warnings(record=True) as general_warnings:
        warnings.simplefilter("always")
        b = general(cut)
    assert [str(w.message) for w in pooled_warnings] == [str(w.message) for w in general_warnings]
    assert_same_log(a, b)
    # a payload the worker's strict decoder refuses: Fallback, as in one process
    records = sample_records(n=50)
    records.insert(20, (STATE_TOPIC, 1_000_000_050, b'{"entity": "a", "velocity": [NaN, 1, 2]}'))
    path = write_mcap(tmp_path / "nan.mcap", records)
    with pytest.raises(Fallback):
        pooled(path, pool)
    from ident import parallel

    monkeypatch.setattr(parallel, "POOL_READ_MIN_BYTES", 0)  # this small file in the pool too
    assert_same_log(parallel.read_log(path, jobs=2), general(path))


def test_a_small_file_is_decoded_without_the_pool(tmp_path, monkeypatch):
    """Below POOL_READ_MIN_BYTES the workers' start-up would cost more than decoding."""
    from ident import parallel

    path = write_mcap(tmp_path / "f.mcap", shuffled_records())
    assert path.stat().st_size < parallel.POOL_READ_MIN_BYTES

    def no_pool(workers):
        raise AssertionError("the pool was started for a small file")

    monkeypatch.setattr(parallel, "_pool", no_pool)
    assert_same_log(parallel.read_log(path, jobs=2), general(path))
