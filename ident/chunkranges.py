"""A large MCAP file read in chunk ranges: the plan, one range's tables, the sum check.

On a Dask cluster (:mod:`ident.distread`) a file of :data:`RANGE_BYTES` or more is
not read by one task but by one task per chunk range: consecutive chunks of about
:data:`RANGE_BYTES`, from the chunk index in the file's summary. The plan
(:func:`plan_ranges`) reads only the file's first 8 bytes and its summary; a range
(:func:`read_range`) only its own bytes and the summary (through fsspec, the other
bytes are never fetched: :func:`ident.storage.load_url`). Each range is walked and
decoded as the local reader walks a whole file (:func:`ident.columns.stream_columns`,
same CRC checks), its times counted from the file's first message time, which the
plan takes from the chunk index.

A file is read in ranges only where the ranges are known to give exactly what the
whole file gives, and everything that could make them differ sends the file back to
one whole-file task (which then words the error or warning exactly as locally):

- the plan needs a closed file (footer and magic) whose summary lists every chunk,
  defines every channel the chunk index names, and passes its CRC;
- each range must be clean: no corrupt or malformed record, no format note, no
  message the fast decoder refuses (:class:`~ident.jsonbatch.Fallback`), and every
  chunk the index lists in it found where the index says;
- together (:func:`ranges_agree`) the ranges must start at the planned first time,
  hold as many messages as the statistics record says, and match the data section
  CRC where the writer stored one (combined from the ranges' CRCs with zlib-ng's
  ``crc32_combine``; without zlib-ng such a file is read whole).

An entity's pieces are then joined (:func:`join_pieces`): concatenated in file order
and sorted by time (stable), which is the order the whole-file reader gives.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ident.errors import IdentError
from ident.logdata import EntityLog, Log
from ident.logformat import STATE_TOPIC
from ident.mcaprecords import (
    _CHANNEL,
    _CHUNK_INDEX,
    _DATA_END,
    _RECORD_HEADER,
    _STATISTICS,
    _U32,
    _U64,
    MAGIC,
    _Bad,
    _load,
    _parse_channel,
    _parse_chunk_index,
    _parse_footer,
)

__all__ = [
    "RANGE_BYTES",
    "RangePlan",
    "RangeRead",
    "entity_order",
    "join_pieces",
    "plan_ranges",
    "ranges_agree",
    "read_range",
]

#: a file is read in ranges of about this many bytes, if it has at least two of them
RANGE_BYTES = 64 << 20

_TAIL = 8 + 9 + 20  # the footer record and the closing magic


@dataclass(frozen=True, slots=True)
class RangePlan:
    """How to read one file in chunk ranges.

    ``spans``: each range's ``(start, end)`` byte offsets (the first starts after
    the opening magic, the last ends at the data end record); ``t0_ns``: the earliest
    chunk start time of the index; ``chunks``: the offsets the index lists;
    ``statistics``: the statistics record's message count, or None; ``data_crc``:
    the data section CRC the writer stored (0: none); ``data_end``: its offset;
    ``summary``: where the summary section starts.
    """

    path: str
    spans: tuple[tuple[int, int], ...]
    t0_ns: int
    chunks: tuple[int, ...]
    statistics: int | None
    data_crc: int
    data_end: int
    summary: int


@dataclass(frozen=True, slots=True)
class RangeRead:
    """One range as read: its tables (``log``), whether it was ``clean``, the
    messages it held (``states`` of them on ``/ship/state``), its earliest log time,
    the CRC of its bytes (from offset 0 for the first range) and its entities."""

    log: Log | None
    clean: bool = False
    messages: int = 0
    states: int = 0
    first_ns: int | None = None
    crc: int = 0
    names: tuple[str, ...] = ()


def _crc_combine():
    try:
        from zlib_ng.zlib_ng import crc32_combine
    except ImportError:
        return None
    return crc32_combine


def plan_ranges(path: str | os.PathLike, range_bytes: int = RANGE_BYTES) -> RangePlan | None:
    """The chunk ranges of ``path``, or None: read it whole (too small, or not a file
    whose ranges are known to add up; see the module's notes).

    Reads the first 8 bytes and the summary only. Never raises for a bad file: a
    file that cannot be planned is read whole, which reports what is wrong with it.
    """
    path = os.fspath(path)
    try:
        buf = _load(path, spans=[(0, 8), (-_TAIL, None)])
        size = len(buf)
        if size < 2 * range_bytes or buf[:8] != MAGIC:
            return None
        footer = _parse_footer(buf, size)
        if footer is None or not (8 + 13 <= footer[1] < footer[0]):
            return None
        buf = _load(path, spans=[(0, 8), (footer[1] - 13, None)])  # data end on
        return _plan(path, buf, footer, range_bytes)
    except (IdentError, OSError, _Bad):
        return None


def _plan(path: str, buf, footer: tuple[int, int, int, int], range_bytes: int) -> RangePlan | None:
    summary = footer[1]
    if footer[3] != 0 and zlib.crc32(memoryview(buf)[summary : footer[0] + 9 + 16]) != footer[3]:
        return None
    data_end = summary - 13  # the data end record: opcode, length 4, the CRC
    op, length = _RECORD_HEADER.unpack_from(buf, data_end)
    if op != _DATA_END or length != 4:
        return None
    (data_crc,) = _U32(buf, data_end + 9)
    if data_crc != 0 and _crc_combine() is None:
        return None
    # one walk of the summary: the chunk indexes (offset, times, channels), the
    # channels it defines, the statistics record's message count
    starts, statistics, listed, known = {}, None, set(), set()
    pos, head = summary, _RECORD_HEADER.unpack_from
    while pos + 9 <= footer[0]:
        op, length = head(buf, pos)
        body = pos + 9
        end = body + length
        if length > footer[0] - body:
            return None
        if op == _CHUNK_INDEX:
            offset, ids = _parse_chunk_index(buf, body, end)
            starts[offset] = (_U64(buf, body)[0], _U64(buf, body + 8)[0])
            listed |= ids
        elif op == _CHANNEL:
            known.add(_parse_channel(buf, body, end)[0])
        elif op == _STATISTICS and length >= 8:
            statistics = _U64(buf, body)[0]
        pos = end
    chunks = sorted(starts)
    if not chunks or listed - known or chunks[0] < 8 or chunks[-1] >= data_end:
        return None
    spans, first, groups = [], 8, [[]]  # groups: each range's chunks' (start, end) times
    for offset in chunks:
        if groups[-1] and offset - first >= range_bytes:
            spans.append((first, offset))
            first = offset
            groups.append([])
        groups[-1].append(starts[offset])
    spans.append((first, data_end))
    if len(spans) < 2:
        return None
    # each range's messages no later than the next range's: the ranges in file order
    # are then in time order, as the whole-file reader orders entities and rows
    for earlier, later in zip(groups, groups[1:], strict=False):
        if max(t[1] for t in earlier) > min(t[0] for t in later):
            return None
    return RangePlan(
        path=path,
        spans=tuple(spans),
        t0_ns=min(t[0] for t in starts.values()),
        chunks=tuple(chunks),
        statistics=statistics,
        data_crc=data_crc,
        data_end=data_end,
        summary=summary,
    )


def read_range(plan: RangePlan, k: int) -> RangeRead:
    """Range ``k`` of ``plan``: its tables (times from the plan's ``t0_ns``), or a
    :class:`RangeRead` without a log if it was not clean. Warnings are the caller's
    to catch: any warning also means "not clean"."""
    from ident.columns import log_from_columns, stream_columns
    from ident.jsonbatch import Fallback

    start, end = plan.spans[k]
    crc_from = 0 if k == 0 else start
    buf = _load(plan.path, spans=[(0, 8), (crc_from, end), (plan.summary, None)])
    try:
        streamed = stream_columns(
            plan.path,
            strict=True,
            skip_corrupt=False,
            span=(start, end),
            t0_ns=plan.t0_ns,
            buf=buf,
        )
    except (Fallback, IdentError):
        return RangeRead(None)
    listed = {c for c in plan.chunks if start <= c < end}
    if listed - streamed.chunks_seen:
        return RangeRead(None)
    messages = sum(streamed.counts.values())
    states = sum(n for c, n in streamed.counts.items() if _topic(streamed, c) == STATE_TOPIC)
    first = streamed.first_ns
    crc = zlib.crc32(memoryview(buf)[crc_from:end]) if plan.data_crc else 0
    log = log_from_columns(streamed)
    if log.warnings:
        return RangeRead(None)
    return RangeRead(log, True, messages, states, first, crc, tuple(log.entities))


def _topic(streamed, channel_id: int) -> str | None:
    for info in streamed.channels:
        if info.id == channel_id:
            return info.topic
    return None


def ranges_agree(plan: RangePlan, reads: list[RangeRead]) -> bool:
    """Whether the ranges together are the whole file (see the module's notes)."""
    if not all(r.clean for r in reads):
        return False
    firsts = [r.first_ns for r in reads if r.first_ns is not None]
    if not firsts or min(firsts) != plan.t0_ns:
        return False
    if plan.statistics is not None and sum(r.messages for r in reads) != plan.statistics:
        return False
    if plan.data_crc:
        combine = _crc_combine()
        crc, spans = reads[0].crc, plan.spans
        for (start, end), r in zip(spans[1:], reads[1:], strict=True):
            crc = combine(crc, r.crc, end - start)
        if crc != plan.data_crc:
            return False
    return True


def entity_order(reads: list[RangeRead]) -> list[str]:
    """The file's entities in the whole-file reader's order (first message time, ties
    in file order): the ranges are in time order (the plan checks it), so each
    range's new entities follow the earlier ranges' in that range's own order."""
    names: dict[str, None] = {}
    for r in reads:
        for name in r.names:
            names.setdefault(name, None)
    return list(names)


def join_pieces(name: str, pieces: list[EntityLog]) -> EntityLog:
    """One entity of a file from its pieces in the ranges, in file order: each table
    concatenated and sorted by time (stable), the attributes declared later winning."""

    def table(frames: list[pd.DataFrame]) -> pd.DataFrame:
        full = [f for f in frames if len(f)]
        if not full:
            return frames[0]
        if any("tick" in f.columns for f in full):
            full = [f if "tick" in f.columns else f.assign(tick=np.nan) for f in full]
        joined = pd.concat(full, ignore_index=True) if len(full) > 1 else full[0]
        t = joined["t_s"].to_numpy()
        if len(t) > 1 and bool((t[1:] < t[:-1]).any()):
            joined = joined.iloc[np.argsort(t, kind="stable")].reset_index(drop=True)
        return joined

    attributes: dict = {}
    for p in pieces:
        attributes.update(p.attributes)
    return EntityLog(
        entity=name,
        states=table([p.states for p in pieces]),
        commands=table([p.commands for p in pieces]),
        modules=table([p.modules for p in pieces]),
        attributes=attributes,
    )
