"""Stream the ident topics of an MCAP file into columns, one chunk at a time.

The fast path of :func:`ident.read.read_log`. The record walker of
:mod:`ident.mcapfile` hands over each chunk's messages as soon as the chunk is
decompressed, checked and walked (the file itself is memory-mapped, never read whole;
the next chunk is decompressed and CRC'd in a background thread meanwhile,
:mod:`ident.prefetch`, which zstd, lz4 and zlib allow by releasing the GIL); the fixed
message fields are read for the whole chunk at once (numpy), the payloads of each
ident topic are gathered in
batches of :data:`BATCH` messages (across chunks), their JSON text built without a
Python step per message (:func:`ident.jsonbatch.build_text`: each chunk's stretch of
payloads copied once, the record headers between them overwritten with whitespace and
a comma) and decoded by msgspec in one call per batch
(:func:`ident.jsonbatch.decode_batch`). The states go straight to their entities
(:class:`~ident.staterows.StateRows`); the other topics stay columns until the end.
What stays in memory is the output rows, the current chunk, one batch of payloads per
topic and one group of state rows: on the 2 M-message, 1000-entity log of
``benchmarks/run.py`` (109 MB of state rows), a peak RSS of 273 MB
(``benchmarks/RESULTS.md``).

With a process pool (``--jobs N``: :func:`ident.parallel.read_log`) the batches are
built, decoded and sorted by entity in the workers
(:func:`ident.jsonbatch.decode_pieces`), a few at a time, and absorbed here in file
order: this process only walks, decompresses and checks the file (its CPU time on that
log 2.0 s instead of 4.9 s, at load 12 on 2 cores), and holds each batch's rows until
the tables are made (peak 370 MiB there).

The fast decoder accepts a strict subset of what the general path
(:func:`ident.read._log_from_messages`, Python's ``json`` over every payload) accepts:
standard JSON with the field types of docs/log-format.md. Anything else -- a payload that
is not such an object, the non-standard ``NaN`` / ``Infinity``, a number beyond the
float range, a missing required field, a channel the data section has not defined
when its first message arrives -- raises :class:`Fallback` before anything is warned
about, and :func:`ident.read.read_log` reads the file again by the general path, which
gives the same tables, warnings and errors as before (it names the bad message). So
both paths give identical results wherever the fast one finishes.
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ident.jsonbatch import TOPICS, Batch, Fallback, build_text, decode_batch, decode_pieces
from ident.logdata import (
    _COMMAND_COLUMNS,
    _IDENT_TOPICS,
    _MODULE_COLUMNS,
    _STATE_COLUMNS,
    EntityLog,
    Log,
    _channel_notes,
    _empty,
    _unit_rows,
)
from ident.logformat import ATTRIBUTES_TOPIC, COMMAND_TOPIC, MODULE_TOPIC, STATE_TOPIC
from ident.mcapfile import _load, _Walker
from ident.mcaprecords import (
    MAGIC,
    ChannelInfo,
    _channels_and_times,
    _Part,
    topic_infos_of,
)
from ident.prefetch import _Ahead
from ident.staterows import StateRows

__all__ = [
    "BATCH",
    "BATCH_BYTES",
    "Fallback",
    "log_from_columns",
    "StreamedLog",
    "TopicColumns",
    "stream_columns",
]

#: payloads decoded per msgspec call (bounds the transient Python objects: ~1 KB each)
BATCH = 1 << 15
#: ... or fewer, once their bytes add up to this (a log of huge messages)
BATCH_BYTES = 16 << 20


@dataclass(slots=True, eq=False)
class TopicColumns:
    """One ident topic's messages as columns, in file order (not yet sorted by time).

    ``log_time`` (uint64 ns), ``position`` (int64: the message's index in the file,
    which breaks log-time ties as the general path's stable sort does), ``entity``
    (int64 code into :attr:`StreamedLog.entities`) and the topic's fields by name
    (float arrays, shape (n,) or (n, 3); object arrays for strings; bool for
    ``active``); ``/ship/attributes`` keeps a list of dicts of its declared fields.
    The ``/ship/state`` rows are not kept here but per entity
    (:class:`~ident.staterows.StateRows`).
    """

    log_time: np.ndarray
    position: np.ndarray
    entity: np.ndarray
    fields: dict[str, np.ndarray]
    declared: list[dict] = field(default_factory=list)


@dataclass(slots=True, eq=False)
class StreamedLog:
    """What :func:`stream_columns` read: the channel table, counts and the columns."""

    path: str
    channels: tuple[ChannelInfo, ...]
    counts: dict[int, int]  # channel id -> messages
    t0_ns: int  # earliest log time of any message (0 without messages)
    entities: list[str]  # entity code -> name
    topics: dict[str, TopicColumns]  # all but /ship/state
    states: StateRows
    warnings: tuple[str, ...]
    #: a chunk range's walk (``span``): its earliest log time (``t0_ns`` is then the
    #: file's) and the offsets of the chunks it found
    first_ns: int | None = None
    chunks_seen: frozenset[int] = frozenset()


class _Pending:
    """Payloads of one topic waiting for the next decode (from one or more parts)."""

    __slots__ = ("log_time", "n", "nbytes", "pieces", "position", "size")

    def __init__(self) -> None:
        self.n = 0  # messages
        self.nbytes = 0  # payload bytes
        self.size = 1  # bytes of the JSON text: the pieces and the closing bracket
        #: (chunk bytes, payload starts, payload ends) to copy, or (joined payloads,)
        self.pieces: list[tuple] = []
        self.log_time: list[np.ndarray] = []
        self.position: list[np.ndarray] = []


class _Sink:
    """Receives each part from the walker and turns ident payloads into columns."""

    def __init__(self, walker: _Walker, pool=None) -> None:
        self.walker = walker
        #: a process pool (``--jobs``) that decodes the batches while the walk goes on
        self.pool = pool
        self.inflight: deque = deque()  # (future, topic, log_time, position), in order
        self.max_inflight = 2 * (getattr(pool, "_max_workers", 1) or 1)
        self.n = 0  # messages seen
        self.t0: int | None = None
        self.counts: dict[int, int] = {}
        self.topic_of: dict[int, str | None] = {}
        self.codes: dict[str, int] = {}
        self.keys: dict[str | int, int] = {}  # entity as decoded (7 or "7") -> code
        self.out: dict[str, dict[str, list]] = {topic: {} for topic in TOPICS}
        self.pending = {topic: _Pending() for topic in TOPICS}
        self.declared: list[dict] = []
        self.states = StateRows()
        self.scratch = bytearray()  # where each batch's JSON text is built

    def _resolve(self, cid: int) -> str | None:
        value = self.walker.channels.get(cid)
        if value is None and self.walker.span:  # a chunk range: the summary's channels
            value = self.walker.summary_channels.get(cid)
        if value is None:
            raise Fallback(f"channel {cid} is not defined before its first message")
        topic, encoding, _ = value
        if topic not in TOPICS:
            return None
        if encoding != "json":
            raise Fallback(f"topic {topic} has encoding {encoding!r}")
        return topic

    def __call__(self, part: _Part) -> None:
        n = len(part.bodies)
        if not n:
            return
        cid, log_time = _channels_and_times(part.buffer, part.bodies)
        position = np.arange(self.n, self.n + n, dtype=np.int64)
        self.n += n
        first = int(log_time.min())
        if self.t0 is None or first < self.t0:
            self.t0 = first
        counts = np.bincount(cid)
        ids = np.flatnonzero(counts)
        channels_of: dict[str, list[int]] = {}
        for c, k in zip(ids.tolist(), counts[ids].tolist(), strict=True):
            self.counts[c] = self.counts.get(c, 0) + k
            if c in self.topic_of:
                topic = self.topic_of[c]
            else:
                topic = self.topic_of[c] = self._resolve(c)
            if topic is not None:
                channels_of.setdefault(topic, []).append(c)
        if not channels_of:
            return
        starts, ends = part.payload_bounds()
        for topic, chosen in channels_of.items():
            if len(chosen) == len(ids):
                a, b, lt, pos = starts, ends, log_time, position
            else:
                wanted = np.zeros(len(counts), bool)
                wanted[chosen] = True
                rows = np.flatnonzero(wanted[cid])
                a, b, lt, pos = starts[rows], ends[rows], log_time[rows], position[rows]
            self._add(topic, part, a, b, lt, pos)

    def _add(self, topic, part, starts, ends, log_time, position) -> None:
        """Queue the chosen payloads of a part; decode whenever BATCH messages or about
        BATCH_BYTES bytes are queued (the transient Python objects stay bounded)."""
        k = len(starts)
        cum = np.cumsum(ends - starts)
        raw = None
        pending = self.pending[topic]
        a = 0
        while a < k:
            done = int(cum[a - 1]) if a else 0
            room = max(BATCH - pending.n, 1)
            fits = np.searchsorted(cum, done + max(BATCH_BYTES - pending.nbytes, 0), "right")
            b = max(min(a + room, int(fits), k), a + 1)
            s, e = starts[a:b], ends[a:b]
            nbytes = int(cum[b - 1]) - done
            span = int(e[-1] - s[0])
            if span <= 2 * nbytes + 64 * (b - a):  # close together: copied in one piece
                if raw is None:
                    raw = np.frombuffer(part.buffer, np.uint8)
                pending.pieces.append((raw, s, e))
                pending.size += span + 1
            else:  # far apart (few among many, or between large records): slice them
                buf = part.buffer
                joined = b",".join([buf[p:q] for p, q in zip(s.tolist(), e.tolist(), strict=True)])
                pending.pieces.append((joined,))
                pending.size += len(joined) + 1
            pending.log_time.append(log_time[a:b])
            pending.position.append(position[a:b])
            pending.n += b - a
            pending.nbytes += nbytes
            if pending.n >= BATCH or pending.nbytes >= BATCH_BYTES:
                self.flush(topic)
                pending = self.pending[topic]
            a = b

    def flush(self, topic: str) -> None:
        """Decode what is queued for ``topic``."""
        pending = self.pending[topic]
        if not pending.n:
            return
        self.pending[topic] = _Pending()
        log_time = pending.log_time
        log_time = log_time[0] if len(log_time) == 1 else np.concatenate(log_time)
        position = pending.position
        position = position[0] if len(position) == 1 else np.concatenate(position)
        if self.pool is not None:  # the text is built and decoded in a worker
            pieces = [_compact(piece) for piece in pending.pieces]
            args = (topic, pieces, pending.size, pending.n, log_time, position)
            self.inflight.append((self.pool.submit(decode_pieces, *args), topic, position))
            while len(self.inflight) > self.max_inflight or (
                self.inflight and self.inflight[0][0].done()
            ):
                self.drain_one()
            return
        size = pending.size
        if len(self.scratch) < size:
            self.scratch = bytearray(max(size, 2 * len(self.scratch)))
        text = memoryview(self.scratch)[:size]
        build_text(pending.pieces, np.frombuffer(text, np.uint8))
        # the states are decoded straight into the rows of their group
        rows = self.states.reserve(pending.n) if topic == STATE_TOPIC else None
        batch = decode_batch(topic, text, pending.n, rows)
        self.absorb(topic, batch, log_time, position)

    # -- decoding
    def drain_one(self) -> None:
        """Absorb the oldest batch handed to the pool (file order is kept)."""
        future, topic, position = self.inflight.popleft()
        self.absorb(topic, future.result(), None, position)

    def absorb(self, topic: str, batch: Batch, log_time: np.ndarray, position) -> None:
        """Store a decoded batch: entity codes made global, states to their entities."""
        known = self.keys
        found = list(map(known.get, batch.keys))
        if None in found:  # entities not seen before
            for i, key in enumerate(batch.keys):
                if found[i] is None:
                    name = key if type(key) is str else str(key)  # 7 and "7" are one entity
                    found[i] = known[key] = self.codes.setdefault(name, len(self.codes))
        lut = np.array(found, np.int64)
        if topic == STATE_TOPIC and "ends" in batch.fields:  # sorted by the worker
            self.states.add_grouped(lut, batch.fields)
            return
        entity = lut[batch.codes]
        if topic == STATE_TOPIC:
            rows = batch.fields["rows"]
            rows.view(np.uint64)[:, 0] = log_time  # its bits, until t0 is known
            self.states.add(rows, entity, position, batch.fields.get("tick"))
            return
        if topic == ATTRIBUTES_TOPIC:
            self.declared.extend(batch.declared)
        out = self.out[topic]
        columns = {"log_time": log_time, "position": position, "entity": entity}
        columns.update(batch.fields)
        if log_time is None:  # decoded in a worker, which sends the times back
            columns["log_time"] = columns.pop("log_time_back")
        for name, column in columns.items():
            out.setdefault(name, []).append(column)

    def finish(self) -> dict[str, TopicColumns]:
        for topic in TOPICS:
            self.flush(topic)
        while self.inflight:
            self.drain_one()
        topics = {}
        for topic, out in self.out.items():
            if not out:
                continue
            joined = {}
            for name in list(out):  # one column at a time: its parts go as it is joined
                joined[name] = np.concatenate(out.pop(name))
            topics[topic] = TopicColumns(
                log_time=joined.pop("log_time"),
                position=joined.pop("position"),
                entity=joined.pop("entity"),
                fields=joined,
                declared=self.declared if topic == ATTRIBUTES_TOPIC else [],
            )
        return topics


def _compact(piece: tuple) -> tuple:
    """A queued piece (chunk bytes, payload starts, payload ends) with only the span
    of its payloads (what a worker needs, and all that is pickled)."""
    if len(piece) != 3:
        return piece
    raw, starts, ends = piece
    lo = int(starts[0]) - 1
    return raw[lo : int(ends[-1])], starts - lo, ends - lo


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """No cycle collection inside: the decoded batches and the frames are many young
    objects without cycles, which the collector would otherwise scan again and again."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _by_entity_then_time(entity: np.ndarray, log_time: np.ndarray, n_entities: int) -> np.ndarray:
    """The stable order by (entity, log time) of rows in file order.

    The rows of a topic are collected in file order, so a stable sort by log time
    breaks ties by file position (as the general path's stable sort does). Logs are
    mostly in time order already (often exactly: then no time sort at all), and entity
    codes fit 16 bits in any real log, where numpy's stable sort is a radix sort.
    """
    n = len(log_time)
    if n > 1 and bool((log_time[1:] < log_time[:-1]).any()):
        order = np.argsort(log_time, kind="stable")
        entity = entity[order]
    else:
        order = None
    if n_entities <= 1 << 16:
        entity = entity.astype(np.uint16)
    perm = np.argsort(entity, kind="stable")
    return perm if order is None else order[perm]


def stream_columns(
    path: str | os.PathLike,
    *,
    strict: bool,
    skip_corrupt: bool,
    pool=None,
    stacklevel: int = 4,
    span: tuple[int, int] | None = None,
    t0_ns: int | None = None,
    buf=None,
) -> StreamedLog:
    """Walk ``path`` once and decode its ident topics into columns.

    Parameters
    ----------
    path : str or PathLike
        The MCAP file.
    strict, skip_corrupt : bool
        As for :func:`ident.read.read_messages`.
    pool : concurrent.futures.Executor, optional
        Decode the payload batches there (:func:`ident.jsonbatch.decode_batch`, a few
        at a time, absorbed in file order) while this process walks, decompresses and
        checks the file; the result is the same.
    stacklevel : int
        Of the DataLossWarnings: 4 points at the caller of this function's caller.
    span : (int, int), optional
        Walk only the records in ``[start, end)`` (a chunk range of a closed file,
        :func:`ident.chunkranges.read_range`), with times counted from ``t0_ns``.
    buf : bytes or mmap, optional
        The file's bytes, if already loaded (a chunk range's, :mod:`ident.storage`).

    Returns
    -------
    StreamedLog

    Raises
    ------
    Fallback
        The file needs the general path; raised before any warning is issued.
    LogReadError, CorruptLogError
        Exactly as :func:`ident.read.read_messages` raises them.
    """
    path = os.fspath(path)
    if buf is None:
        buf = _load(path)
    if len(buf) < 8 or buf[:8] != MAGIC:
        raise Fallback("not an MCAP file: the general path words the error")
    walker = _Walker(path, buf, skip_corrupt)
    sink = _Sink(walker, pool)
    walker.sink = sink
    walker.ahead = _Ahead()
    try:
        with gc_paused():
            if span is None:
                walker.run()
            else:
                walker.run_span(*span)
            walker.flush()
            topics = sink.finish()
    finally:
        for future, *_ in sink.inflight:  # given up on (an error): not waited for
            future.cancel()
        sink.inflight.clear()
        walker.ahead.close()
        walker.sink = walker.ahead = None  # no cycle: the mapping goes as the walk ends
    channels = walker.channel_table()
    known = {info.id for info in channels}
    if any(cid not in known for cid in sink.counts):
        raise Fallback("messages on undefined channels")
    lost = walker._report(strict, stacklevel=stacklevel)
    first = sink.t0 if sink.t0 is not None else 0
    return StreamedLog(
        path=path,
        channels=channels,
        counts=sink.counts,
        t0_ns=first if t0_ns is None else t0_ns,
        entities=list(sink.codes),
        topics=topics,
        states=sink.states,
        warnings=tuple(lost),
        first_ns=sink.t0,
        chunks_seen=frozenset(walker.chunks_seen),
    )


# --------------------------------------------------------------------------- tables
def log_from_columns(streamed: StreamedLog) -> Log:
    """The :class:`Log` of a streamed file: the same tables as :func:`ident.read._log_from_messages`.

    Each topic becomes one frame sorted by (entity, log time, file position); every
    entity's table is a slice of it (a view, ~50 us, instead of a frame built per
    entity, ~0.3 ms), with its own index from 0. Uses up ``streamed``: its largest
    columns are released as soon as they are in the tables (peak memory).
    """
    with gc_paused():
        return _assemble(streamed)


def _assemble(streamed: StreamedLog) -> Log:
    path = streamed.path
    notes = list(streamed.warnings)
    by_topic: dict[str, list[ChannelInfo]] = {}
    for info in streamed.channels:
        by_topic.setdefault(info.topic, []).append(info)
    for topic in _IDENT_TOPICS:
        if by_topic.get(topic):
            notes += _channel_notes(path, topic, by_topic[topic])
    t0 = np.uint64(streamed.t0_ns)
    names = streamed.entities
    n_entities = len(names)
    # per entity: (log time, file position) of its first message in any ident topic
    first_time = np.full(n_entities, np.iinfo(np.uint64).max, np.uint64)
    first_position = np.full(n_entities, np.iinfo(np.int64).max, np.int64)
    seen = np.zeros(n_entities, bool)

    def by_entity(columns: TopicColumns) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows sorted by (entity, time), the entities present, their row bounds."""
        perm = _by_entity_then_time(columns.entity, columns.log_time, n_entities)
        counts = np.bincount(columns.entity, minlength=n_entities)
        bounds = np.concatenate([[0], np.cumsum(counts)])
        present = np.flatnonzero(counts)
        first = perm[bounds[present]]
        lt, pos = columns.log_time[first], columns.position[first]
        ft, fp = first_time[present], first_position[present]
        better = (lt < ft) | ((lt == ft) & (pos < fp))
        first_time[present[better]] = lt[better]
        first_position[present[better]] = pos[better]
        seen[present] = True
        return perm, present, bounds

    def split(frame: pd.DataFrame, present: np.ndarray, bounds: np.ndarray) -> dict:
        out = {}
        for code in present.tolist():
            a, b = int(bounds[code]), int(bounds[code + 1])
            part = frame.iloc[a:b]
            part.index = pd.RangeIndex(b - a)
            out[code] = part
        return out

    def seconds(columns: TopicColumns, perm: np.ndarray) -> np.ndarray:
        return (columns.log_time[perm] - t0).astype(np.float64) / 1e9

    topics = streamed.topics
    tables: dict[str, dict] = {}
    rows = streamed.states
    rows.group()
    if rows.blocks:  # /ship/state: gathered per entity as it was decoded
        present = np.array(sorted(rows.blocks), np.int64)
        first_time[present] = rows.first_time[present]
        first_position[present] = rows.first_position[present]
        seen[present] = True
        tables["states"] = rows.tables(streamed.t0_ns)
    if COMMAND_TOPIC in topics:
        d = topics[COMMAND_TOPIC]
        perm, present, bounds = by_entity(d)
        unit = _unit_rows(d.fields["direction"][perm])
        frame = pd.DataFrame(
            {
                "t_s": seconds(d, perm),
                "dx": unit[:, 0],
                "dy": unit[:, 1],
                "dz": unit[:, 2],
                "speed_fraction": d.fields["speed_fraction"][perm],
                "mode": pd.Series(d.fields["mode"][perm], dtype=object),
            }
        )
        tables["commands"] = split(frame, present, bounds)
    if MODULE_TOPIC in topics:
        d = topics[MODULE_TOPIC]
        perm, present, bounds = by_entity(d)
        f = d.fields
        frame = pd.DataFrame(
            {
                "t_s": seconds(d, perm),
                "module": pd.Series(f["module"][perm], dtype=object),
                "active": f["active"][perm],
                "mass_addition_kg": f["mass_addition_kg"][perm],
                "thrust_n": f["thrust_n"][perm],
                "speed_factor": f["speed_factor"][perm],
            }
        )
        tables["modules"] = split(frame, present, bounds)
    attributes: dict[int, dict] = {}
    if ATTRIBUTES_TOPIC in topics:
        d = topics[ATTRIBUTES_TOPIC]
        perm, present, bounds = by_entity(d)
        for code in present.tolist():
            declared: dict = {}
            for i in perm[bounds[code] : bounds[code + 1]].tolist():
                declared.update(d.declared[i])  # the last declaration of a field wins
            attributes[code] = declared

    codes = np.flatnonzero(seen)
    codes = codes[np.lexsort((first_position[codes], first_time[codes]))]
    states = tables.get("states", {})
    commands = tables.get("commands", {})
    modules = tables.get("modules", {})
    entities = {}
    for code in codes.tolist():
        name = names[code]
        entities[name] = EntityLog(
            entity=name,
            states=states[code] if code in states else _empty(_STATE_COLUMNS),
            commands=commands[code] if code in commands else _empty(_COMMAND_COLUMNS),
            modules=modules[code] if code in modules else _empty(_MODULE_COLUMNS),
            attributes=attributes.get(code, {}),
        )
    return Log(
        path=path,
        t0_ns=int(t0),
        topics=topic_infos_of(streamed.channels, streamed.counts),
        entities=entities,
        warnings=tuple(notes),
    )
